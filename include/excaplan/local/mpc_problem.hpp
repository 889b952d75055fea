#pragma once
/// @file mpc_problem.hpp
/// @brief The feedback-linearised MPC problem of eq. (14) (docs/design.md, eqs. (12)-(14)) in the
///        form the augmented-Lagrangian DDP solver (solver/al_ddp.hpp) expects.
///
/// State x = [q_L; qdot_L] (8), virtual input v = qddot_L (4). The plant's input is
/// u = FL(x, v) = h_L(x) + M_L(x) v - Delta_hat_L, which turns eq. (3) into the double
/// integrator of eq. (13); its exact discretisation with zero-order hold on v is
///     x_{k+1} = A_d x_k + B_d v_k,  A_d = [I, dt I; 0, I],  B_d = [dt^2/2 I; dt I].
/// Cost (eq. 14): ||x_N - x_r,N||_P^2 + sum_k ||x_k - x_r,k||_Q^2 + ||v_k - a_r,k||_R^2,
/// with a_r,k the reference acceleration when the reference has one (feed-forward; a_r = 0 is
/// the cost exactly as printed), all multiplied by a constant `cost_scale` that only balances
/// the cost against the order-one constraints of the augmented Lagrangian. The constraints are
/// eq. (10) through PhysicalConstraints (17 per stage, 8 terminal; see constraints.hpp), with
/// u = FL(x_k, v_k), the disturbance estimate held constant over the horizon.
///
/// Where the time goes, and what is saved:
/// - the model (FL and its Jacobian) is the only expensive part. Values use
///   CylinderDynamics::inverse_dynamics (the line search needs nothing else); the Jacobian
///   CylinderDynamics::inverse_dynamics_jacobian is evaluated at most once per stage and
///   backward pass, inside stage_constraint_jacobians() (the curvature term reads the same
///   evaluation). A per-stage cache keyed on the exact point (x_k, v_k) skips it when a
///   backward pass revisits a point: after a rejected step, after a multiplier update (the
///   trajectory is unchanged) and, with shift_cache(), after a warm-start shift when the plant
///   followed the plan.
/// - stage 0: x_0 is fixed, so FL is affine in v_0 there: M_L(x_0) and h_L(x_0) are computed
///   once per solve (set_initial_state()) and stage 0 costs a 4x4 product. Its x-Jacobian is not
///   needed by the solver (dx_0 = 0) and is returned as zero for the force and power rows.
/// - the model is evaluated at q_L clamped to the strokes widened by `model_margin`, so that a
///   trial state far outside the strokes (an infeasible start, a long line-search step) never
///   reaches a configuration where the linkage does not assemble (NaN).

#include "excaplan/common.hpp"
#include "excaplan/local/constraints.hpp"
#include "excaplan/model/cylinder_dynamics.hpp"
#include "excaplan/solver/al_ddp.hpp"

#include <Eigen/Core>

#include <cmath>
#include <cstddef>
#include <vector>

