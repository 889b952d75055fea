#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/env/soil.hpp>

#include <catch2/catch.hpp>

#include <Eigen/LU>

#include <limits>
#include <random>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

const SoilModel& soil() {
  static const SoilModel s(Soil{}, default_model().parameters());
  return s;
}

/// A digging pose: tip at (x, z) with bucket orientation theta, swing 0.
Eigen::Vector4d pose(double x, double z, double theta) {
  const auto ik = default_model().inverse_kinematics(Eigen::Vector3d(x, z, theta));
  REQUIRE(ik.ok());
  return ik.q_theta;
}

/// A joint velocity that moves the tip with planar velocity v (least squares through the arm and bucket).
Eigen::Vector4d tip_velocity(const Eigen::Vector4d& q, const Eigen::Vector2d& v) {
  const Matrix34<double> J = tip_jacobian(default_model().geometry(), q);
  const Eigen::Matrix2d A = J.block<2, 2>(0, 2);  // arm and bucket columns
  Eigen::Vector4d qd = Eigen::Vector4d::Zero();
  qd.tail<2>() = A.inverse() * v;
  return qd;
}

}  // namespace

TEST_CASE("no soil force above the surface", "[soil]") {
  const Polynomial ground{0.0};
  const Eigen::Vector4d q = pose(7.0, 0.3, 1.8);
  const SoilForce f = soil().evaluate(q, tip_velocity(q, {-0.5, 0.0}), ground, 0.5);
  CHECK(f.status == SoilStatus::above_surface);
  CHECK_FALSE(f.in_contact());
  CHECK(f.force.isZero(0.0));
  CHECK(f.joint.isZero(0.0));
  CHECK(f.depth == Approx(-0.3).margin(1e-9));
  // Exactly on the surface: still no force (continuous onset, P(0) = 0).
  const Eigen::Vector4d q0 = pose(7.0, 0.0, 1.8);
  CHECK(soil().evaluate(q0, tip_velocity(q0, {-0.5, 0.0}), Polynomial{1e-12}, 0.0).resistance < 1.0);
}

TEST_CASE("the resistance grows with depth, quadratically for deep cuts", "[soil]") {
  const SoilModel& s = soil();
  const double rho = 0.7;
  double previous = 0.0;
  for (double d = 0.05; d <= 3.0; d += 0.05) {
    const double P = s.resistance(d, rho, 0.0).resistance;
    CHECK(P > previous);
    previous = P;
  }
  // Default soil P = a d² + b d: P(2d)/P(d) lies in (2, 4) and tends to 4.
  const double r1 = s.resistance(0.5, rho, 0.0).resistance / s.resistance(0.25, rho, 0.0).resistance;
  const double r2 = s.resistance(3.0, rho, 0.0).resistance / s.resistance(1.5, rho, 0.0).resistance;
  CHECK(r1 > 2.0);
  CHECK(r2 < 4.0);
  CHECK(r2 > r1);
  // Cohesionless soil without adhesion: beta* does not depend on d, so P ∝ d² exactly.
  Soil loose;
  loose.cohesion = 0.0;
  loose.adhesion = 0.0;
  const SoilModel sand(loose, default_model().parameters());
  for (double d : {0.2, 0.7, 1.4})
    CHECK(sand.resistance(2.0 * d, rho, 0.0).resistance / sand.resistance(d, rho, 0.0).resistance ==
          Approx(4.0).epsilon(1e-9));
  // Beyond max_depth the depth is clamped.
  CHECK(s.resistance(10.0, rho, 0.0).resistance == s.resistance(s.options().max_depth, rho, 0.0).resistance);
}

TEST_CASE("the failure angle minimises P (checked against a dense scan)", "[soil]") {
  const SoilModel& s = soil();
  for (double rho : {0.18, 0.5, 0.9, 1.3, 1.6, s.rake_max()}) {
    for (double d : {0.05, 0.4, 1.5}) {
      for (double q : {0.0, 2e4}) {
        const FeeResult r = s.resistance(d, rho, q);
        const double lo = s.beta_lower(), hi = s.beta_max(rho);
        double best = std::numeric_limits<double>::infinity(), best_beta = lo;
        constexpr int kN = 20000;
        for (int i = 0; i <= kN; ++i) {
          const double b = lo + (hi - lo) * i / kN;
          const double P = s.resistance_at(b, d, rho, q);
          if (P < best) {
            best = P;
            best_beta = b;
          }
        }
        CHECK(r.resistance <= best * (1.0 + 1e-12));
        CHECK(r.resistance == Approx(best).epsilon(1e-7));
        CHECK(r.beta == Approx(best_beta).margin(2e-3));
        CHECK(r.resistance == Approx(s.resistance_at(r.beta, d, rho, q)).epsilon(1e-12));
      }
    }
  }
}

