#pragma once
/// @file excavation_goal.hxx
/// @brief Definitions of excavation_goal.hpp.
#include "excaplan/sim/excavation_goal.hpp"

#include "excaplan/model/kinematics.hpp"

#include <algorithm>
#include <limits>

namespace excaplan {

EXCAPLAN_INLINE void ExcavationGoalOptions::check() const {
  if (!(std::isfinite(spacing) && spacing > 0.0)) detail::raise("ExcavationGoalOptions: spacing must be positive");
  if (!(max_wall_slope > 0.0 && max_wall_slope < M_PI / 2))
    detail::raise("ExcavationGoalOptions: max_wall_slope must lie in (0, pi/2) rad");
  if (!(std::isfinite(reach_margin) && reach_margin >= 0.0))
    detail::raise("ExcavationGoalOptions: reach_margin must be non-negative");
  if (!(digging_clearance >= 0.0 && digging_clearance < M_PI / 2))
    detail::raise("ExcavationGoalOptions: digging_clearance must lie in [0, pi/2) rad");
  if (reach_samples < 4 || reach_samples > 400)
    detail::raise("ExcavationGoalOptions: reach_samples must lie in [4, 400]");
}

EXCAPLAN_INLINE Eigen::VectorXd digging_reach_floor(const Model& model, const Eigen::VectorXd& x, double swing,
                                                    const ExcavationGoalOptions& options) {
  options.check();
  const double inf = std::numeric_limits<double>::infinity();
  Eigen::VectorXd floor = Eigen::VectorXd::Constant(x.size(), inf);
  if (x.size() < 2) return floor;
  const double x0 = x(0), dx = (x(x.size() - 1) - x(0)) / double(x.size() - 1);
  if (!(dx > 0.0)) return floor;
  const Limits& lim = model.parameters().limits;
  const double sin_clear = std::sin(options.digging_clearance);
  const int n = options.reach_samples;
  auto stroke = [&](int j, int i) {
    return lim.cylinder_length_min(j) + (lim.cylinder_length_max(j) - lim.cylinder_length_min(j)) * double(i) / (n - 1);
  };
  for (int b = 0; b < n; ++b)
    for (int a = 0; a < n; ++a)
      for (int k = 0; k < n; ++k) {
        const Eigen::Vector4d q_L(swing, stroke(0, b), stroke(1, a), stroke(2, k));
        const ChainPose<double> p = chain_pose(model.geometry(), model.joint_angles(q_L));
        const Eigen::Vector2d bottom = p.heel - p.tip;
        // Heel trailing the tip (away from the cabin) and above a level cut line.
        if (!(bottom.x() > 0.0 && bottom.y() >= bottom.norm() * sin_clear)) continue;
        const double f = std::round((p.tip.x() - x0) / dx);
        if (!(f >= 0.0 && f < double(x.size()))) continue;
        double& z = floor(Eigen::Index(f));
        z = std::min(z, p.tip.y());
      }
  // A node between two sampled ones (the scan is coarser than a fine grid) takes their mean.
  for (Eigen::Index i = 1; i + 1 < floor.size(); ++i)
    if (!std::isfinite(floor(i))) {
      Eigen::Index j = i + 1;
      while (j < floor.size() && !std::isfinite(floor(j)) && j - i < 4) ++j;
      if (j < floor.size() && std::isfinite(floor(j)) && std::isfinite(floor(i - 1)))
        for (Eigen::Index m = i; m < j; ++m)
          floor(m) = floor(i - 1) + (floor(j) - floor(i - 1)) * double(m - i + 1) / double(j - i + 1);
    }
  return floor;
}

EXCAPLAN_INLINE ExcavationGoal achievable_goal(const Model& model, const Terrain& terrain, const HeightProfile& ground,
                                               double swing, const ExcavationGoalOptions& options) {
  options.check();
  terrain.check();
  if (!(terrain.x_min >= ground.x_start() && terrain.x_max <= ground.x_end()))
    detail::raise("achievable_goal: the dig region lies outside the ground profile");
  ExcavationGoal out;
  out.x_min = terrain.x_min;
  out.x_max = terrain.x_max;
  // The grid has nodes on x_min and x_max, and the goal meets the ground there: nothing
  // outside the region is dug, so each wall starts at the region's edge.
  const Eigen::Index region_cells =
      std::max<Eigen::Index>(1, Eigen::Index(std::ceil((terrain.x_max - terrain.x_min) / options.spacing - 1e-9)));
  const double dx = (terrain.x_max - terrain.x_min) / double(region_cells);
  const Eigen::Index before = Eigen::Index(std::floor((terrain.x_min - ground.x_start()) / dx + 1e-9));
  const Eigen::Index after = Eigen::Index(std::floor((ground.x_end() - terrain.x_max) / dx + 1e-9));
  const Eigen::Index cells = before + region_cells + after;
  const double x_start = terrain.x_min - dx * double(before);
  Eigen::VectorXd x(cells + 1), z_ground(cells + 1), z_target(cells + 1), z_clip(cells + 1);
  for (Eigen::Index i = 0; i <= cells; ++i) x(i) = x_start + dx * double(i);
  x(before) = terrain.x_min;  // exactly, not to rounding
  x(before + region_cells) = terrain.x_max;
  out.reach_floor = digging_reach_floor(model, x, swing, options);
  const auto inside_node = [&](Eigen::Index i) { return i >= before && i <= before + region_cells; };
  for (Eigen::Index i = 0; i <= cells; ++i) {
    z_ground(i) = ground.height(x(i));
    if (inside_node(i)) {
      z_target(i) = std::min(terrain.target_height(x(i)), z_ground(i));
      z_clip(i) = std::min(std::max(z_target(i), out.reach_floor(i) + options.reach_margin), z_ground(i));
    } else {
      z_target(i) = z_clip(i) = z_ground(i);
    }
  }
  // The slope-limited envelope: the lowest profile above z_clip with |dz/dx| ≤ tan(slope).
  const double drop = std::tan(options.max_wall_slope) * dx;
  Eigen::VectorXd g = z_clip;
  g(before) = z_ground(before);
  g(before + region_cells) = z_ground(before + region_cells);
  for (Eigen::Index i = 1; i <= cells; ++i) g(i) = std::max(g(i), g(i - 1) - drop);
  for (Eigen::Index i = cells - 1; i >= 0; --i) g(i) = std::max(g(i), g(i + 1) - drop);
  g = g.cwiseMin(z_ground);

  double region_nodes = 0.0, equal_nodes = 0.0;
  Eigen::Index run_start = -1;
  for (Eigen::Index i = 0; i <= cells; ++i) {
    const bool in = inside_node(i);
    const bool departs = in && g(i) - z_target(i) > 1e-3;
    if (in) {
      // Trapezoid weights: half cells at the region's first and last node.
      const double w = dx * ((i > before ? 0.5 : 0.0) + (i < before + region_cells ? 0.5 : 0.0));
      out.unreachable_area += w * (z_clip(i) - z_target(i));
      out.wall_area += w * (g(i) - z_clip(i));
      region_nodes += 1.0;
      if (!departs) equal_nodes += 1.0;
    }
    if (departs && run_start < 0) run_start = i;
    if (!departs && run_start >= 0) {
      out.departures.emplace_back(x(run_start), x(i - 1));
      run_start = -1;
    }
  }
  if (run_start >= 0) out.departures.emplace_back(x(run_start), x(cells));
  out.target_fraction = region_nodes > 0.0 ? equal_nodes / region_nodes : 0.0;
  out.goal = HeightProfile(x_start, dx, g);
  out.target = HeightProfile(x_start, dx, z_target);
  return out;
}

EXCAPLAN_INLINE GoalGap goal_gap(const HeightProfile& ground, const ExcavationGoal& goal) {
  GoalGap gap;
  int count = 0;
  for (Eigen::Index i = 0; i < ground.size(); ++i) {
    const double xi = ground.x_at(i);
    if (xi < goal.x_min - 1e-9 || xi > goal.x_max + 1e-9) continue;
    const double e = ground.heights()(i) - goal.height(xi);
    gap.mean_abs += std::abs(e);
    gap.max_abs = std::max(gap.max_abs, std::abs(e));
    gap.max_above = std::max(gap.max_above, e);
    gap.max_below = std::max(gap.max_below, -e);
    ++count;
  }
  if (count > 0) gap.mean_abs /= count;
  // ∫ max(0, ground − goal) on a grid finer than both profiles.
  const int n = std::max(2, int(std::ceil((goal.x_max - goal.x_min) / (0.25 * std::min(ground.spacing(), goal.goal.spacing())))));
  const double h = (goal.x_max - goal.x_min) / n;
  for (int i = 0; i <= n; ++i) {
    const double xi = goal.x_min + h * i;
    const double e = std::max(0.0, ground.height(xi) - goal.height(xi));
    gap.remaining_area += (i == 0 || i == n ? 0.5 : 1.0) * h * e;
  }
  return gap;
}

}  // namespace excaplan