namespace excaplan::local {

/// @brief Weights of eq. (14) written as tolerated deviations per coordinate
///        [swing, boom, arm, bucket]: Q = diag(1/sigma_q^2, 1/sigma_qdot^2), R = diag(1/sigma_v^2).
///
/// The defaults are a fixed fraction of each coordinate's velocity range (default
/// velocity_max: 1.05 rad/s, 0.28-0.35, 0.4, 0.45-0.5 m/s): sigma_q = 30 ms, sigma_qdot = 0.15 s
/// and sigma_v = 1/0.7 s^-1 times the velocity scale (≈ 1 cm, 5 cm/s, 0.5 m/s^2 on the boom).
/// Per joint this is an LQ tracker with natural frequency (sigma_v/sigma_q)^(1/2) ≈ 6.9 rad/s
/// and damping ≈ 1: tight tracking (a 1 cm error is worth 0.5 m/s^2 of extra acceleration)
/// while v stays smooth at the 20 ms step. P is the infinite-horizon cost-to-go of the same
/// Q, R (discrete Riccati equation) times terminal_scale.
struct MpcWeights {
  Eigen::Vector4d position_scale{0.0315, 0.0105, 0.012, 0.015};  ///< sigma_q: rad, m, m, m
  Eigen::Vector4d velocity_scale{0.1575, 0.0525, 0.06, 0.075};   ///< sigma_qdot: rad/s, m/s
  Eigen::Vector4d acceleration_scale{1.5, 0.5, 0.571, 0.714};    ///< sigma_v: rad/s^2, m/s^2
  double terminal_scale = 1.0;                                   ///< P = terminal_scale * P_inf
  /// @brief Factor on the whole cost: 1/N keeps the total cost of a tracking error of one
  ///        sigma at order one, the scale of the normalised constraints.
  double cost_scale = 0.02;
};

/// @brief Exact zero-order-hold discretisation of the double integrator of eq. (13).
void double_integrator(double dt, Eigen::Matrix<double, 8, 8>& A, Eigen::Matrix<double, 8, 4>& B) noexcept;

/// @brief Stabilising solution of the discrete algebraic Riccati equation
///        P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA, by fixed-point iteration (set-up time only).
/// @throws excaplan::invalid_argument when it does not converge.
Eigen::Matrix<double, 8, 8> riccati_cost_to_go(const Eigen::Matrix<double, 8, 8>& A, const Eigen::Matrix<double, 8, 4>& B,
                                               const Eigen::Matrix<double, 8, 8>& Q, const Eigen::Matrix4d& R);

/// @brief The AlDdp problem of eq. (14): double-integrator dynamics, quadratic tracking cost,
///        the 17 stage and 8 terminal constraints of eq. (10) through u = FL(x, v).
///
/// Data (reference samples, disturbance estimate, payload, initial state) are set between
/// solves; the solver-facing members are const, noexcept and allocation-free. They update a
/// per-stage model-Jacobian cache (mutable), so one problem serves one solver at a time.
class FlMpcProblem : public solver::DdpTypes<8, 4, ConstraintIndex::stage_count, ConstraintIndex::terminal_count> {
 public:
  static constexpr int nx = 8, nu = 4;
  static constexpr int nc = ConstraintIndex::stage_count;
  static constexpr int nct = ConstraintIndex::terminal_count;
  static constexpr int nfamilies = kConstraintFamilies;
  static constexpr bool linear_time_invariant = true;

  /// @param dynamics the cylinder-space model (kept by pointer: must outlive the problem)
  /// @param limits the limits of eq. (10)
  /// @param horizon N >= 1
  /// @param dt step > 0 (s)
  /// @param weights cost weights
  /// @param flow_smoothing eps of the smooth max of eq. (10d)
  /// @param model_margin widening (m) of the strokes inside which the model is evaluated
  /// @throws excaplan::invalid_argument on bad sizes, weights or a model that is not finite at
  ///         the widened stroke corners.
  FlMpcProblem(const CylinderDynamics& dynamics, const Limits& limits, int horizon, double dt,
               const MpcWeights& weights = MpcWeights{},
               double flow_smoothing = PhysicalConstraints::kDefaultFlowSmoothing, double model_margin = 0.05);

  // ---- data ------------------------------------------------------------------------------------

  /// @brief Replaces the weights (recomputes P). Throws on non-positive scales.
  void set_weights(const MpcWeights& w);

  /// @brief Reference samples x_r,k (k = 0..N) and acceleration feed-forwards a_r,k (k = 0..N-1).
  Vx& reference_state(int k) noexcept { return x_ref_[static_cast<std::size_t>(k)]; }
  Vu& reference_acceleration(int k) noexcept { return a_ref_[static_cast<std::size_t>(k)]; }
  const Vx& reference_state(int k) const noexcept { return x_ref_[static_cast<std::size_t>(k)]; }
  const Vu& reference_acceleration(int k) const noexcept { return a_ref_[static_cast<std::size_t>(k)]; }

  /// @brief Disturbance estimate Delta_hat_L, held over the horizon, and the payload mass (kg).
  void set_disturbance(const Vu& delta_hat_L, double payload_mass) noexcept {
    delta_ = delta_hat_L;
    if (payload_mass != payload_) invalidate_cache();  // the model Jacobian depends on it
    payload_ = payload_mass;
  }

