// The force-limited layer depth: the static cylinder forces against the earthmoving equation's
// resistance, checked by virtual work through a finite-difference tip Jacobian in cylinder
// space, and the depth cap found where that force reaches its share of the limits.
#include "support/model_fixtures.hpp"

#include <excaplan/sim/layer_depth.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

HeightProfile level_ground(double z = 0.0) { return HeightProfile(0.0, 0.05, Eigen::VectorXd::Constant(241, z)); }

/// A digging pose at [x, z] with the bucket bottom at `rake`, by a scan over the bucket angle.
bool digging_pose(const Model& m, const SoilModel& soil, double x, double z, double rake, Eigen::Vector4d& q) {
  double best = 1e9;
  for (double theta = -M_PI; theta <= M_PI; theta += 0.002) {
    const InverseKinematicsResult ik = m.inverse_kinematics(Eigen::Vector3d(x, z, theta), 0.0);
    if (!ik.ok()) continue;
    const double e = std::abs(soil.rake_angle(ik.q_theta) - rake);
    if (e < best) {
      best = e;
      q = ik.q_theta;
    }
  }
  return best < 0.01;
}

}  // namespace

TEST_CASE("layer depth: static cylinder forces against the soil, by virtual work", "[excavation][layer]") {
  const Model& m = default_model();
  const Soil site{};
  const SoilModel soil(site, m.parameters());
  Eigen::Vector4d q;
  REQUIRE(digging_pose(m, soil, 7.5, -1.5, 0.3, q));
  const double v = 0.8, depth = 0.4;
  const Eigen::Vector4d q_L = m.cylinder_lengths(q);
  // Independent: u_soil = -(d tip / d L)^T F, the tip Jacobian in cylinder space by central
  // differences of the forward kinematics; gravity from the inverse dynamics at rest.
  Eigen::Matrix<double, 2, 4> J;
  for (int j = 0; j < 4; ++j) {
    const double h = 1e-6;
    Eigen::Vector4d a = q_L, b = q_L;
    a(j) += h;
    b(j) -= h;
    J.col(j) = (m.tip_pose_from_lengths(a).head<2>() - m.tip_pose_from_lengths(b).head<2>()) / (2.0 * h);
  }
  const double rho = soil.clamp_rake(soil.rake_angle(q));
  const Eigen::Vector2d F = soil.resistance(depth, rho, soil.surcharge(v)).resistance * soil.force_direction(rho);
  const Eigen::Vector4d zero = Eigen::Vector4d::Zero();
  const Eigen::Vector4d u = m.cylinder_dynamics().inverse_dynamics(q_L, zero, zero, m.payload_mass(v)) - J.transpose() * F;
  double expected = 0.0;
  for (int j = 1; j < 4; ++j)
    expected = std::max(expected, u(j) >= 0.0 ? u(j) / m.limits().force_max(j) : u(j) / m.limits().force_min(j));
  CHECK(static_force_usage(m, soil, q, depth, v) == Approx(expected).epsilon(1e-6));
  // Deeper cuts need more force, and the soil adds to what gravity alone needs.
  CHECK(static_force_usage(m, soil, q, 0.6, v) > static_force_usage(m, soil, q, 0.3, v));
  CHECK(static_force_usage(m, soil, q, 0.3, v) > static_force_usage(m, soil, q, 1e-9, v));
}

