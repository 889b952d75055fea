#pragma once
/// @file problems.hpp
/// @brief Small optimal-control problems shared by the AlDdp tests (not by test_no_allocation,
///        which keeps its own). Everything lives in an anonymous namespace so that each test
///        translation unit owns its instantiations.

#include "excaplan/solver/al_ddp.hpp"

#include <Eigen/Dense>

#include <cmath>
#include <random>
#include <vector>

namespace solver_test {
namespace {

using excaplan::solver::DdpTypes;

/// Linear-quadratic problem without constraints: cost 1/2 [x;u]'[Q S';S R][x;u], terminal
/// 1/2 x'Qf x, x+ = A x + B u.
struct LqrProblem : DdpTypes<4, 2, 0, 0> {
  static constexpr int nx = 4, nu = 2, nc = 0, nct = 0, nfamilies = 0;
  static constexpr bool linear_time_invariant = true;
  Mxx A, Q, Qf;
  Mxu B;
  Muu R;
  Mux S;

  explicit LqrProblem(unsigned seed = 7) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> uni(-1.0, 1.0);
    const auto fill = [&](auto& m, double scale) {
      for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = scale * uni(rng);
    };
    fill(A, 0.25);
    A += Mxx::Identity();
    fill(B, 0.5);
    Mxx lq;
    fill(lq, 1.0);
    Q = lq * lq.transpose() + 0.1 * Mxx::Identity();
    Qf = 10.0 * Mxx::Identity();
    R = Muu::Identity() * 0.5;
    fill(S, 0.05);  // small enough that [Q S'; S R] stays positive definite
  }
  void dynamics(int, const Vx& x, const Vu& u, Vx& xn) const noexcept { xn = A * x + B * u; }
  void dynamics_jacobians(int, const Vx&, const Vu&, Mxx& a, Mxu& b) const noexcept {
    a = A;
    b = B;
  }
  double stage_cost(int, const Vx& x, const Vu& u) const noexcept {
    return 0.5 * x.dot(Q * x) + u.dot(S * x) + 0.5 * u.dot(R * u);
  }
  void stage_cost_derivatives(int, const Vx& x, const Vu& u, Vx& lx, Vu& lu, Mxx& lxx, Muu& luu,
                              Mux& lux) const noexcept {
    lx = Q * x + S.transpose() * u;
    lu = R * u + S * x;
    lxx = Q;
    luu = R;
    lux = S;
  }
  double terminal_cost(const Vx& x) const noexcept { return 0.5 * x.dot(Qf * x); }
  void terminal_cost_derivatives(const Vx& x, Vx& lx, Mxx& lxx) const noexcept {
    lx = Qf * x;
    lxx = Qf;
  }
};

/// Double integrator (position p, velocity v, acceleration input a), exact discretisation.
/// Stage constraints (scaled to order one): a <= a_max, -a <= a_max, v <= v_max.
/// Terminal: v_N <= v_max. Families: 0 = input bounds, 1 = velocity bound.
/// Cost: 1/2 q_p (p - p_ref)^2 + 1/2 q_v v^2 + 1/2 r a^2, terminal weights 10x.
/// v_max / (a_max dt) is not an integer, so no stage has the velocity bound and all the input
/// bounds before it active at once (LICQ holds and the multipliers are unique).
struct DoubleIntegrator : DdpTypes<2, 1, 3, 1> {
  static constexpr int nx = 2, nu = 1, nc = 3, nct = 1, nfamilies = 2;
  static constexpr bool linear_time_invariant = true;
  double dt = 0.1, a_max = 1.0, v_max = 0.65, p_ref = 3.0;
  double q_p = 1.0, q_v = 0.1, r = 0.05, terminal_scale = 10.0;

