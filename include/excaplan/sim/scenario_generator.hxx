#pragma once
/// @file scenario_generator.hxx
/// @brief Definitions of scenario_generator.hpp (included by it in header-only mode; compiled by
///        src/sim/scenario_generator.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/scenario_generator.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace excaplan {

EXCAPLAN_INLINE const char* to_string(SurfaceShape s) noexcept {
  switch (s) {
    case SurfaceShape::flat: return "flat";
    case SurfaceShape::slope: return "slope";
    case SurfaceShape::mound: return "mound";
    case SurfaceShape::hollow: return "hollow";
    case SurfaceShape::wave: return "wave";
  }
  return "unknown";
}

EXCAPLAN_INLINE const char* to_string(TargetShape s) noexcept {
  switch (s) {
    case TargetShape::offset: return "offset";
    case TargetShape::level: return "level";
    case TargetShape::graded: return "graded";
  }
  return "unknown";
}

EXCAPLAN_INLINE const char* to_string(RegionPlacement p) noexcept {
  switch (p) {
    case RegionPlacement::inside: return "inside";
    case RegionPlacement::far_edge: return "far_edge";
    case RegionPlacement::near_edge: return "near_edge";
  }
  return "unknown";
}

EXCAPLAN_INLINE bool tip_reachable(const Model& model, double x, double z) {
  constexpr int kOrientations = 61;
  for (int i = 0; i < kOrientations; ++i) {
    const double theta = M_PI * double(i) / double(kOrientations - 1);
    if (model.inverse_kinematics(Eigen::Vector3d(x, z, theta)).ok()) return true;
  }
  return false;
}

namespace detail {

/// The reach boundary between a reached x and an unreached one, by bisection to 1 cm.
EXCAPLAN_INLINE double reach_boundary(const Model& model, double z, double reached, double unreached) {
  while (std::abs(reached - unreached) > 0.01) {
    const double mid = 0.5 * (reached + unreached);
    (tip_reachable(model, mid, z) ? reached : unreached) = mid;
  }
  return reached;
}

}  // namespace detail

EXCAPLAN_INLINE double far_reach(const Model& model, double z, double x_hi) {
  constexpr double kStep = 0.1;
  for (double x = x_hi; x >= 0.0; x -= kStep)
    if (tip_reachable(model, x, z)) return x == x_hi ? x : detail::reach_boundary(model, z, x, x + kStep);
  return std::numeric_limits<double>::quiet_NaN();
}

EXCAPLAN_INLINE double near_reach(const Model& model, double z, double x_lo) {
  constexpr double kStep = 0.1;
  for (double x = x_lo; x <= 15.0; x += kStep)
    if (tip_reachable(model, x, z)) return x == x_lo ? x : detail::reach_boundary(model, z, x, x - kStep);
  return std::numeric_limits<double>::quiet_NaN();
}

EXCAPLAN_INLINE Eigen::VectorXd shift_polynomial(const Eigen::VectorXd& b, double x0) {
  // (x − x0)^k = Σ_j C(k, j) x^j (−x0)^(k−j)
  const Eigen::Index n = b.size();
  Eigen::VectorXd a = Eigen::VectorXd::Zero(n);
  for (Eigen::Index k = 0; k < n; ++k) {
    double binomial = 1.0;  // C(k, j), starting at j = 0
    for (Eigen::Index j = 0; j <= k; ++j) {
      a(j) += b(k) * binomial * std::pow(-x0, double(k - j));
      binomial = binomial * double(k - j) / double(j + 1);
    }
  }
  return a;
}