  /// @brief Moves the model-Jacobian cache one stage forward, as AlDdp::shift() does with the
  ///        trajectory, so that a warm start that revisits the shifted points reuses them.
  ///        Only an optimisation: entries are used only for exactly the point they were
  ///        computed at.
  void shift_cache() noexcept {
    for (std::size_t k = 0; k + 1 < cache_.size(); ++k) cache_[k] = cache_[k + 1];
    if (!cache_.empty()) cache_.back().valid = false;
  }
  /// @brief Forgets every cached model Jacobian.
  void invalidate_cache() noexcept {
    for (auto& e : cache_) e.valid = false;
  }
  /// @brief Counters: model Jacobians evaluated, and reused from the cache, since construction.
  long model_jacobian_evaluations() const noexcept { return model_jacobians_; }
  long model_jacobian_reuses() const noexcept { return cache_hits_; }
  const Vu& disturbance() const noexcept { return delta_; }
  double payload_mass() const noexcept { return payload_; }

  /// @brief The initial state of the next solve: caches M_L(x_0) and h_L(x_0) for stage 0.
  ///        Call after set_disturbance() (the cache does not depend on Delta_hat_L, but on the
  ///        payload).
  void set_initial_state(const Vx& x0) noexcept;

  // ---- FL ----------------------------------------------------------------------------------------

  /// @brief u = FL(x, v) = h_L + M_L v - Delta_hat_L (model at the clamped q_L).
  Vu feedback_linearization(const Vx& x, const Vu& v) const noexcept;

  /// @brief The affine form of FL at x: u = M v + h with M = M_L, h = h_L - Delta_hat_L.
  void feedback_linearization_terms(const Vx& x, Eigen::Matrix4d& M, Vu& h) const noexcept;

  /// @brief q_L clamped to the widened strokes (the point where the model is evaluated).
  Eigen::Vector4d clamped(const Eigen::Vector4d& q) const noexcept {
    Eigen::Vector4d c = q;
    for (int j = 1; j < 4; ++j) c(j) = std::min(std::max(q(j), q_lo_(j)), q_hi_(j));
    return c;
  }

  // ---- AlDdp problem concept -------------------------------------------------------------------

  void dynamics(int, const Vx& x, const Vu& v, Vx& x_next) const noexcept {
    const double h = dt_, h2 = 0.5 * dt_ * dt_;
    x_next.head<4>() = x.head<4>() + h * x.tail<4>() + h2 * v;
    x_next.tail<4>() = x.tail<4>() + h * v;
  }
  void dynamics_jacobians(int, const Vx&, const Vu&, Mxx& A, Mxu& B) const noexcept {
    A = A_;
    B = B_;
  }

  /// @brief Optional AlDdp members: the Riccati products through A_d and B_d, whose 4 x 4
  ///        blocks are multiples of I, in O(nx^2) instead of O(nx^3).
  void add_value_gradient(int, const Vx& vx, Vx& qx, Vu& qu) const noexcept {
    const double h = dt_, a = 0.5 * dt_ * dt_;
    qx.head<4>() += vx.head<4>();
    qx.tail<4>() += h * vx.head<4>() + vx.tail<4>();
    qu += a * vx.head<4>() + h * vx.tail<4>();
  }
  void add_value_hessian(int, const Mxx& vxx, Mxx& qxx, Mux& qux, Muu& quu) const noexcept;

  double stage_cost(int k, const Vx& x, const Vu& v) const noexcept;
  void stage_cost_derivatives(int k, const Vx& x, const Vu& v, Vx& lx, Vu& lu, Mxx& lxx, Muu& luu, Mux& lux) const noexcept;
  double terminal_cost(const Vx& x) const noexcept {
    const Vx e = x - x_ref_[static_cast<std::size_t>(n_)];
    return e.dot(P_ * e);
  }
  void terminal_cost_derivatives(const Vx& x, Vx& lx, Mxx& lxx) const noexcept {
    lx.noalias() = 2.0 * (P_ * (x - x_ref_[static_cast<std::size_t>(n_)]));
    lxx = 2.0 * P_;
  }

  void stage_constraints(int k, const Vx& x, const Vu& v, Vc& c) const noexcept {
    constraints_.input_values(x, input(k, x, v), c);
    constraints_.state_values(x, true, c.segment<8>(ConstraintIndex::state_only_begin));
  }

  void stage_constraint_jacobians(int k, const Vx& x, const Vu& v, Vc& c, Mcx& cx, Mcu& cu) const noexcept;