TEST_CASE("McKyes factors: the closed forms agree with the wedge force balance", "[soil]") {
  const Soil& p = soil().soil();
  const double phi = p.friction_angle, delta = p.tool_friction_angle;
  for (double rho : {0.3, 0.8, 1.2}) {
    for (double beta : {0.3, 0.6, 0.9}) {
      const FeeFactors f = soil().factors(rho, beta);
      // P sin(rho+delta+beta+phi) = (W + Q) sin(beta+phi) + C cos(phi) - C_a cos(rho+beta+phi) per unit w, d.
      const double s = std::sin(rho + delta + beta + phi);
      const double wedge = 1.0 / std::tan(rho) + 1.0 / std::tan(beta);
      CHECK(f.N_gamma * s == Approx(0.5 * wedge * std::sin(beta + phi)));
      CHECK(f.N_q * s == Approx(wedge * std::sin(beta + phi)));
      CHECK(f.N_c * s == Approx(std::cos(phi) / std::sin(beta)));
      CHECK(f.N_a * s == Approx(-std::cos(rho + beta + phi) / std::sin(rho)).margin(1e-12));
    }
  }
}

TEST_CASE("the soil force acts at delta to the blade normal: a hand-computed case", "[soil]") {
  const Model& m = default_model();
  const MachineParameters& mp = m.parameters();
  const Polynomial ground{0.0};
  const SoilModel& s = soil();
  const Eigen::Vector4d q = pose(7.0, -0.6, 1.9);
  // The blade from the geometry: rho = atan2(H_z − T_z, H_x − T_x).
  const ChainPose<double> p = chain_pose(m.geometry(), q);
  const double rho = std::atan2(p.heel(1) - p.tip(1), p.heel(0) - p.tip(0));
  REQUIRE(rho > s.options().rake_min);
  REQUIRE(rho < s.rake_max());
  // P by a dense scan of the wedge force balance written out:
  //   P sin(rho + delta + beta + phi) = (W + Q) sin(beta + phi) + C cos phi − C_a cos(rho + beta + phi)
  // with W = ½ gamma w d² (cot rho + cot beta), C = c w d / sin beta, C_a = c_a w d / sin rho.
  const double d = 0.6, w = 1.4, gamma = 1800.0 * 9.81, c = 15000.0, ca = 5000.0;
  const double phi = 0.5236, delta = 0.3491;
  double P = 1e300;
  for (int i = 0; i <= 100000; ++i) {
    const double b = 0.02 + (std::min(M_PI / 2, M_PI - rho - delta - phi - 0.02) - 0.02) * i / 100000.0;
    const double W = 0.5 * gamma * w * d * d * (1.0 / std::tan(rho) + 1.0 / std::tan(b));
    const double value = (W * std::sin(b + phi) + c * w * d / std::sin(b) * std::cos(phi) -
                          ca * w * d / std::sin(rho) * std::cos(rho + b + phi)) /
                         std::sin(rho + delta + b + phi);
    P = std::min(P, value);
  }
  REQUIRE(s.soil().cohesion == c);
  REQUIRE(mp.geometry.bucket_width == w);
  // On the bucket: F = P (sin(rho + delta), −cos(rho + delta)): resists the pull toward the
  // cabin (+x) and pushes the bucket down.
  const Eigen::Vector2d F(P * std::sin(rho + delta), -P * std::cos(rho + delta));
  for (const Eigen::Vector2d& v : {Eigen::Vector2d(-0.6, 0.0), Eigen::Vector2d(-0.3, 0.2), Eigen::Vector2d(-0.1, -0.02),
                                  Eigen::Vector2d(0.0, 0.3)}) {
    const SoilForce f = s.evaluate(q, tip_velocity(q, v), ground, 0.0);
    REQUIRE(f.status == SoilStatus::ok);
    CHECK(f.depth == Approx(d).margin(1e-9));
    CHECK(f.rake == Approx(rho).margin(1e-12));
    CHECK(f.resistance == Approx(P).epsilon(1e-6));
    CHECK(f.mobilisation == 1.0);  // every loading speed here is beyond 2 cm/s
    CHECK(f.force(0) == Approx(F(0)).epsilon(1e-6));
    CHECK(f.force(1) == Approx(F(1)).epsilon(1e-6));
    CHECK(f.force.dot(v) < 0.0);  // it never drives the bucket
    // Joint space: J^T F by finite differences of the tip position; the bucket column is the
    // moment of F about the bucket pin Q, (T − Q) × F, in the sense of theta_K.
    const Eigen::MatrixXd dE = test::jacobian(
        [&](const Eigen::Vector4d& x) { return Eigen::Vector2d(default_model().tip_pose(x).head<2>()); }, q);
    CHECK(test::max_relative_error(f.joint, Eigen::Vector4d(dE.transpose() * f.force)) < 1e-6);
    const Eigen::Vector2d r = p.tip - p.bucket_pin;
    const Eigen::Vector2d dT(dE(0, 3), dE(1, 3));
    CHECK(dT.dot(r) == Approx(0.0).margin(1e-6));  // dT/dtheta_K is perpendicular to T − Q
    const double moment = dT.dot(f.force);
    CHECK(std::abs(moment) == Approx(std::abs(r(0) * f.force(1) - r(1) * f.force(0))).epsilon(1e-6));
    CHECK(f.joint(3) == Approx(moment).epsilon(1e-6));
  }
  // rho = 40°, delta = 20°: the vertical part is half the force, the horizontal 0.866 of it.
  const Eigen::Vector2d e40 = s.force_direction(40.0 * M_PI / 180.0);
  CHECK(e40(0) == Approx(0.8660).epsilon(1e-4));  // delta = 0.3491 rad is 20.002°
  CHECK(e40(1) == Approx(-0.5000).epsilon(1e-4));
}

