// The FL-MPC problem of eq. (14): constraint derivatives through u = FL(x, v) against finite
// differences, stage 0, the model Jacobian cache, the curvature terms and the clamped model.
#include <catch2/catch.hpp>

#include "local/mpc_fixtures.hpp"
#include "support/finite_diff.hpp"
#include "support/linear_algebra.hpp"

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

TEST_CASE("Stage constraint Jacobians through FL match finite differences (random states)",
          "[local][problem]") {
  FlMpcProblem p = make_problem();
  std::mt19937 rng(3);
  const Vu delta(2e4, -5e4, 3e4, -1e4);
  p.set_disturbance(delta, 800.0);
  for (int n = 0; n < 40; ++n) {
    const Vx x = random_state(rng);
    const Vu v = random_input(rng);
    Vc c, c_value;
    FlMpcProblem::Mcx cx;
    FlMpcProblem::Mcu cu;
    p.stage_constraint_jacobians(5, x, v, c, cx, cu);
    p.stage_constraints(5, x, v, c_value);
    CHECK((c - c_value).cwiseAbs().maxCoeff() < 1e-12);
    const Eigen::MatrixXd fx = excaplan::test::jacobian(
        [&](const Vx& y) {
          Vc out;
          p.stage_constraints(5, y, v, out);
          return out;
        },
        x);
    const Eigen::MatrixXd fv = excaplan::test::jacobian(
        [&](const Vu& w) {
          Vc out;
          p.stage_constraints(5, x, w, out);
          return out;
        },
        v);
    INFO("x = " << x.transpose() << ", v = " << v.transpose());
    for (int i = 0; i < FlMpcProblem::nc; ++i) {
      const double scale = 1.0 + fx.row(i).cwiseAbs().maxCoeff() + fv.row(i).cwiseAbs().maxCoeff();
      CHECK((cx.row(i) - fx.row(i)).cwiseAbs().maxCoeff() < 1e-6 * scale);
      CHECK((cu.row(i) - fv.row(i)).cwiseAbs().maxCoeff() < 1e-6 * scale);
    }
    // u is FL with the disturbance estimate subtracted (eq. 13's control law).
    const Vu u = p.feedback_linearization(x, v);
    const Vu id = default_model().cylinder_dynamics().inverse_dynamics(Eigen::Vector4d(x.head<4>()),
                                                                       Eigen::Vector4d(x.tail<4>()), v, 800.0);
    CHECK((u - (id - delta)).cwiseAbs().maxCoeff() < 1e-9 * id.cwiseAbs().maxCoeff());
  }
}

TEST_CASE("Stage 0: FL is affine in v_0 from the cached M_L(x0), h_L(x0); state rows fixed",
          "[local][problem]") {
  FlMpcProblem p = make_problem();
  std::mt19937 rng(4);
  p.set_disturbance(Vu(1e3, 2e4, -3e4, 5e3), 300.0);
  const Vx x0 = random_state(rng);
  p.set_initial_state(x0);
  for (int n = 0; n < 10; ++n) {
    const Vu v = random_input(rng);
    Vc c0, c_model;
    FlMpcProblem::Mcx cx;
    FlMpcProblem::Mcu cu;
    p.stage_constraints(0, x0, v, c0);
    p.stage_constraints(1, x0, v, c_model);  // stage 1 always goes through the model
    CHECK((c0 - c_model).cwiseAbs().maxCoeff() < 1e-9);
    p.stage_constraint_jacobians(0, x0, v, c0, cx, cu);
    const Eigen::MatrixXd fv = excaplan::test::jacobian(
        [&](const Vu& w) {
          Vc out;
          p.stage_constraints(0, x0, w, out);
          return out;
        },
        v);
    CHECK((cu - fv).cwiseAbs().maxCoeff() < 1e-6 * (1.0 + fv.cwiseAbs().maxCoeff()));
    // x_0 is fixed: the solver needs no x-Jacobian of the input rows there.
    CHECK(cx.topRows<ConstraintIndex::state_only_begin>().isZero());
    // Strokes and flows do not depend on v_0: zero u-Jacobian, which the solver treats as fixed.
    CHECK(cu.bottomRows<8>().isZero());
  }
  // Another state at stage 0 (not the cached x0) falls back to the model.
  const Vx other = random_state(rng);
  const Vu v = random_input(rng);
  Vc a, b;
  p.stage_constraints(0, other, v, a);
  p.stage_constraints(2, other, v, b);
  CHECK(a == b);
}

