#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <catch2/catch.hpp>
#include <cmath>
#include <random>
#include <unsupported/Eigen/AutoDiff>

using namespace excaplan;
using excaplan::test::default_model;
using excaplan::test::machine;

namespace {
const double kDeg = M_PI / 180.0;
}

TEST_CASE("g_L(g_theta(q)) = q over the bijective region", "[linkage]") {
  const Linkage& l = default_model().linkage();
  for (const Eigen::Vector4d& q : test::random_joint_angles(2000, 11)) {
    const Eigen::Vector4d L = l.cylinder_lengths(q);
    CHECK(l.check_lengths(L, 1e-6) == LinkageStatus::ok);
    CHECK((l.joint_angles(L) - q).cwiseAbs().maxCoeff() < 1e-10);
  }
}

TEST_CASE("g_theta(g_L(L)) = L over the strokes", "[linkage]") {
  const Linkage& l = default_model().linkage();
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(2000, 12)) {
    const Eigen::Vector4d q = l.joint_angles(L);
    CHECK(l.check_angles(q, 1e-6) == LinkageStatus::ok);
    CHECK((l.cylinder_lengths(q) - L).cwiseAbs().maxCoeff() < 1e-10);
  }
}

TEST_CASE("stroke ends map to the joint ranges of the default machine", "[linkage]") {
  const Linkage& l = default_model().linkage();
  CHECK(l.theta_min()(kBoom) == Approx(-56.7 * kDeg).margin(0.1 * kDeg));
  CHECK(l.theta_max()(kBoom) == Approx(49.4 * kDeg).margin(0.1 * kDeg));
  CHECK(l.theta_min()(kArm) == Approx(28.0 * kDeg).margin(0.1 * kDeg));
  CHECK(l.theta_max()(kArm) == Approx(155.6 * kDeg).margin(0.1 * kDeg));
  CHECK(l.theta_min()(kBucket) == Approx(-30.0 * kDeg).margin(0.1 * kDeg));
  CHECK(l.theta_max()(kBucket) == Approx(145.0 * kDeg).margin(0.1 * kDeg));
}

TEST_CASE("monotone maps: extension raises the boom, crowds the arm, curls the bucket", "[linkage]") {
  const Linkage& l = default_model().linkage();
  for (const Eigen::Vector4d& q : test::random_joint_angles(500, 13, 0.0)) {
    const auto s = l.evaluate_angles(q);
    CHECK(s.dL_dtheta(kSwing) == 1.0);
    CHECK(s.dL_dtheta(kBoom) < 0.0);
    CHECK(s.dL_dtheta(kArm) > 0.0);
    CHECK(s.dL_dtheta(kBucket) > 0.0);
  }
}

TEST_CASE("J_theta and its derivative match central finite differences", "[linkage][derivatives]") {
  const Linkage& l = default_model().linkage();
  for (const Eigen::Vector4d& q : test::random_joint_angles(200, 14)) {
    const Eigen::MatrixXd fd = test::jacobian([&](const Eigen::Vector4d& x) { return l.cylinder_lengths(x); }, q);
    CHECK(test::max_relative_error(l.jacobian_theta(q), fd) < 1e-7);
    const Eigen::MatrixXd fd2 = test::jacobian(
        [&](const Eigen::Vector4d& x) { return Eigen::Vector4d(l.evaluate_angles(x).dL_dtheta); }, q);
    CHECK(test::max_relative_error(Eigen::Vector4d(l.evaluate_angles(q).d2L_dtheta2), Eigen::Vector4d(fd2.diagonal())) < 1e-6);
  }
}