TEST_CASE("the soil force is mobilised by the loading speed and never does positive work", "[soil]") {
  const Polynomial ground{0.0};
  const SoilModel& s = soil();
  const double vm = s.options().loading_speed;
  // The ramp: 0 below 0, smoothstep up to v_m, 1 beyond.
  CHECK(s.mobilisation(-1.0) == 0.0);
  CHECK(s.mobilisation(0.0) == 0.0);
  CHECK(s.mobilisation(0.5 * vm) == Approx(0.5));
  CHECK(s.mobilisation(0.25 * vm) == Approx(3.0 / 16.0 - 2.0 / 64.0));
  CHECK(s.mobilisation(vm) == 1.0);
  CHECK(s.mobilisation(10.0 * vm) == 1.0);
  CHECK(s.max_mobilisation_slope(-1.0, 1.0) == Approx(1.5 / vm));
  CHECK(s.max_mobilisation_slope(0.9 * vm, 2.0 * vm) == Approx(6.0 * 0.9 * 0.1 / vm));
  CHECK(s.max_mobilisation_slope(1.1 * vm, 2.0 * vm) == 0.0);
  CHECK(s.max_mobilisation_slope(-2.0, -1.0) == 0.0);
  const Eigen::Vector4d q = pose(7.0, -0.6, 1.9);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(-0.5, 0.5);
  int loaded = 0, unloaded = 0;
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector2d v(U(rng), U(rng));
    const SoilForce f = s.evaluate(q, tip_velocity(q, v), ground, 0.0);
    REQUIRE(f.status == SoilStatus::ok);
    CHECK(f.loading_speed == Approx(-f.direction.dot(v)).margin(1e-12));
    CHECK(f.force.norm() == Approx(f.resistance * s.mobilisation(f.loading_speed)).margin(1e-9));
    CHECK(f.force.dot(v) <= 0.0);
    (f.loading_speed > 0.0 ? loaded : unloaded)++;
  }
  CHECK(loaded > 50);
  CHECK(unloaded > 50);  // pushed away from the cabin or plunged steeply: the face unloads
}

TEST_CASE("the soil in the bucket adds a surcharge", "[soil]") {
  const Polynomial ground{0.0};
  const Eigen::Vector4d q = pose(7.0, -0.5, 2.0);
  const Eigen::Vector4d qd = tip_velocity(q, {-0.5, 0.0});
  const SoilForce empty = soil().evaluate(q, qd, ground, 0.0);
  const SoilForce full = soil().evaluate(q, qd, ground, 1.0);
  const Geometry& g = default_model().geometry();
  CHECK(full.surcharge == Approx(1800.0 * 9.81 * 1.0 / (g.bucket_length * g.bucket_width)));
  CHECK(full.resistance > empty.resistance);
  Soil no_fill;
  no_fill.surcharge_from_bucket_fill = false;
  const SoilModel no_surcharge(no_fill, default_model().parameters());
  CHECK(no_surcharge.evaluate(q, qd, ground, 1.0).resistance == Approx(empty.resistance));
}

