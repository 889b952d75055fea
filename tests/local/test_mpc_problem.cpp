// The FL-MPC problem of eq. (14): exact discretisation, Riccati terminal weight and cost
// derivatives against finite differences (constraints: test_mpc_constraints.cpp).
#include <catch2/catch.hpp>

#include "local/mpc_fixtures.hpp"
#include "support/finite_diff.hpp"
#include "support/linear_algebra.hpp"

#include <Eigen/Cholesky>

#include <random>

using excaplan::local::ConstraintIndex;
using excaplan::local::FlMpcProblem;
using excaplan::local::Vector8d;
using excaplan::test::default_model;
using excaplan::test::make_problem;
using excaplan::test::random_input;
using excaplan::test::random_state;
using Vx = FlMpcProblem::Vx;
using Vu = FlMpcProblem::Vu;
using Vc = FlMpcProblem::Vc;

TEST_CASE("A_d, B_d are the exact discretisation of the double integrator (eq. 13)", "[local][problem]") {
  const double dt = 0.02;
  Eigen::Matrix<double, 8, 8> A;
  Eigen::Matrix<double, 8, 4> B;
  excaplan::local::double_integrator(dt, A, B);
  // Fine RK4 of xdot = A_c x + B_c v, v held, over one step, for unit initial states and inputs.
  Eigen::Matrix<double, 8, 8> Ac = Eigen::Matrix<double, 8, 8>::Zero();
  Ac.topRightCorner<4, 4>().setIdentity();
  Eigen::Matrix<double, 8, 4> Bc = Eigen::Matrix<double, 8, 4>::Zero();
  Bc.bottomRows<4>().setIdentity();
  const auto flow = [&](const Vx& x0, const Vu& v) {
    Vx x = x0;
    const int n = 2000;
    const double h = dt / n;
    for (int i = 0; i < n; ++i) {
      const Vx k1 = Ac * x + Bc * v;
      const Vx k2 = Ac * (x + 0.5 * h * k1) + Bc * v;
      const Vx k3 = Ac * (x + 0.5 * h * k2) + Bc * v;
      const Vx k4 = Ac * (x + h * k3) + Bc * v;
      x += (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4);
    }
    return x;
  };
  for (int j = 0; j < 8; ++j) CHECK((flow(Vx::Unit(j), Vu::Zero()) - A.col(j)).norm() < 1e-13);
  for (int j = 0; j < 4; ++j) CHECK((flow(Vx::Zero(), Vu::Unit(j)) - B.col(j)).norm() < 1e-13);

  const FlMpcProblem p = make_problem();
  std::mt19937 rng(1);
  for (int n = 0; n < 10; ++n) {
    const Vx x = random_state(rng);
    const Vu v = random_input(rng);
    Vx next;
    p.dynamics(3, x, v, next);
    CHECK((next - (A * x + B * v)).norm() < 1e-14);
  }
  CHECK(p.A() == A);
  CHECK(p.B() == B);
}

TEST_CASE("The structured Riccati products equal the dense ones through A_d, B_d", "[local][problem]") {
  static_assert(excaplan::solver::detail::has_value_products<FlMpcProblem>::value,
                "AlDdp would form the products densely");
  for (const double dt : {0.02, 0.1, 0.7}) {
    const FlMpcProblem p(default_model().cylinder_dynamics(), default_model().limits(), 10, dt);
    const Eigen::Matrix<double, 8, 8>& A = p.A();
    const Eigen::Matrix<double, 8, 4>& B = p.B();
    std::mt19937 rng(7);
    std::normal_distribution<double> n01;
    for (int trial = 0; trial < 20; ++trial) {
      Eigen::Matrix<double, 8, 8> V;
      for (int i = 0; i < 64; ++i) V(i) = n01(rng);
      V = (V + V.transpose()).eval();
      Vx vx, qx0, qx;
      Vu qu0, qu;
      for (int i = 0; i < 8; ++i) vx(i) = n01(rng), qx0(i) = n01(rng);
      for (int i = 0; i < 4; ++i) qu0(i) = n01(rng);
      Eigen::Matrix<double, 8, 8> qxx0, qxx;
      Eigen::Matrix<double, 4, 8> qux0, qux;
      Eigen::Matrix4d quu0, quu;
      for (int i = 0; i < 64; ++i) qxx0(i) = n01(rng);
      for (int i = 0; i < 32; ++i) qux0(i) = n01(rng);
      for (int i = 0; i < 16; ++i) quu0(i) = n01(rng);
      qx = qx0, qu = qu0, qxx = qxx0, qux = qux0, quu = quu0;
      p.add_value_gradient(3, vx, qx, qu);
      p.add_value_hessian(3, V, qxx, qux, quu);
      const double scale = V.norm() + vx.norm();
      CHECK((qx - (qx0 + A.transpose() * vx)).norm() <= 1e-14 * scale);
      CHECK((qu - (qu0 + B.transpose() * vx)).norm() <= 1e-14 * scale);
      CHECK((qxx - (qxx0 + A.transpose() * V * A)).norm() <= 1e-14 * scale);
      CHECK((qux - (qux0 + B.transpose() * V * A)).norm() <= 1e-14 * scale);
      CHECK((quu - (quu0 + B.transpose() * V * B)).norm() <= 1e-14 * scale);
    }
  }
}