  Mxx A() const {
    Mxx a;
    a << 1.0, dt, 0.0, 1.0;
    return a;
  }
  Mxu B() const { return Mxu(0.5 * dt * dt, dt); }
  void dynamics(int, const Vx& x, const Vu& u, Vx& xn) const noexcept { xn = A() * x + B() * u; }
  void dynamics_jacobians(int, const Vx&, const Vu&, Mxx& a, Mxu& b) const noexcept {
    a = A();
    b = B();
  }
  Mxx Qs() const { return Eigen::Vector2d(q_p, q_v).asDiagonal(); }
  Vx xref() const { return Vx(p_ref, 0.0); }
  double stage_cost(int, const Vx& x, const Vu& u) const noexcept {
    const Vx e = x - xref();
    return 0.5 * e.dot(Qs() * e) + 0.5 * r * u(0) * u(0);
  }
  void stage_cost_derivatives(int, const Vx& x, const Vu& u, Vx& lx, Vu& lu, Mxx& lxx, Muu& luu,
                              Mux& lux) const noexcept {
    lx = Qs() * (x - xref());
    lu(0) = r * u(0);
    lxx = Qs();
    luu(0, 0) = r;
    lux.setZero();
  }
  double terminal_cost(const Vx& x) const noexcept {
    const Vx e = x - xref();
    return 0.5 * terminal_scale * e.dot(Qs() * e);
  }
  void terminal_cost_derivatives(const Vx& x, Vx& lx, Mxx& lxx) const noexcept {
    lx = terminal_scale * Qs() * (x - xref());
    lxx = terminal_scale * Qs();
  }
  void stage_constraints(int, const Vx& x, const Vu& u, Vc& c) const noexcept {
    c << u(0) / a_max - 1.0, -u(0) / a_max - 1.0, x(1) / v_max - 1.0;
  }
  void stage_constraint_jacobians(int k, const Vx& x, const Vu& u, Vc& c, Mcx& cx,
                                  Mcu& cu) const noexcept {
    stage_constraints(k, x, u, c);
    cx.setZero();
    cu.setZero();
    cu(0, 0) = 1.0 / a_max;
    cu(1, 0) = -1.0 / a_max;
    cx(2, 1) = 1.0 / v_max;
  }
  void terminal_constraints(const Vx& x, Vct& c) const noexcept { c(0) = x(1) / v_max - 1.0; }
  void terminal_constraint_jacobian(const Vx& x, Vct& c, Mctx& cx) const noexcept {
    terminal_constraints(x, c);
    cx << 0.0, 1.0 / v_max;
  }
  int stage_family(int i) const noexcept { return i < 2 ? 0 : 1; }
  int terminal_family(int) const noexcept { return 1; }
};

/// Pendulum (angle from hanging down, rate), torque input, semi-implicit Euler:
///   w+ = w + dt (-g/l sin th - b w + u / (m l^2)),  th+ = th + dt w+.
/// Swing-up to th = pi. Optional torque bound |u| <= u_max (nc = 2) when Bounded.
template <bool Bounded>
struct Pendulum : DdpTypes<2, 1, Bounded ? 2 : 0, 0> {
  using T = DdpTypes<2, 1, Bounded ? 2 : 0, 0>;
  using typename T::Mcu;
  using typename T::Mcx;
  using typename T::Muu;
  using typename T::Mux;
  using typename T::Mxu;
  using typename T::Mxx;
  using typename T::Vc;
  using typename T::Vu;
  using typename T::Vx;
  static constexpr int nx = 2, nu = 1, nc = Bounded ? 2 : 0, nct = 0, nfamilies = Bounded ? 1 : 0;
  double dt = 0.05, g = 9.81, l = 1.0, m = 1.0, b = 0.1, u_max = 3.0;
  double q = 0.1, r = 0.05, qf = 100.0;

  void dynamics(int, const Vx& x, const Vu& u, Vx& xn) const noexcept {
    const double w = x(1) + dt * (-g / l * std::sin(x(0)) - b * x(1) + u(0) / (m * l * l));
    xn << x(0) + dt * w, w;
  }
  void dynamics_jacobians(int, const Vx& x, const Vu&, Mxx& a, Mxu& bm) const noexcept {
    const double dw_dth = -dt * g / l * std::cos(x(0));
    const double dw_dw = 1.0 - dt * b;
    const double dw_du = dt / (m * l * l);
    a << 1.0 + dt * dw_dth, dt * dw_dw, dw_dth, dw_dw;
    bm << dt * dw_du, dw_du;
  }
  Vx goal() const { return Vx(M_PI, 0.0); }
  double stage_cost(int, const Vx& x, const Vu& u) const noexcept {
    return dt * (0.5 * q * (x - goal()).squaredNorm() + 0.5 * r * u(0) * u(0));
  }
  void stage_cost_derivatives(int, const Vx& x, const Vu& u, Vx& lx, Vu& lu, Mxx& lxx, Muu& luu,
                              Mux& lux) const noexcept {
    lx = dt * q * (x - goal());
    lu(0) = dt * r * u(0);
    lxx = dt * q * Mxx::Identity();
    luu(0, 0) = dt * r;
    lux.setZero();
  }
  double terminal_cost(const Vx& x) const noexcept { return 0.5 * qf * (x - goal()).squaredNorm(); }
  void terminal_cost_derivatives(const Vx& x, Vx& lx, Mxx& lxx) const noexcept {
    lx = qf * (x - goal());
    lxx = qf * Mxx::Identity();
  }
  void stage_constraints(int, const Vx&, const Vu& u, Vc& c) const noexcept {
    if constexpr (nc > 0) c << u(0) / u_max - 1.0, -u(0) / u_max - 1.0;
  }
  void stage_constraint_jacobians(int k, const Vx& x, const Vu& u, Vc& c, Mcx& cx,
                                  Mcu& cu) const noexcept {
    if constexpr (nc > 0) {
      stage_constraints(k, x, u, c);
      cx.setZero();
      cu << 1.0 / u_max, -1.0 / u_max;
    }
  }
  int stage_family(int) const noexcept { return 0; }
};

/// The iterations a solve reports through `set_callback(&record_iteration)`.
std::vector<excaplan::solver::IterationRecord> g_records;
[[maybe_unused]] void record_iteration(const excaplan::solver::IterationRecord& r, void*) noexcept {
  try {
    g_records.push_back(r);
  } catch (...) {
  }
}

}  // namespace
}  // namespace solver_test