TEST_CASE("third derivatives of L(theta) and theta(L) match finite differences of the second", "[linkage][derivatives]") {
  ON_BOTH_MACHINES();
  const Linkage& l = machine().linkage();
  for (const Eigen::Vector4d& q : test::random_joint_angles(100, 17, 1e-3)) {
    const Eigen::MatrixXd fd = test::jacobian(
        [&](const Eigen::Vector4d& x) { return Eigen::Vector4d(l.evaluate_angles(x).d2L_dtheta2); }, q);
    const Eigen::Vector4d d3 = l.evaluate_angles(q).d3L_dtheta3;
    CHECK(d3(0) == 0.0);
    CHECK((d3 - Eigen::Vector4d(fd.diagonal())).cwiseAbs().maxCoeff() <
          1e-6 * (1.0 + fd.diagonal().cwiseAbs().maxCoeff()));
  }
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(100, 18, 1e-3)) {
    const LinkageState<double> s = l.evaluate_lengths(L);
    // The same linkage state from both directions, then theta'''(L) against differences of theta''.
    CHECK((s.d3L_dtheta3 - l.evaluate_angles(s.q_theta).d3L_dtheta3).cwiseAbs().maxCoeff() <
          1e-9 * (1.0 + s.d3L_dtheta3.cwiseAbs().maxCoeff()));
    const Eigen::MatrixXd fd = test::jacobian(
        [&](const Eigen::Vector4d& x) { return Eigen::Vector4d(l.evaluate_lengths(x).d2theta_dL2()); }, L);
    CHECK((s.d3theta_dL3() - Eigen::Vector4d(fd.diagonal())).cwiseAbs().maxCoeff() <
          1e-6 * (1.0 + fd.diagonal().cwiseAbs().maxCoeff()));
  }
}

TEST_CASE("the linkage's cos and sin of the pitch joints are those of its angles", "[linkage]") {
  ON_BOTH_MACHINES();
  const Linkage& l = machine().linkage();
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(200, 19, 0.0)) {
    const LinkageState<double> s = l.evaluate_lengths(L);
    for (int j = 0; j < 3; ++j) {
      CHECK(std::abs(s.pitch_cos(j) - std::cos(s.q_theta(j + 1))) < 1e-12);
      CHECK(std::abs(s.pitch_sin(j) - std::sin(s.q_theta(j + 1))) < 1e-12);
    }
    // Without the angles: the same state, bit for bit, but for the pitch angles (NaN).
    const LinkageState<double> t = l.evaluate_lengths<false>(L);
    CHECK(t.q_theta(0) == s.q_theta(0));
    CHECK(t.q_theta.tail<3>().array().isNaN().all());
    CHECK((t.pitch_cos.array() == s.pitch_cos.array()).all());
    CHECK((t.pitch_sin.array() == s.pitch_sin.array()).all());
    CHECK((t.dL_dtheta.array() == s.dL_dtheta.array()).all());
    CHECK((t.d2L_dtheta2.array() == s.d2L_dtheta2.array()).all());
    CHECK((t.d3L_dtheta3.array() == s.d3L_dtheta3.array()).all());
  }
}

TEST_CASE("J_L is the inverse of J_theta and matches finite differences of g_L", "[linkage][derivatives]") {
  const Linkage& l = default_model().linkage();
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(200, 15, 1e-3)) {
    const Eigen::Matrix4d JL = l.jacobian_L(L);
    const Eigen::MatrixXd fd = test::jacobian([&](const Eigen::Vector4d& x) { return l.joint_angles(x); }, L);
    CHECK(test::max_relative_error(JL, fd) < 1e-7);
    CHECK((JL * l.jacobian_theta(l.joint_angles(L)) - Eigen::Matrix4d::Identity()).norm() < 1e-10);
  }
}

TEST_CASE("Jdot_L qdot_L is the curvature term of qddot_theta", "[linkage][derivatives]") {
  // Along L(t) = L0 + t v: qddot_theta(0) = Jdot_L v (no qddot_L term).
  const Linkage& l = default_model().linkage();
  std::mt19937 rng(16);
  for (const Eigen::Vector4d& L0 : test::random_cylinder_lengths(100, 16, 1e-2)) {
    const Eigen::Vector4d v = test::random_velocity(rng, 0.3);
    const double h = 1e-4;
    const Eigen::Vector4d fd = (l.joint_angles(Eigen::Vector4d(L0 + h * v)) - 2.0 * l.joint_angles(L0) +
                                l.joint_angles(Eigen::Vector4d(L0 - h * v))) / (h * h);
    CHECK((l.velocity_product(L0, v) - fd).cwiseAbs().maxCoeff() < 1e-5);
  }
}

