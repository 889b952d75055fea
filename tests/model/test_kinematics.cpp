#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

using namespace excaplan;
using excaplan::test::default_model;

namespace {
const double kDeg = M_PI / 180.0;
}

TEST_CASE("the scenario start pose puts the tip at x 6.0, z 2.0, theta 1.2", "[kinematics]") {
  const Eigen::Vector4d q(1.2, -43.6 * kDeg, 120.1 * kDeg, -7.7 * kDeg);
  const Eigen::Vector3d E = default_model().tip_pose(q);
  CHECK(E(0) == Approx(6.0).margin(0.01));
  CHECK(E(1) == Approx(2.0).margin(0.01));
  CHECK(E(2) == Approx(1.2).margin(0.01));
}

TEST_CASE("sign conventions: zero angles stretch the chain along +x, theta = pi/2 points down", "[kinematics]") {
  const Geometry& g = default_model().geometry();
  const auto p = chain_pose(g, Eigen::Vector4d::Zero());
  CHECK(p.tip(0) == Approx(g.boom_foot_in_cabin(0) + g.boom_length + g.arm_length + g.bucket_length));
  CHECK(p.tip(1) == Approx(g.boom_foot_in_cabin(1)));
  const auto down = chain_pose(g, Eigen::Vector4d(0, 0, 0, M_PI / 2));
  CHECK((down.tip - down.bucket_pin).isApprox(Eigen::Vector2d(0, -g.bucket_length), 1e-12));
  // A raised boom has theta_B < 0: the arm pin is above the boom foot.
  const auto raised = chain_pose(g, Eigen::Vector4d(0, -0.5, 0, 0));
  CHECK(raised.arm_pin(1) > g.boom_foot_in_cabin(1));
}

TEST_CASE("reach at ground and dig depth of the default machine", "[kinematics]") {
  const Model& m = default_model();
  double reach = 0.0, depth = 0.0;
  const Eigen::Vector4d lo = m.linkage().theta_min(), hi = m.linkage().theta_max();
  for (int i = 0; i <= 120; ++i)
    for (int j = 0; j <= 120; ++j) {
      const Eigen::Vector4d q(0.0, lo(1) + (hi(1) - lo(1)) * i / 120.0, lo(2) + (hi(2) - lo(2)) * j / 120.0, 0.0);
      // The bucket pin's reach plus the best bucket orientation.
      const auto p = chain_pose(m.geometry(), q);
      const double l = m.geometry().bucket_length;
      if (std::abs(p.bucket_pin(1)) < l) reach = std::max(reach, p.bucket_pin(0) + std::sqrt(l * l - p.bucket_pin(1) * p.bucket_pin(1)));
      depth = std::min(depth, p.bucket_pin(1) - l);
    }
  CHECK(reach == Approx(10.57).margin(0.1));
  CHECK(depth == Approx(-7.23).margin(0.1));
}

TEST_CASE("tip Jacobian matches finite differences in q_theta and q_L", "[kinematics][derivatives]") {
  const Model& m = default_model();
  for (const Eigen::Vector4d& q : test::random_joint_angles(200, 21)) {
    const Eigen::MatrixXd fd = test::jacobian([&](const Eigen::Vector4d& x) { return m.tip_pose(x); }, q);
    CHECK(test::max_relative_error(tip_jacobian(m.geometry(), q), fd) < 1e-8);
    const Eigen::Vector4d L = m.cylinder_lengths(q);
    const Eigen::MatrixXd fdL = test::jacobian([&](const Eigen::Vector4d& x) { return m.tip_pose_from_lengths(x); }, L);
    CHECK(test::max_relative_error(tip_jacobian_from_lengths(m.geometry(), m.linkage(), L), fdL) < 1e-6);
  }
}

TEST_CASE("bucket triangle: Q, T and heel H at their distances, theta is the Q->T direction", "[kinematics]") {
  const Geometry& g = default_model().geometry();
  for (const Eigen::Vector4d& q : test::random_joint_angles(100, 22)) {
    const auto p = chain_pose(g, q);
    CHECK((p.tip - p.bucket_pin).norm() == Approx(g.bucket_length));
    CHECK((p.heel - p.bucket_pin).norm() == Approx(g.bucket_heel_in_bucket.norm()));
    CHECK((p.tip - p.heel).norm() == Approx((Eigen::Vector2d(g.bucket_length, 0) - g.bucket_heel_in_bucket).norm()));
    const Eigen::Vector2d dir = (p.tip - p.bucket_pin).normalized();
    CHECK(dir.isApprox(Eigen::Vector2d(std::cos(p.link_angle(2)), -std::sin(p.link_angle(2))), 1e-12));
    CHECK((p.arm_pin - p.boom_foot).norm() == Approx(g.boom_length));
    CHECK((p.bucket_pin - p.arm_pin).norm() == Approx(g.arm_length));
  }
}