TEST_CASE("layer depth: the deepest layer the cylinders hold with a margin", "[excavation][layer]") {
  const Model& m = default_model();
  const HeightProfile ground = level_ground(-1.0);
  LayerDepthOptions o;
  o.force_fraction = 0.6;
  // A hard clay: the cap falls below the pass planner's 0.6 m somewhere in the region.
  Soil clay{};
  clay.cohesion = 60000.0;
  clay.density = 2000.0;
  const SoilModel hard(clay, m.parameters());
  const HeightProfile cap = force_limited_layer_depth(m, hard, ground, 5.0, 9.0, 0.6, o);
  REQUIRE(cap.size() == 17);
  int limited = 0;
  const double v_max = m.parameters().bucket_capacity.volume_max;
  for (Eigen::Index i = 0; i < cap.size(); ++i) {
    const double x = cap.x_at(i), d = cap.heights()(i);
    CHECK(d >= o.min_depth - 1e-12);
    CHECK(d <= 0.6 + 1e-12);
    if (d >= 0.6 || d <= o.min_depth) continue;
    ++limited;
    // At the cap the most loaded cylinder sits at its share, up to the bisection's step.
    Eigen::Vector4d q, q_deeper;
    REQUIRE(digging_pose(m, hard, x, -1.0 - d, o.rake, q));
    REQUIRE(digging_pose(m, hard, x, -1.0 - d - 0.01, o.rake, q_deeper));
    CHECK(static_force_usage(m, hard, q, d, v_max) <= o.force_fraction + 0.01);
    CHECK(static_force_usage(m, hard, q_deeper, d + 0.01, v_max) > o.force_fraction - 0.01);
  }
  CHECK(limited >= 3);
  // A loose sand lets every layer be as deep as asked; the clay never allows more than it.
  Soil sand{};
  sand.cohesion = 0.0;
  sand.adhesion = 0.0;
  sand.density = 1500.0;
  const HeightProfile free = force_limited_layer_depth(m, SoilModel(sand, m.parameters()), ground, 5.0, 9.0, 0.6, o);
  for (Eigen::Index i = 0; i < free.size(); ++i) CHECK(free.heights()(i) >= cap.heights()(i));
  CHECK(free.heights().minCoeff() > cap.heights().minCoeff());
  o.force_fraction = 1.5;
  CHECK_THROWS_WITH(force_limited_layer_depth(m, hard, ground, 5.0, 9.0, 0.6, o), Catch::Contains("force_fraction"));
  CHECK_THROWS_WITH(force_limited_layer_depth(m, hard, ground, 9.0, 5.0, 0.6, {}), Catch::Contains("x_max"));
}

TEST_CASE("dig force usage: each waypoint's static usage with the soil its path has cut so far", "[excavation][layer]") {
  const Model& m = default_model();
  const SoilModel soil(Soil{}, m.parameters());
  const HeightProfile ground = level_ground();
  // Into the ground, along a 0.3 m floor and out, the vertices on the 5 cm grid: a triangle, a
  // rectangle and a triangle of soil.
  const double depth = 0.3, w = m.geometry().bucket_width;
  const double xs[4] = {8.0, 7.6, 7.0, 6.6}, zs[4] = {0.0, -depth, -depth, 0.0};
  std::vector<Eigen::Vector3d> L, tip;
  std::vector<Eigen::Vector4d> q(4);
  for (int k = 0; k < 4; ++k) {
    REQUIRE(digging_pose(m, soil, xs[k], zs[k], 0.6, q[size_t(k)]));
    L.push_back(m.cylinder_lengths(q[size_t(k)]).tail<3>());
    tip.push_back(m.tip_pose(q[size_t(k)]));
  }
  // The profile interpolates linearly between a lowered node and the next, untouched one: the
  // half cell ahead of the tip counts as cut (as the plant's ledger counts it).
  const double ahead = 0.5 * 0.05 * depth;
  const double payload_1 = w * (0.5 * depth * 0.4 + ahead), payload_2 = payload_1 + w * depth * 0.6;
  // Only the two waypoints below the ground load the cylinders (the ends are on it).
  const double expected = std::max(static_force_usage(m, soil, q[1], depth, payload_1),
                                   static_force_usage(m, soil, q[2], depth, payload_2));
  CHECK(dig_force_usage(m, soil, ground, L, tip) == Approx(expected).epsilon(1e-6));
  CHECK(expected > 0.0);

  // A stiffer soil needs more; a path in the air, an empty or a mismatched one, nothing.
  Soil clay;
  clay.cohesion = 4.0 * Soil{}.cohesion;
  CHECK(dig_force_usage(m, SoilModel(clay, m.parameters()), ground, L, tip) > expected);
  CHECK(dig_force_usage(m, soil, level_ground(-1.0), L, tip) == 0.0);
  CHECK(dig_force_usage(m, soil, ground, {}, {}) == 0.0);
  CHECK(dig_force_usage(m, soil, ground, L, {tip[0]}) == 0.0);
}