  /// @brief Curvature sum_i w_i d^2 c_i of the constraints that Gauss-Newton misses (optional
  ///        AlDdp member, called after stage_constraint_jacobians() at the same point):
  ///        - flows: the exact (diagonal, positive) curvature of the smoothed flows, whose kink
  ///          at zero speed would otherwise make the steps overshoot;
  ///        - power: p = qdot^T (M_L v + h_L) is bilinear in (qdot, v), with cross curvature
  ///          M_L; the indefinite [0, M; M, 0] is replaced by the positive semidefinite majorant
  ///          [g M, M; M, M/g], tight where |dv| = g |dqdot|; g = mean sqrt(sigma_v/sigma_q)
  ///          of the weights (about 7 s^-1, the tracker's own bandwidth), so that the model
  ///          never under-estimates the penalty's curvature;
  ///        - force rows are left to Gauss-Newton (affine in v, mildly curved in x).
  void stage_constraint_hessian(int k, const Vx& x, const Vu& v, const Vc& w, Mxx& hxx, Muu& huu, Mux& hux) const noexcept;
  void terminal_constraint_hessian(const Vx& x, const Vct& w, Mxx& hxx) const noexcept;

  void terminal_constraints(const Vx& x, Vct& c) const noexcept { constraints_.terminal_values(x, true, c); }
  void terminal_constraint_jacobian(const Vx& x, Vct& c, Mctx& cx) const noexcept {
    constraints_.terminal_values(x, true, c);
    constraints_.terminal_jacobian(x, cx);
  }

  int stage_family(int i) const noexcept { return static_cast<int>(ConstraintIndex::stage_family(i)); }
  int terminal_family(int i) const noexcept { return static_cast<int>(ConstraintIndex::terminal_family(i)); }

  // ---- accessors ---------------------------------------------------------------------------------

  int horizon() const noexcept { return n_; }
  double dt() const noexcept { return dt_; }
  const PhysicalConstraints& constraints() const noexcept { return constraints_; }
  const CylinderDynamics& cylinder_dynamics() const noexcept { return *dyn_; }
  const MpcWeights& weights() const noexcept { return weights_; }
  const Mxx& A() const noexcept { return A_; }
  const Mxu& B() const noexcept { return B_; }
  /// @brief Q, R (diagonal) and P as used in the cost, cost_scale included.
  const Mxx& Q() const noexcept { return Q_; }
  Muu R() const noexcept { return Muu(R_.asDiagonal()); }
  const Mxx& P() const noexcept { return P_; }
  const Vx& initial_state() const noexcept { return x0_; }

 private:
  /// The model's u, du/dx, du/dv at (x, v) for stage k, from the per-stage cache when the
  /// point is the one evaluated last at this stage (a rejected step, a multiplier update and a
  /// shifted warm start all revisit points exactly), else evaluated and stored.
  const CylinderDynamics::InverseDynamicsJacobian& model_jacobian(int k, const Vx& x, const Vu& v, bool count = true) const noexcept;

  /// u at stage k: the cached affine map at x_0, the model elsewhere.
  Vu input(int k, const Vx& x, const Vu& v) const noexcept {
    if (k == 0 && x == x0_) return h0_ + M0_ * v - delta_;
    return feedback_linearization(x, v);
  }

  const CylinderDynamics* dyn_;
  PhysicalConstraints constraints_;
  int n_;
  double dt_;
  MpcWeights weights_;
  Mxx A_, Q_, P_;
  Mxu B_;
  Vx Qd_;
  Vu R_;  // diagonal of R
  Eigen::Vector4d q_lo_, q_hi_;
  solver::detail::aligned_vector<Vx> x_ref_;
  solver::detail::aligned_vector<Vu> a_ref_;
  Vu delta_;
  double payload_ = 0.0;
  Vx x0_;
  Eigen::Matrix4d M0_;
  Vu h0_;
  double power_ratio_ = 7.0;
  struct JacobianCache {
    Vx x = Vx::Zero();
    Vu v = Vu::Zero();
    CylinderDynamics::InverseDynamicsJacobian jac{};
    bool valid = false;
  };
  mutable solver::detail::aligned_vector<JacobianCache> cache_;
  mutable long model_jacobians_ = 0, cache_hits_ = 0;
};

}  // namespace excaplan::local

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/local/mpc_problem.hxx"
#else
// The MPC's solver is compiled once, in excaplan::compiled (src/local/mpc_solver.cpp).
extern template class excaplan::solver::AlDdp<excaplan::local::FlMpcProblem>;
#endif