namespace detail {

/// Value and slope of Σ b_k t^k.
EXCAPLAN_INLINE double local_value(const Eigen::Vector4d& b, double t) { return b(0) + t * (b(1) + t * (b(2) + t * b(3))); }
EXCAPLAN_INLINE double local_slope(const Eigen::Vector4d& b, double t) { return b(1) + t * (2.0 * b(2) + t * 3.0 * b(3)); }

/// The stream of scenario `index` of `seed`: hashed twice, so neighbouring seeds and indices
/// start far apart, and distinct indices of one seed never share a state (the hash is a bijection).
EXCAPLAN_INLINE SplitMix64 scenario_stream(std::uint64_t seed, long index) {
  SplitMix64 s(seed);
  const std::uint64_t base = s.next();
  SplitMix64 t(base + 0x9E3779B97F4A7C15ull * std::uint64_t(index));
  return SplitMix64(t.next());
}

EXCAPLAN_INLINE const char* soil_class(double hardness) {
  if (hardness < 0.2) return "loose_sand";
  if (hardness < 0.4) return "dense_sand";
  if (hardness < 0.6) return "loam";
  if (hardness < 0.8) return "firm_clay";
  return "hard_clay";
}

EXCAPLAN_INLINE std::string format(const char* fmt, double a, double b = 0.0, double c = 0.0) {
  char buf[128];
  std::snprintf(buf, sizeof buf, fmt, a, b, c);
  return buf;
}

}  // namespace detail

EXCAPLAN_INLINE ScenarioGenerator::ScenarioGenerator(std::uint64_t seed, const Options& options)
    : seed_(seed), options_(options), model_(options.machine) {
  const Options& o = options_;
  const auto require = [](bool ok, const char* what) {
    if (!ok) detail::raise(std::string("ScenarioGenerator: ") + what);
  };
  require(o.width_min > 0.0 && o.width_min <= o.width_max, "need 0 < width_min <= width_max");
  require(o.level_min <= o.level_max, "need level_min <= level_max");
  require(o.grade_max >= 0.0 && o.amplitude_max >= 0.0 && o.slope_max > 0.0, "grade, amplitude, slope must be >= 0");
  require(o.site_min < o.site_max && o.site_rise_max >= 0.0 && o.site_drop_max > 0.0, "bad site bounds");
  require(o.depth_ratio_min > 0.0 && o.depth_ratio_min <= 1.0 && o.depth_ratio_max >= 1.0,
          "need 0 < depth_ratio_min <= 1 <= depth_ratio_max");
  require(o.hardness_min <= o.hardness_max, "need hardness_min <= hardness_max");
  require(o.far_edge_fraction >= 0.0 && o.near_edge_fraction >= 0.0 && o.far_edge_fraction + o.near_edge_fraction <= 1.0,
          "edge fractions must be >= 0 and sum to <= 1");
  require(o.passes >= 1, "passes must be >= 1");
}