TEST_CASE("AutoDiffScalar derivatives of g_theta and g_L equal the analytic Jacobians", "[linkage][autodiff]") {
  using AD = Eigen::AutoDiffScalar<Eigen::Vector4d>;
  const Linkage& l = default_model().linkage();
  for (const Eigen::Vector4d& q : test::random_joint_angles(50, 17)) {
    Vector4<AD> qa;
    for (int i = 0; i < 4; ++i) qa(i) = AD(q(i), 4, i);
    const Vector4<AD> La = l.cylinder_lengths(qa);
    Eigen::Matrix4d J;
    for (int i = 0; i < 4; ++i) J.row(i) = La(i).derivatives().transpose();
    CHECK((J - l.jacobian_theta(q)).cwiseAbs().maxCoeff() < 1e-10);

    const Eigen::Vector4d L = l.cylinder_lengths(q);
    Vector4<AD> Lad;
    for (int i = 0; i < 4; ++i) Lad(i) = AD(L(i), 4, i);
    const Vector4<AD> qb = l.joint_angles(Lad);
    for (int i = 0; i < 4; ++i) J.row(i) = qb(i).derivatives().transpose();
    CHECK((J - l.jacobian_L(L)).cwiseAbs().maxCoeff() < 1e-9);
  }
}

TEST_CASE("lengths outside the strokes and angles outside the region give a status", "[linkage][errors]") {
  const Linkage& l = default_model().linkage();
  const Eigen::Vector4d good(0.0, 3.0, 3.5, 2.2);
  Eigen::Vector4d q;
  CHECK(l.try_joint_angles(good, q) == LinkageStatus::ok);
  Eigen::Vector4d bad = good;
  bad(kArm) = 4.3;
  CHECK(l.check_lengths(bad) == LinkageStatus::out_of_stroke);
  q.setConstant(7.0);
  CHECK(l.try_joint_angles(bad, q) == LinkageStatus::out_of_stroke);
  CHECK(q(0) == 7.0);  // untouched
  bad = good;
  bad(kBoom) = std::numeric_limits<double>::quiet_NaN();
  CHECK(l.check_lengths(bad) == LinkageStatus::not_finite);
  bad = good;
  bad(kSwing) = 4.0;
  CHECK(l.check_lengths(bad) == LinkageStatus::out_of_stroke);

  Eigen::Vector4d angles(0.0, 0.0, 90 * kDeg, 0.0);
  CHECK(l.check_angles(angles) == LinkageStatus::ok);
  angles(kBucket) = 150 * kDeg;
  CHECK(l.check_angles(angles) == LinkageStatus::out_of_range);
  Eigen::Vector4d L;
  CHECK(l.try_cylinder_lengths(angles, L) == LinkageStatus::out_of_range);
  angles(kBucket) = std::numeric_limits<double>::infinity();
  CHECK(l.check_angles(angles) == LinkageStatus::not_finite);
  CHECK(std::string(to_string(LinkageStatus::out_of_stroke)) == "out_of_stroke");
}

TEST_CASE("a linkage that cannot be assembled over its stroke is rejected at construction", "[linkage][errors]") {
  MachineParameters m = hx300l_class();
  m.limits.cylinder_length_max(2) = 4.0;  // the bucket four-bar cannot reach this
  CHECK_THROWS_WITH(Linkage(m), Catch::Contains("bucket cylinder"));
  m = hx300l_class();
  m.limits.cylinder_length_min(0) = 0.1;
  CHECK_THROWS_WITH(Linkage(m), Catch::Contains("boom cylinder"));
}