TEST_CASE("the soil force is finite for degenerate inputs", "[soil]") {
  const SoilModel& s = soil();
  const Polynomial ground{0.0};
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Eigen::Vector4d q = pose(7.0, -0.5, 1.8);
  // Zero velocity: P is there but no direction, so no force.
  const SoilForce still = s.evaluate(q, Eigen::Vector4d::Zero(), ground, 0.0);
  CHECK(still.status == SoilStatus::ok);
  CHECK(still.resistance > 0.0);
  CHECK(still.force.isZero(0.0));
  // Bottom line vertical (rho = pi/2), heel below the tip (rho < 0), a fully curled bucket.
  int poses = 0;
  for (double theta : {0.5, 1.0, 1.3, 2.6, 3.0, 3.3}) {
    const auto ik = default_model().inverse_kinematics(Eigen::Vector3d(7.0, -0.5, theta));
    if (!ik.ok()) continue;
    ++poses;
    const SoilForce f = s.evaluate(ik.q_theta, tip_velocity(ik.q_theta, {-0.5, 0.0}), ground, 2.0);
    CHECK(f.status == SoilStatus::ok);
    CHECK(std::isfinite(f.resistance));
    CHECK(f.force.allFinite());
    CHECK(f.joint.allFinite());
    CHECK(f.rake >= s.options().rake_min);
    CHECK(f.rake <= s.rake_max());
  }
  CHECK(poses >= 3);
  CHECK(std::isfinite(s.resistance(1.0, M_PI / 2, 0.0).resistance));
  CHECK(s.resistance(1.0, -0.4, 0.0).resistance == s.resistance(1.0, s.options().rake_min, 0.0).resistance);
  CHECK(s.resistance(1.0, 3.0, 0.0).resistance == s.resistance(1.0, s.rake_max(), 0.0).resistance);
  CHECK(s.resistance(1.0, nan, 0.0).resistance == s.resistance(1.0, s.options().rake_min, 0.0).resistance);
  // Non-finite depth or surcharge: zero resistance (documented).
  CHECK(s.resistance(nan, 0.7, 0.0).resistance == 0.0);
  CHECK(s.resistance(std::numeric_limits<double>::infinity(), 0.7, 0.0).resistance == 0.0);
  CHECK(s.resistance(1.0, 0.7, nan).resistance == 0.0);
  // A very deep tip is clamped at max_depth.
  const SoilForce deep = s.evaluate(q, tip_velocity(q, {-0.5, 0.0}), Polynomial{1e6}, 0.0);
  CHECK(deep.status == SoilStatus::ok);
  CHECK(deep.resistance == Approx(s.resistance(s.options().max_depth, deep.rake, 0.0).resistance));
  // NaN state: zero force with status not_finite.
  Eigen::Vector4d bad = q;
  bad(2) = nan;
  const SoilForce f1 = s.evaluate(bad, Eigen::Vector4d::Zero(), ground, 0.0);
  CHECK(f1.status == SoilStatus::not_finite);
  CHECK(f1.force.isZero(0.0));
  CHECK(f1.joint.isZero(0.0));
  CHECK(s.evaluate(q, Eigen::Vector4d::Constant(nan), ground, 0.0).status == SoilStatus::not_finite);
  CHECK(s.evaluate(q, Eigen::Vector4d::Zero(), ground, nan).status == SoilStatus::not_finite);
}

TEST_CASE("joint-space soil force equals J_E^T F by virtual work", "[soil]") {
  const Model& m = default_model();
  const Polynomial high{3.0};  // every pose below the surface
  std::mt19937 rng(11);
  int checked = 0;
  for (const Eigen::Vector4d& q : test::random_joint_angles(60, 12, 1e-2)) {
    const Eigen::Vector4d qd = test::random_velocity(rng, 0.4);
    const SoilForce f = soil().evaluate(q, qd, high, 0.3);
    if (f.status != SoilStatus::ok) continue;
    ++checked;
    // delta_j = F . dE_xz/dtheta_j with dE/dtheta by finite differences of the tip position.
    const Eigen::MatrixXd dE = test::jacobian(
        [&](const Eigen::Vector4d& x) { return Eigen::Vector2d(m.tip_pose(x).head<2>()); }, q);
    const Eigen::Vector4d virtual_work = dE.transpose() * f.force;
    CHECK(test::max_relative_error(f.joint, virtual_work) < 1e-6);
    CHECK(f.joint(0) == 0.0);  // the swing column of the tip Jacobian is zero in F_C
    // The soil only dissipates.
    CHECK(f.joint.dot(qd) <= 0.0);
  }
  CHECK(checked > 20);
}

TEST_CASE("soil set-up rejects bad data", "[soil]") {
  const MachineParameters& m = default_model().parameters();
  Soil bad;
  bad.density = -1.0;
  CHECK_THROWS_AS(SoilModel(bad, m), excaplan::invalid_argument);
  CHECK_THROWS_WITH(validate(bad), Catch::Contains("soil.density"));
  SoilModel::Options o;
  o.scan_points = 2;
  CHECK_THROWS_AS(SoilModel(Soil{}, m, o), excaplan::invalid_argument);
  Soil wide;
  wide.friction_angle = 1.4;
  wide.tool_friction_angle = 1.4;
  CHECK_THROWS_AS(SoilModel(wide, m), excaplan::invalid_argument);
  Soil steep;
  steep.friction_angle = 1.5;
  CHECK_THROWS_WITH(validate(steep), Catch::Contains("soil.friction_angle"));
  CHECK_NOTHROW(validate(Soil{}));
}
