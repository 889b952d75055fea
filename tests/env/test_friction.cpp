#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/env/cylinder_friction.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <random>

using namespace excaplan;
using excaplan::test::default_model;

namespace {
const CylinderFriction& friction() {
  static const CylinderFriction f(Friction{});  // the default plant's (PlantParameters{}.friction)
  return f;
}
}  // namespace

TEST_CASE("friction opposes the motion on every actuator", "[friction]") {
  const CylinderFriction& f = friction();
  for (int j = 0; j < 4; ++j) {
    for (double v : {-1.0, -0.3, -0.02, -1e-3, -1e-5, 1e-5, 1e-3, 0.02, 0.3, 1.0}) {
      for (double u : {0.0, -2e5, 4e5}) {
        Eigen::Vector4d vel = Eigen::Vector4d::Zero(), force = Eigen::Vector4d::Zero();
        vel(j) = v;
        force(j) = u;
        const Eigen::Vector4d F = f.force(vel, force);
        CHECK(F(j) * v < 0.0);                            // the force on the cylinder opposes v
        CHECK(F(j) == Approx(-f.magnitude(j, v, u)));     // and is -F_f(v)
      }
    }
  }
}

TEST_CASE("Stribeck effect: break-away near F_s below v_s, a drop on the scale of v_s, then viscous", "[friction]") {
  const CylinderFriction& f = friction();
  const Friction& p = friction().parameters();
  for (int j = 0; j < 4; ++j) {
    const double vs = p.stribeck_velocity(j);
    // Scan (0, 4 v_s]: the peak lies below v_s and reaches most of F_s.
    double peak = 0.0, v_peak = 0.0, valley = 1e300, v_valley = 0.0;
    for (int i = 1; i <= 4000; ++i) {
      const double v = 4.0 * vs * i / 4000.0;
      const double F = f.magnitude(j, v);
      if (F > peak) {
        peak = F;
        v_peak = v;
      }
      if (v > v_peak && F < valley) {
        valley = F;
        v_valley = v;
      }
    }
    CHECK(v_peak < vs);
    CHECK(peak > p.coulomb(j) + 0.85 * (p.static_force(j) - p.coulomb(j)));
    CHECK(peak < p.static_force(j) + p.viscous(j) * vs);
    // The drop F_s -> F_c happens around v_s: a valley between v_s and 3 v_s.
    CHECK(v_valley > vs);
    CHECK(v_valley < 3.0 * vs);
    CHECK(valley < peak - 0.3 * (p.static_force(j) - p.coulomb(j)));
    // The slope is negative through v_s (the Stribeck effect).
    CHECK(test::derivative([&](double v) { return f.magnitude(j, v); }, vs)(0) < 0.0);
    // At v_s exactly the formula: tanh(v_s/eps)(F_c + (F_s - F_c)/e) + sigma_2 v_s.
    const double expected = std::tanh(vs / 1e-3) * (p.coulomb(j) + (p.static_force(j) - p.coulomb(j)) * std::exp(-1.0)) +
                            p.viscous(j) * vs;
    CHECK(f.magnitude(j, vs) == Approx(expected).epsilon(1e-12));
  }
}

TEST_CASE("friction is odd and continuous through zero velocity", "[friction]") {
  const CylinderFriction& f = friction();
  const Friction& p = friction().parameters();
  for (int j = 0; j < 4; ++j) {
    CHECK(f.magnitude(j, 0.0, 3e5) == 0.0);
    for (double v : {1e-9, 1e-6, 1e-4, 0.05}) CHECK(f.magnitude(j, -v, 1e5) == Approx(-f.magnitude(j, v, 1e5)));
    // No jump: |F_f(v)| ≤ (level/eps + sigma_2)|v| near zero.
    const double slope = (p.static_force(j) + p.load_coefficient * 1e5) / 1e-3 + p.viscous(j);
    for (double v : {1e-8, 1e-6, 1e-5}) CHECK(std::abs(f.magnitude(j, v, 1e5)) <= slope * v * (1.0 + 1e-9));
    // The slope at zero is exactly level/eps + sigma_2 (tanh'(0) = 1, the Stribeck term equals F_s there).
    const double h = 1e-7;  // well below eps = 1e-3, where tanh is linear to (h/eps)^2
    CHECK((f.magnitude(j, h, 1e5) - f.magnitude(j, -h, 1e5)) / (2.0 * h) == Approx(slope).epsilon(1e-6));
  }
}