TEST_CASE("the bucket four-bar closes: link lengths hold at the solved pins", "[linkage]") {
  const MachineParameters& p = default_model().parameters();
  const BucketLinkage& b = default_model().linkage().bucket();
  for (const Eigen::Vector4d& q : test::random_joint_angles(200, 18, 0.0)) {
    const auto pins = b.pins_from_angle(q(kBucket));
    CHECK((pins.J - p.geometry.guide_link_pivot_in_arm).norm() == Approx(p.geometry.guide_link_length).epsilon(1e-12));
    CHECK((pins.J - pins.L).norm() == Approx(p.geometry.h_link_length).epsilon(1e-12));
    // The same pins from the length, with the L-pin side rule of docs/design.md, eq. (1).
    const auto back = b.pins_from_length(b.length(q(kBucket)).value);
    CHECK((back.J - pins.J).norm() < 1e-9);
    CHECK((back.L - pins.L).norm() < 1e-9);
    const Eigen::Vector2d Q(p.geometry.arm_length, 0.0);
    CHECK(cross2(Eigen::Vector2d(Q - pins.J), Eigen::Vector2d(pins.L - pins.J)) > 0.0);
  }
}

TEST_CASE("detail::atan2 matches std::atan2 with exact first and second AD derivatives",
          "[linkage][autodiff]") {
  // Eigen's own AD atan2 allocates (dynamic derivative type); the linkage uses this one.
  using AD = Eigen::AutoDiffScalar<Eigen::Vector2d>;
  using AD2 = Eigen::AutoDiffScalar<Eigen::Matrix<AD, 2, 1>>;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> angle(-M_PI, M_PI), radius(1e-3, 10.0);
  double worst_value = 0.0, worst_first = 0.0, worst_second = 0.0;
  for (int trial = 0; trial < 4000; ++trial) {
    double t = angle(rng);
    if (trial < 8) t = -M_PI + trial * M_PI / 4;  // the octant boundaries, incl. -π and the axes
    const double r = radius(rng), xv = r * std::cos(t), yv = r * std::sin(t);
    worst_value = std::max(worst_value, std::abs(detail::atan2(yv, xv) - std::atan2(yv, xv)));
    // First order: ∂/∂y = x/r², ∂/∂x = −y/r².
    const AD a = detail::atan2(AD(yv, 2, 0), AD(xv, 2, 1));
    const double r2 = xv * xv + yv * yv;
    worst_value = std::max(worst_value, std::abs(a.value() - std::atan2(yv, xv)));
    worst_first = std::max(worst_first, std::abs(a.derivatives()(0) - xv / r2) * r2 +
                                            std::abs(a.derivatives()(1) + yv / r2) * r2);
    // Second order: ∂²/∂y² = −2xy/r⁴, ∂²/∂y∂x = (y² − x²)/r⁴, ∂²/∂x² = 2xy/r⁴.
    Eigen::Matrix<AD, 2, 1> dy, dx;
    dy << AD(1.0, Eigen::Vector2d::Zero()), AD(0.0, Eigen::Vector2d::Zero());
    dx << AD(0.0, Eigen::Vector2d::Zero()), AD(1.0, Eigen::Vector2d::Zero());
    const AD2 b = detail::atan2(AD2(AD(yv, 2, 0), dy), AD2(AD(xv, 2, 1), dx));
    const double r4 = r2 * r2;
    Eigen::Matrix2d expected;
    expected << -2 * xv * yv / r4, (yv * yv - xv * xv) / r4, (yv * yv - xv * xv) / r4, 2 * xv * yv / r4;
    Eigen::Matrix2d got;
    for (int i = 0; i < 2; ++i) got.row(i) = b.derivatives()(i).derivatives().transpose();
    worst_second = std::max(worst_second, (got - expected).cwiseAbs().maxCoeff() * r4);
  }
  CHECK(worst_value < 1e-14);
  CHECK(worst_first < 1e-12);
  CHECK(worst_second < 1e-10);
}
