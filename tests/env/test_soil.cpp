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
  static const SoilModel s(default_model().parameters());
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
  MachineParameters m = default_model().parameters();
  m.soil.cohesion = 0.0;
  m.soil.adhesion = 0.0;
  const SoilModel sand(m);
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
  const Soil& p = default_model().parameters().soil;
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

TEST_CASE("the soil force opposes the tip velocity and saturates at P", "[soil]") {
  const Polynomial ground{0.0};
  const SoilModel& s = soil();
  const Eigen::Vector4d q = pose(7.0, -0.6, 1.9);
  for (const Eigen::Vector2d& v : {Eigen::Vector2d(-0.6, 0.0), Eigen::Vector2d(-0.3, 0.2), Eigen::Vector2d(0.1, -0.4),
                                  Eigen::Vector2d(0.01, 0.0)}) {
    const Eigen::Vector4d qd = tip_velocity(q, v);
    const SoilForce f = s.evaluate(q, qd, ground, 0.0);
    REQUIRE(f.status == SoilStatus::ok);
    CHECK(f.depth == Approx(0.6).margin(1e-9));
    CHECK(f.force.dot(v) < 0.0);
    CHECK(std::abs(cross2(f.force, v)) < 1e-9 * f.force.norm() * v.norm());
    const double eps = s.options().speed_smoothing;
    CHECK(f.force.norm() == Approx(f.resistance * v.norm() / std::sqrt(v.squaredNorm() + eps * eps)));
    CHECK(f.force.norm() <= f.resistance);
  }
  // The smoothing velocity can be raised by a slope cap (the plant's stiffness guard).
  const Eigen::Vector4d qd = tip_velocity(q, {-0.01, 0.0});
  const SoilForce capped = s.evaluate(q, qd, ground, 0.0, 1e5);
  const SoilForce free = s.evaluate(q, qd, ground, 0.0);
  CHECK(capped.force.norm() <= 1e5 * 0.01 * (1.0 + 1e-12));
  CHECK(capped.force.norm() < free.force.norm());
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
  MachineParameters m = default_model().parameters();
  m.soil.surcharge_from_bucket_fill = false;
  const SoilModel no_surcharge(m);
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
  MachineParameters m = default_model().parameters();
  m.soil.density = -1.0;
  CHECK_THROWS_AS(SoilModel(m), excaplan::invalid_argument);
  SoilModel::Options o;
  o.scan_points = 2;
  CHECK_THROWS_AS(SoilModel(default_model().parameters(), o), excaplan::invalid_argument);
  MachineParameters w = default_model().parameters();
  w.soil.friction_angle = 1.4;
  w.soil.tool_friction_angle = 1.4;
  CHECK_THROWS_AS(SoilModel(w), excaplan::invalid_argument);
}