TEST_CASE("at high speed the slope is the viscous coefficient and the load term adds mu_L |F|", "[friction]") {
  const CylinderFriction& f = friction();
  const Friction& p = friction().parameters();
  for (int j = 0; j < 4; ++j) {
    for (double v : {0.2, 0.5, -0.4}) {
      CHECK(test::derivative([&](double x) { return f.magnitude(j, x, 2e5); }, v)(0) ==
            Approx(p.viscous(j)).epsilon(1e-6));
      const double sign = v > 0.0 ? 1.0 : -1.0;
      CHECK(f.magnitude(j, v, -2e5) - f.magnitude(j, v, 0.0) == Approx(sign * p.load_coefficient * 2e5).epsilon(1e-9));
      CHECK(f.magnitude(j, v) == Approx(sign * p.coulomb(j) + p.viscous(j) * v).epsilon(1e-9));
    }
  }
}

TEST_CASE("joint-space friction J_theta^T F equals the virtual work of the cylinder forces", "[friction]") {
  const Model& m = default_model();
  const CylinderFriction& f = friction();
  std::mt19937 rng(7);
  for (const Eigen::Vector4d& q : test::random_joint_angles(50, 71, 1e-2)) {
    const Eigen::Vector4d qdot = test::random_velocity(rng, 0.3);
    const Eigen::Vector4d u = 1e5 * test::random_velocity(rng, 1.0);
    const auto s = m.linkage().evaluate_angles(q);
    const Eigen::Vector4d qdot_L = s.dL_dtheta.cwiseProduct(qdot);
    const Eigen::Vector4d F = f.force(qdot_L, u);
    const Eigen::Vector4d delta = f.joint_disturbance(s.dL_dtheta, qdot, u);
    // delta_j = F . dq_L/dtheta_j, with dq_L/dq_theta by finite differences of g_theta.
    const Eigen::MatrixXd dL = test::jacobian([&](const Eigen::Vector4d& x) { return m.cylinder_lengths(x); }, q);
    const Eigen::Vector4d virtual_work = dL.transpose() * F;
    CHECK(test::max_relative_error(delta, virtual_work) < 1e-6);
    // Power balance: F . qdot_L = delta . qdot_theta, and friction only dissipates.
    CHECK(F.dot(qdot_L) == Approx(delta.dot(qdot)).epsilon(1e-12));
    CHECK(F.dot(qdot_L) < 0.0);
  }
}

TEST_CASE("friction rejects bad parameters at set-up", "[friction]") {
  Friction p;
  p.stribeck_velocity(1) = 0.0;
  CHECK_THROWS_AS(CylinderFriction(p), excaplan::invalid_argument);
  Friction q;
  q.coulomb(0) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(CylinderFriction(q), excaplan::invalid_argument);
  CylinderFriction::Options o;
  o.sign_smoothing(2) = 0.0;
  CHECK_THROWS_AS(CylinderFriction(Friction{}, o), excaplan::invalid_argument);
  CHECK_THROWS_WITH(validate(p), Catch::Contains("friction.stribeck_velocity"));
  CHECK_THROWS_WITH(validate(q), Catch::Contains("friction.coulomb"));
  CHECK_NOTHROW(validate(Friction{}));
}

TEST_CASE("slope_bound bounds the slope of the law at every speed at or above v_low", "[friction]") {
  const CylinderFriction& f = friction();
  for (int j = 0; j < 4; ++j) {
    for (double u : {0.0, 3e5}) {
      for (double v_low : {0.0, 5e-4, 2e-3, 1e-2}) {
        double worst = 0.0;
        for (int i = 0; i < 20000; ++i) {
          const double v = v_low + 0.2 * i / 20000.0, h = 1e-7;
          worst = std::max(worst, std::abs(f.magnitude(j, v + h, u) - f.magnitude(j, v - h, u)) / (2.0 * h));
        }
        CHECK(worst <= f.slope_bound(j, v_low, u));
        if (v_low == 0.0) CHECK(f.slope_bound(j, 0.0, u) <= 1.5 * worst);  // and not by much at rest
      }
    }
  }
}