TEST_CASE("The terminal weight P solves the discrete Riccati equation", "[local][problem]") {
  const FlMpcProblem p = make_problem();
  const Eigen::Matrix<double, 8, 8>& A = p.A();
  const Eigen::Matrix<double, 8, 4>& B = p.B();
  const Eigen::Matrix<double, 8, 8> Q = p.Q(), P = p.P();
  const Eigen::Matrix4d R = p.R();
  CHECK(excaplan::test::discrete_riccati_residual(A, B, Q, R, P).norm() < 1e-9 * P.norm());
  CHECK(P.isApprox(P.transpose()));
  CHECK(P.ldlt().isPositive());
  // Q, R as documented: 1/sigma^2 times cost_scale.
  const auto& w = p.weights();
  CHECK(Q(1, 1) == Approx(w.cost_scale / (w.position_scale(1) * w.position_scale(1))));
  CHECK(Q(5, 5) == Approx(w.cost_scale / (w.velocity_scale(1) * w.velocity_scale(1))));
  CHECK(R(2, 2) == Approx(w.cost_scale / (w.acceleration_scale(2) * w.acceleration_scale(2))));
  excaplan::local::MpcWeights bad;
  bad.position_scale(0) = 0.0;
  CHECK_THROWS_AS(FlMpcProblem(default_model().cylinder_dynamics(), default_model().limits(), 50, 0.02, bad),
                  excaplan::invalid_argument);
}

TEST_CASE("Cost derivatives match finite differences", "[local][problem]") {
  FlMpcProblem p = make_problem(10);
  std::mt19937 rng(2);
  for (int k = 0; k <= 10; ++k) p.reference_state(k) = random_state(rng);
  for (int k = 0; k < 10; ++k) p.reference_acceleration(k) = random_input(rng);
  for (int n = 0; n < 10; ++n) {
    const Vx x = random_state(rng);
    const Vu v = random_input(rng);
    Vx lx;
    Vu lu;
    FlMpcProblem::Mxx lxx;
    FlMpcProblem::Muu luu;
    FlMpcProblem::Mux lux;
    p.stage_cost_derivatives(4, x, v, lx, lu, lxx, luu, lux);
    const Eigen::VectorXd gx = excaplan::test::gradient([&](const Vx& y) { return p.stage_cost(4, y, v); }, x);
    const Eigen::VectorXd gu = excaplan::test::gradient([&](const Vu& w) { return p.stage_cost(4, x, w); }, v);
    CHECK((lx - gx).cwiseAbs().maxCoeff() < 1e-5 * (1.0 + lx.cwiseAbs().maxCoeff()));
    CHECK((lu - gu).cwiseAbs().maxCoeff() < 1e-5 * (1.0 + lu.cwiseAbs().maxCoeff()));
    CHECK(lux.isZero());
    const Eigen::MatrixXd hx = excaplan::test::jacobian(
        [&](const Vx& y) {
          Vx g;
          Vu gv;
          FlMpcProblem::Mxx a;
          FlMpcProblem::Muu b;
          FlMpcProblem::Mux c;
          p.stage_cost_derivatives(4, y, v, g, gv, a, b, c);
          return g;
        },
        x);
    CHECK((lxx - hx).cwiseAbs().maxCoeff() < 1e-6 * (1.0 + lxx.cwiseAbs().maxCoeff()));
    Vx tx;
    FlMpcProblem::Mxx txx;
    p.terminal_cost_derivatives(x, tx, txx);
    const Eigen::VectorXd tg = excaplan::test::gradient([&](const Vx& y) { return p.terminal_cost(y); }, x);
    CHECK((tx - tg).cwiseAbs().maxCoeff() < 1e-5 * (1.0 + tx.cwiseAbs().maxCoeff()));
    CHECK(txx.isApprox(2.0 * p.P()));
  }
}