TEST_CASE("The model Jacobian is evaluated once per point and reused exactly", "[local][problem]") {
  FlMpcProblem p = make_problem(6);
  std::mt19937 rng(6);
  Vc c1, c2;
  FlMpcProblem::Mcx cx1, cx2;
  FlMpcProblem::Mcu cu1, cu2;
  const Vx x = random_state(rng);
  const Vu v = random_input(rng);
  const long e0 = p.model_jacobian_evaluations();
  p.stage_constraint_jacobians(3, x, v, c1, cx1, cu1);
  CHECK(p.model_jacobian_evaluations() == e0 + 1);
  const long r0 = p.model_jacobian_reuses();
  p.stage_constraint_jacobians(3, x, v, c2, cx2, cu2);  // same point: from the cache
  CHECK(p.model_jacobian_evaluations() == e0 + 1);
  CHECK(p.model_jacobian_reuses() == r0 + 1);
  CHECK(cx1 == cx2);
  CHECK(cu1 == cu2);
  Vx y = x;
  y(5) += 1e-9;  // any other point is evaluated afresh
  p.stage_constraint_jacobians(3, y, v, c2, cx2, cu2);
  CHECK(p.model_jacobian_evaluations() == e0 + 2);
  // shift_cache(): stage 3's entry serves stage 2 next.
  p.stage_constraint_jacobians(3, x, v, c1, cx1, cu1);
  p.shift_cache();
  const long e1 = p.model_jacobian_evaluations();
  p.stage_constraint_jacobians(2, x, v, c2, cx2, cu2);
  CHECK(p.model_jacobian_evaluations() == e1);
  CHECK(cx1 == cx2);
  // A new payload invalidates everything.
  p.set_disturbance(Vu::Zero(), 1000.0);
  p.stage_constraint_jacobians(2, x, v, c2, cx2, cu2);
  CHECK(p.model_jacobian_evaluations() == e1 + 1);
}

TEST_CASE("Constraint curvature: exact for the flows, a PSD majorant for the power", "[local][problem]") {
  FlMpcProblem p = make_problem();
  std::mt19937 rng(8);
  for (int n = 0; n < 10; ++n) {
    const Vx x = random_state(rng);
    const Vu v = random_input(rng);
    Vc c, w = Vc::Zero();
    FlMpcProblem::Mcx cx;
    FlMpcProblem::Mcu cu;
    p.stage_constraint_jacobians(7, x, v, c, cx, cu);
    FlMpcProblem::Mxx hxx;
    FlMpcProblem::Muu huu;
    FlMpcProblem::Mux hux;
    // Flow rows only: d/dx of w^T c_x equals hxx.
    w(ConstraintIndex::flow) = 2.0;
    w(ConstraintIndex::flow + 1) = 0.5;
    p.stage_constraint_hessian(7, x, v, w, hxx, huu, hux);
    const Eigen::MatrixXd H = excaplan::test::jacobian(
        [&](const Vx& y) {
          Vc cc;
          FlMpcProblem::Mcx jx;
          FlMpcProblem::Mcu ju;
          p.stage_constraint_jacobians(7, y, v, cc, jx, ju);
          Eigen::Matrix<double, 8, 1> g = (w.transpose() * jx).transpose();
          return g;
        },
        x);
    CHECK((hxx - H).cwiseAbs().maxCoeff() < 1e-5 * (1.0 + H.cwiseAbs().maxCoeff()));
    CHECK(huu.isZero());
    CHECK(hux.isZero());

    // Power row: the cross block is the exact d2p/(dv dqdot) = M_L / p_max, and the whole
    // [hxx, hux'; hux, huu] is positive semidefinite.
    w.setZero();
    w(ConstraintIndex::power) = 3.0;
    p.stage_constraint_hessian(7, x, v, w, hxx, huu, hux);
    const Eigen::MatrixXd cross = excaplan::test::jacobian(
        [&](const Vu& vv) {
          Vc cc;
          FlMpcProblem::Mcx jx;
          FlMpcProblem::Mcu ju;
          p.stage_constraint_jacobians(7, x, vv, cc, jx, ju);
          return Eigen::Vector4d(3.0 * jx.row(ConstraintIndex::power).tail<4>().transpose());
        },
        v);
    CHECK((hux.rightCols<4>() - cross.transpose()).cwiseAbs().maxCoeff() <
          1e-5 * (1.0 + cross.cwiseAbs().maxCoeff()));
    Eigen::Matrix<double, 12, 12> K;
    K << hxx, hux.transpose(), hux, huu;
    CHECK(excaplan::test::min_symmetric_eigenvalue(K) > -1e-9 * K.norm());
  }
}

TEST_CASE("The model is clamped beyond the widened strokes: finite and flat there", "[local][problem]") {
  FlMpcProblem p = make_problem();
  const excaplan::Limits& lim = default_model().limits();
  Vx x = Vx::Zero();
  x.segment<3>(1) = lim.cylinder_length_max + Eigen::Vector3d::Constant(0.5);  // far beyond
  x.tail<4>() << 0.1, 0.2, 0.3, 0.1;
  const Vu v(0.5, -0.5, 0.5, 1.0);
  Vc c;
  FlMpcProblem::Mcx cx;
  FlMpcProblem::Mcu cu;
  p.stage_constraints(4, x, v, c);
  CHECK(c.allFinite());
  CHECK(c(ConstraintIndex::stroke_upper) > 0.3);  // the stroke rows see the true q_L
  p.stage_constraint_jacobians(4, x, v, c, cx, cu);
  CHECK(cx.allFinite());
  CHECK(cu.allFinite());
  for (int j = 1; j < 4; ++j) CHECK(cx.topRows<8>().col(j).isZero());  // the model no longer moves
  CHECK(cx(ConstraintIndex::stroke_upper, 1) > 0.0);
}