EXCAPLAN_INLINE GeneratedScenario ScenarioGenerator::generate(long index) const {
  if (index < 0) detail::raise("ScenarioGenerator::generate: index must be >= 0");
  const Options& o = options_;
  SplitMix64 rng = detail::scenario_stream(seed_, index);
  GeneratedScenario g;
  g.seed = seed_;
  g.index = index;
  g.passes = o.passes;
  g.machine = o.machine;

  // Soil: one hardness h moves every parameter from loose sand (h = 0: 1500 kg/m³, c 0.5 kPa,
  // φ 35°) to hard clay (h = 1: 2050 kg/m³, c 80 kPa, φ 10°), with some scatter around the line.
  g.hardness = rng.uniform(o.hardness_min, o.hardness_max);
  const double h_soil = g.hardness;
  Soil& soil = g.plant_parameters.soil;
  soil.density = 1500.0 + 550.0 * h_soil + rng.uniform(-50.0, 50.0);
  soil.cohesion = 500.0 * std::pow(160.0, h_soil) * rng.uniform(0.8, 1.25);
  const double deg = M_PI / 180.0;
  soil.friction_angle = std::clamp(35.0 - 25.0 * h_soil + rng.uniform(-3.0, 3.0), 0.0, 45.0) * deg;
  soil.tool_friction_angle = soil.friction_angle * rng.uniform(0.5, 0.75);
  soil.adhesion = soil.cohesion * rng.uniform(0.2, 0.5);
  soil.surcharge_from_bucket_fill = true;
  g.soil_class = detail::soil_class(h_soil);

  // Surface (in t = x − x_c on the region) and where the region lies; redrawn until every
  // point of the region's surface is within reach.
  constexpr int kAttempts = 40;
  Eigen::Vector4d b = Eigen::Vector4d::Zero();
  double x_c = 0.0, half = 0.0, x_start = 6.0, x_dump = 6.0;
  bool placed = false;
  for (g.attempts = 1; g.attempts <= kAttempts && !placed; ++g.attempts) {
    const double u = rng.uniform();
    g.surface_shape = u < 0.15   ? SurfaceShape::flat
                      : u < 0.40 ? SurfaceShape::slope
                      : u < 0.60 ? SurfaceShape::mound
                      : u < 0.80 ? SurfaceShape::hollow
                                 : SurfaceShape::wave;
    half = 0.5 * rng.uniform(o.width_min, o.width_max);
    const double level = rng.uniform(o.level_min, o.level_max);
    const double grade = g.surface_shape == SurfaceShape::flat ? 0.0 : rng.uniform(-o.grade_max, o.grade_max);
    b = Eigen::Vector4d(level, grade, 0.0, 0.0);
    if (g.surface_shape == SurfaceShape::mound || g.surface_shape == SurfaceShape::hollow) {
      // A (1 − ((t − m)/L)²): a bump of height A at t = m, width ≈ 2L; the centre height stays `level`.
      const double A = (g.surface_shape == SurfaceShape::mound ? 1.0 : -1.0) * rng.uniform(0.25, 1.0) * o.amplitude_max;
      const double L = rng.uniform(0.7, 1.3) * half, m = rng.uniform(-0.4, 0.4) * half;
      b(1) += 2.0 * A * m / (L * L);
      b(2) = -A / (L * L);
    } else if (g.surface_shape == SurfaceShape::wave) {
      // A2 s² + A3 (s³ − s), s = t / half: a bowl or crest and an S-bend whose cubic rises away
      // from the machine (beyond the reach; toward the cabin it falls away).
      const double A2 = rng.uniform(-0.5, 0.5) * o.amplitude_max;
      const double A3 = rng.uniform(0.25, 1.0) * 0.6 * o.amplitude_max;  // rises away from the machine
      b(1) += -A3 / half;
      b(2) = A2 / (half * half);
      b(3) = A3 / (half * half * half);
    }
    // Not steeper than slope_max on the region (scales the relief, keeps the shape).
    double steepest = 0.0;
    for (int i = 0; i <= 200; ++i) steepest = std::max(steepest, std::abs(detail::local_slope(b, half * (i / 100.0 - 1.0))));
    if (steepest > o.slope_max) b.tail<3>() *= o.slope_max / steepest;

    const double v = rng.uniform();
    g.placement = v < o.far_edge_fraction                          ? RegionPlacement::far_edge
                  : v < o.far_edge_fraction + o.near_edge_fraction ? RegionPlacement::near_edge
                                                                   : RegionPlacement::inside;
    const double x_far = far_reach(model_, detail::local_value(b, half), o.site_max);
    const double x_near = std::max(near_reach(model_, detail::local_value(b, -half), o.site_min), o.x_near_min);
    if (!std::isfinite(x_far) || !std::isfinite(x_near)) continue;
    if (g.placement == RegionPlacement::far_edge) {
      x_c = x_far - rng.uniform(0.0, 0.25) - half;
    } else if (g.placement == RegionPlacement::near_edge) {
      x_c = x_near + rng.uniform(0.0, 0.3) + half;
    } else {
      const double lo = x_near + 0.3 + half, hi = x_far - 0.5 - half;
      if (hi < lo) continue;
      x_c = rng.uniform(lo, hi);
    }
    if (x_c - half < x_near - 1e-9) continue;  // a far-edge region longer than the reach

    // Start and dump tips radially near the region's cabin side, so the tip's transfers stay
    // over a short corridor [corridor, x_min] and just beyond x_max.
    const auto radius = [&](double lo, double hi) {
      const double from = std::clamp(x_c - half - 1.0, lo, hi);
      return rng.uniform(from, std::clamp(x_c, from, hi));
    };
    x_start = radius(4.5, 7.5);
    x_dump = radius(5.0, 7.0);
    const double corridor = std::min({x_start, x_dump, x_c - half}) - 0.5;
    // The planners continue the surface flat beyond the region's ends, the plant extrapolates
    // the polynomial: within the corridor it may fall away (air) but rise at most
    // site_rise_max above the nearer end, and depart at most site_drop_max from the centre's
    // level (scales the relief again, keeps the shape).
    const double z_near = detail::local_value(b, -half), z_far = detail::local_value(b, half);
    double rise = 0.0, depart = 0.0;
    const double t_lo = corridor - x_c, t_hi = half + 0.5;
    for (int i = 0; i <= 1000; ++i) {
      const double t = t_lo + (t_hi - t_lo) * i / 1000.0, z = detail::local_value(b, t);
      depart = std::max(depart, std::abs(z - b(0)));
      if (t < -half) rise = std::max(rise, z - z_near);
      if (t > half) rise = std::max(rise, z - z_far);
    }
    double shrink = 1.0;
    if (rise > o.site_rise_max) shrink = std::min(shrink, o.site_rise_max / rise);
    if (depart > o.site_drop_max) shrink = std::min(shrink, o.site_drop_max / depart);
    b.tail<3>() *= shrink;

    bool reachable = true;
    for (int i = 0; i <= 40 && reachable; ++i) {
      const double t = half * (i / 20.0 - 1.0);
      reachable = tip_reachable(model_, x_c + t, detail::local_value(b, t));
    }
    placed = reachable;
  }
  if (!placed) {
    // Deterministic fallback (rare): a flat region well inside the reach.
    g.surface_shape = SurfaceShape::flat;
    g.placement = RegionPlacement::inside;
    b = Eigen::Vector4d::Zero();
    x_c = 6.5;
    half = 1.5;
    x_start = x_dump = 6.0;
  } else {
    --g.attempts;  // the loop counted one past the accepted draw
  }
  const double x_min = x_c - half, x_max = x_c + half;
  g.surface_coefficients = shift_polynomial(b, x_c);
  const Polynomial surface(g.surface_coefficients, "generated surface polynomial");

  // Target: a depth of one bucket or less (reached in a pass: grading) or more (the bucket fills
  // first), as an offset of the surface, a level floor or a graded floor.
  const double bucket_depth = o.machine.geometry.bucket_length;
  g.depth_ratio = rng.chance(0.5) ? rng.uniform(o.depth_ratio_min, 1.0) : rng.uniform(1.0, o.depth_ratio_max);
  const double depth = g.depth_ratio * bucket_depth;
  const double w = rng.uniform();
  g.target_shape = w < 0.4 ? TargetShape::offset : w < 0.75 ? TargetShape::level : TargetShape::graded;
  constexpr int kSamples = 2000;
  const auto region_x = [&](int i) { return x_min + (x_max - x_min) * double(i) / kSamples; };
  if (g.target_shape == TargetShape::offset) {
    g.target_coefficients = g.surface_coefficients;
    g.target_coefficients(0) -= depth;
  } else {
    const double floor_grade = g.target_shape == TargetShape::level ? 0.0 : rng.uniform(-0.2, 0.2);
    double lowest = std::numeric_limits<double>::infinity();  // of z_surf − grade (x − x_c)
    for (int i = 0; i <= kSamples; ++i) lowest = std::min(lowest, surface.value(region_x(i)) - floor_grade * (region_x(i) - x_c));
    g.target_coefficients = shift_polynomial(Eigen::Vector2d(lowest - depth, floor_grade), x_c);
  }
  const Polynomial target(g.target_coefficients, "generated target polynomial");
  g.task.terrain = Terrain(surface, target, x_min, x_max);

  double gap = std::numeric_limits<double>::infinity(), lo = gap, hi = -gap;
  g.max_slope = 0.0;
  for (int i = 0; i <= kSamples; ++i) {
    const double x = region_x(i), z = surface.value(x);
    gap = std::min(gap, z - target.value(x));
    lo = std::min(lo, z);
    hi = std::max(hi, z);
    g.max_slope = std::max(g.max_slope, std::abs(surface.derivative(x)));
  }
  g.depth = gap;
  g.relief = hi - lo;

  // Swings: the dig anywhere in ±1 rad; start and dump swung away from it to either side.
  const Limits& lim = o.machine.limits;
  const auto swing = [&](double psi) { return std::clamp(psi, lim.swing_angle_min, lim.swing_angle_max); };
  g.task.swing_dig = swing(rng.uniform(-1.0, 1.0));
  const double start_swing = swing(g.task.swing_dig + rng.sign() * rng.uniform(0.6, 1.6));
  g.task.dump_swing = swing(g.task.swing_dig + rng.sign() * rng.uniform(1.2, 1.9));

  // Start at rest and dump pose, the tip above the site's ground (the plant's soil force acts
  // at any swing angle): up to 30 draws each, then the shipped scenarios' poses raised clear.
  const auto pose = [&](double x, double z_lo, double z_hi, double clearance, double th_lo, double th_hi, double psi,
                        const Eigen::Vector3d& fallback, Eigen::Vector3d& tip) {
    for (int k = 0; k < 30; ++k) {
      tip = Eigen::Vector3d(x, std::max(rng.uniform(z_lo, z_hi), surface.value(x) + clearance), rng.uniform(th_lo, th_hi));
      const InverseKinematicsResult ik = model_.inverse_kinematics(tip, psi);
      if (ik.ok()) return ik.q_theta;
    }
    tip = fallback;
    tip(1) = std::max(tip(1), surface.value(tip(0)) + clearance);
    return model_.inverse_kinematics(tip, psi).q_theta;
  };
  Eigen::Vector3d start_tip, dump_tip;
  g.task.start_q_theta = pose(x_start, 1.0, 3.0, 0.8, 0.8, 1.6, start_swing, Eigen::Vector3d(6.0, 2.0, 1.2), start_tip);
  pose(x_dump, 2.5, 3.5, 1.5, 2.6, 3.0, g.task.dump_swing, Eigen::Vector3d(6.0, 3.0, 2.9), dump_tip);
  g.task.dump_tip = dump_tip;
  if (!g.task.start_q_theta.allFinite() || !model_.inverse_kinematics(dump_tip, g.task.dump_swing).ok())
    detail::raise("ScenarioGenerator: no reachable start or dump pose for index " + std::to_string(index));

  g.name = "gen_" + std::to_string(seed_) + "_" + std::to_string(index);
  g.description = "Generated (seed " + std::to_string(seed_) + ", index " + std::to_string(index) + "): " +
                  to_string(g.surface_shape) + " surface over x in " +
                  detail::format("[%.2f, %.2f] m (", x_min, x_max) + to_string(g.placement) +
                  detail::format("; relief %.2f m, max slope %.2f), ", g.relief, g.max_slope) +
                  to_string(g.target_shape) +
                  detail::format(" target %.2f m deep (%.2f bucket depths), ", g.depth, g.depth_ratio) + g.soil_class +
                  detail::format(" (h %.2f, cohesion %.1f kPa, friction %.1f deg), ", h_soil, 1e-3 * soil.cohesion,
                                 soil.friction_angle / deg) +
                  detail::format("dig swing %.3f rad.", g.task.swing_dig);
  return g;
}

}  // namespace excaplan