TEST_CASE("swing turns the boom plane about +z", "[kinematics]") {
  const Geometry& g = default_model().geometry();
  const Eigen::Vector4d q(M_PI / 2, -0.3, 1.5, 0.5);
  const Eigen::Vector3d E = tip_pose(g, q);
  const Eigen::Vector3d P = tip_position_base(g, q);
  CHECK(P(0) == Approx(0.0).margin(1e-12));
  CHECK(P(1) == Approx(E(0)));  // +x of F_C turned to +y of F_B
  CHECK(P(2) == Approx(E(1)));
}

TEST_CASE("inverse kinematics recovers random configurations", "[kinematics][ik]") {
  const Model& m = default_model();
  for (const Eigen::Vector4d& q : test::random_joint_angles(1000, 23)) {
    const InverseKinematicsResult r = m.inverse_kinematics(m.tip_pose(q), q(0));
    REQUIRE(r.ok());
    CHECK((r.q_theta - q).cwiseAbs().maxCoeff() < 1e-9);
    CHECK((r.q_L - m.cylinder_lengths(q)).cwiseAbs().maxCoeff() < 1e-9);
  }
}

TEST_CASE("inverse kinematics reports unreachable and out-of-stroke poses", "[kinematics][ik][errors]") {
  const Model& m = default_model();
  CHECK(m.inverse_kinematics(Eigen::Vector3d(20.0, 0.0, 1.5)).status == LinkageStatus::unreachable);
  // Reachable by the chain but the bucket would have to curl beyond its stroke.
  CHECK(m.inverse_kinematics(Eigen::Vector3d(7.0, -1.0, 4.5)).status == LinkageStatus::out_of_range);
  // Right at the boom foot: the arm cannot fold that far.
  CHECK(m.inverse_kinematics(Eigen::Vector3d(0.4, 2.0, 1.5)).status != LinkageStatus::ok);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  CHECK(m.inverse_kinematics(Eigen::Vector3d(nan, 0.0, 1.0)).status == LinkageStatus::not_finite);
  const InverseKinematicsResult r = m.inverse_kinematics(Eigen::Vector3d(20.0, 0.0, 1.5));
  CHECK_FALSE(r.ok());
}

TEST_CASE("kinematics compiles and differentiates with AutoDiffScalar", "[kinematics][autodiff]") {
  using AD = Eigen::AutoDiffScalar<Eigen::Vector4d>;
  const Geometry& g = default_model().geometry();
  for (const Eigen::Vector4d& q : test::random_joint_angles(20, 24)) {
    Vector4<AD> qa;
    for (int i = 0; i < 4; ++i) qa(i) = AD(q(i), 4, i);
    const Vector3<AD> E = tip_pose(g, qa);
    Matrix34<double> J;
    for (int i = 0; i < 3; ++i) J.row(i) = E(i).derivatives().transpose();
    CHECK((J - tip_jacobian(g, q)).cwiseAbs().maxCoeff() < 1e-12);
  }
}

TEST_CASE("the chain pose of a linkage state (angle addition) equals the one from the angles", "[kinematics]") {
  const Model& m = default_model();
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(200, 23, 0.0)) {
    const LinkageState<double> s = m.linkage().evaluate_lengths(L);
    const ChainPose<double> a = chain_pose(m.geometry(), s);
    const ChainPose<double> b = chain_pose(m.geometry(), s.q_theta);
    CHECK((a.link_angle - b.link_angle).cwiseAbs().maxCoeff() == 0.0);
    CHECK((a.link_cos - b.link_cos).cwiseAbs().maxCoeff() < 1e-12);
    CHECK((a.link_sin - b.link_sin).cwiseAbs().maxCoeff() < 1e-12);
    for (const auto& [p, q] : {std::pair{a.arm_pin, b.arm_pin}, std::pair{a.bucket_pin, b.bucket_pin},
                               std::pair{a.tip, b.tip}, std::pair{a.heel, b.heel}})
      CHECK((p - q).cwiseAbs().maxCoeff() < 1e-11);
  }
}
