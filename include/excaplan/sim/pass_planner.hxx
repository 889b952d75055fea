#pragma once
/// @file pass_planner.hxx
/// @brief Definitions of pass_planner.hpp.
#include "excaplan/sim/pass_planner.hpp"

#include "excaplan/env/height_field.hpp"

#include <algorithm>
#include <limits>
#include <vector>

namespace excaplan {

EXCAPLAN_INLINE void PassPlannerOptions::check() const {
  const auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(layer_depth)) detail::raise("PassPlannerOptions: layer_depth must be positive");
  if (!positive(fill)) detail::raise("PassPlannerOptions: fill must be positive");
  if (!(std::isfinite(done_tolerance) && done_tolerance >= 0.0))
    detail::raise("PassPlannerOptions: done_tolerance must be non-negative");
  if (!(std::isfinite(grading_depth) && grading_depth >= 0.0))
    detail::raise("PassPlannerOptions: grading_depth must be non-negative");
  if (!(std::isfinite(overlap) && overlap >= 0.0)) detail::raise("PassPlannerOptions: overlap must be non-negative");
  if (!(std::isfinite(floor_margin) && floor_margin >= 0.0))
    detail::raise("PassPlannerOptions: floor_margin must be non-negative");
  if (!(std::isfinite(wall_margin) && wall_margin >= 0.0 && std::isfinite(grading_wall_margin) &&
        grading_wall_margin >= 0.0))
    detail::raise("PassPlannerOptions: wall_margin and grading_wall_margin must be non-negative");
  if (!(std::isfinite(grading_margin) && grading_margin >= 0.0))
    detail::raise("PassPlannerOptions: grading_margin must be non-negative");
  if (!(positive(grading_window) && grading_window >= min_window))
    detail::raise("PassPlannerOptions: grading_window must be at least min_window");
  if (!(positive(max_window) && max_window >= min_window))
    detail::raise("PassPlannerOptions: max_window must be at least min_window");
  if (!positive(min_window)) detail::raise("PassPlannerOptions: min_window must be positive");
  if (!positive(spacing)) detail::raise("PassPlannerOptions: spacing must be positive");
  if (!(std::isfinite(min_layer_fill) && min_layer_fill >= 0.0))
    detail::raise("PassPlannerOptions: min_layer_fill must be non-negative");
}

EXCAPLAN_INLINE bool plan_next_pass(const HeightProfile& ground, const ExcavationGoal& goal, double capacity_area,
                                    const PassPlannerOptions& o, PassWindow& window, Terrain& terrain,
                                    const std::vector<PassWindow>& avoid, const HeightProfile* depth_cap) {
  o.check();
  if (!(std::isfinite(capacity_area) && capacity_area > 0.0))
    detail::raise("plan_next_pass: capacity_area must be positive");
  if (depth_cap != nullptr && !(depth_cap->heights().allFinite() && depth_cap->heights().minCoeff() > 0.0))
    detail::raise("plan_next_pass: depth_cap must be finite and positive");
  // Material above the goal on the goal's nodes inside the region.
  std::vector<double> xs, rs;
  for (Eigen::Index i = 0; i < goal.goal.size(); ++i) {
    const double xi = goal.goal.x_at(i);
    if (xi < goal.x_min - 1e-9 || xi > goal.x_max + 1e-9) continue;
    const bool avoided = std::any_of(avoid.begin(), avoid.end(), [&](const PassWindow& w) {
      return xi >= w.x_lo - 1e-9 && xi <= w.x_hi + 1e-9;
    });
    xs.push_back(xi);
    rs.push_back(avoided ? 0.0 : std::max(0.0, ground.height(xi) - goal.goal.heights()(i)));
  }
  if (xs.size() < 2) return false;
  const double r_max = *std::max_element(rs.begin(), rs.end());
  if (r_max <= o.done_tolerance) return false;
  const double dx = xs[1] - xs[0];
  // The highest goal within `reach` of x: the goal kept that far off its walls.
  const auto wall_goal = [&](double x, double reach) {
    double z = goal.height(x);
    for (int j = -4; j <= 4; ++j) z = std::max(z, goal.height(x + 0.25 * reach * j));
    return z;
  };
  const double d = o.layer_depth;
  const auto cap = [&](double x) { return depth_cap != nullptr ? std::min(d, depth_cap->height(x)) : d; };

  // The window starts at the far end of the top layer (material within half a layer of the
  // thickest) and grows toward the cabin until it holds a bucket.
  const double top = std::max(o.done_tolerance, r_max - 0.5 * d);
  std::ptrdiff_t far = std::ptrdiff_t(xs.size()) - 1;
  while (far > 0 && rs[size_t(far)] < top) --far;
  // A thin top layer (the grading pass) gets a shorter window.
  const double longest = r_max <= o.grading_depth + o.floor_margin ? o.grading_window : o.max_window;
  std::ptrdiff_t lo = far;
  double area = 0.0;
  for (std::ptrdiff_t k = far; k >= 0; --k) {
    lo = k;
    area += std::min(rs[size_t(k)], cap(xs[size_t(k)])) * dx;
    if (area >= o.fill * capacity_area || xs[size_t(far)] - xs[size_t(k)] >= longest) break;
  }
  // The window reaches back over the ground already cut, so that the dive into the layer
  // happens there and leaves no ridge against the previous pass.
  std::ptrdiff_t hi = far;
  while (hi + 1 < std::ptrdiff_t(xs.size()) && xs[size_t(hi + 1)] - xs[size_t(far)] <= o.overlap + 1e-9) ++hi;
  // Layer soil left within another overlap of the far end (the top of a wall) comes along:
  // left there, it would stand as a tall face beside every later dive. A wall already down to
  // its layer floor does not: the dive would run down all of it for nothing.
  const auto layer_soil = [&](std::ptrdiff_t k) {  // rs is 0 where set aside
    return rs[size_t(k)] > 0.0 &&
           ground.height(xs[size_t(k)]) - (wall_goal(xs[size_t(k)], o.wall_margin) + o.floor_margin) > o.done_tolerance;
  };
  std::ptrdiff_t end = hi;
  while (end + 1 < std::ptrdiff_t(xs.size()) && layer_soil(end + 1) &&
         xs[size_t(end + 1)] - xs[size_t(hi)] <= o.overlap + 1e-9)
    ++end;
  bool rest_clear = true;
  for (std::ptrdiff_t k = end + 1; k < std::ptrdiff_t(xs.size()); ++k) rest_clear = rest_clear && !layer_soil(k);
  if (rest_clear) hi = end;
  // Too short a strip (the end of a layer): widen it, first away from the cabin.
  while (xs[size_t(hi)] - xs[size_t(lo)] < o.min_window && (hi + 1 < std::ptrdiff_t(xs.size()) || lo > 0)) {
    if (hi + 1 < std::ptrdiff_t(xs.size())) ++hi;
    else --lo;
  }
  double thickest = 0.0;
  for (std::ptrdiff_t k = lo; k <= hi; ++k) thickest = std::max(thickest, rs[size_t(k)]);

  PassWindow w;
  w.x_lo = xs[size_t(lo)];
  w.x_hi = xs[size_t(hi)];
  w.grading = thickest <= o.grading_depth + o.floor_margin;
  // The grading pass cuts its whole material, every other pass a layer; both within the cap.
  const auto layer = [&](double x) { return w.grading ? std::min(thickest + o.done_tolerance, cap(x)) : cap(x); };
  const Eigen::Index cells = std::max<Eigen::Index>(1, Eigen::Index(std::ceil((w.x_hi - w.x_lo) / o.spacing - 1e-9)));
  const double h = (w.x_hi - w.x_lo) / double(cells);
  Eigen::VectorXd s(cells + 1), f(cells + 1);
  const auto make_floor = [&]() {
    w.layer_depth = d;
    for (std::ptrdiff_t k = lo; k <= hi; ++k) w.layer_depth = std::min(w.layer_depth, layer(xs[size_t(k)]));
    for (Eigen::Index i = 0; i <= cells; ++i) {
      const double xi = w.x_lo + h * double(i);
      s(i) = ground.height(xi);
      // At least 1 mm below the ground, so that the floor stays under the surface between knots.
      const double floor = w.grading ? wall_goal(xi, o.grading_wall_margin) + o.grading_margin
                                     : wall_goal(xi, o.wall_margin) + o.floor_margin;
      f(i) = std::min(std::max(floor, s(i) - layer(xi)), s(i) - 1e-3);
    }
    return h * ((s - f).sum() - 0.5 * (s(0) - f(0) + s(cells) - f(cells)));
  };
  // A layer that would leave most of the window's soil (it stands on the walls, or thinner than
  // floor_margin above the goal elsewhere) gives way to the grading pass.
  if (make_floor() < o.min_layer_fill * capacity_area && !w.grading) {
    w.grading = true;
    make_floor();
  }
  const HeightField surface(w.x_lo, h, s, "pass surface");
  for (int attempt = 0;; ++attempt) {
    const HeightField floor(w.x_lo, h, f, "pass floor");
    Terrain t;
    t.surface = surface;
    t.target = floor;
    t.x_min = w.x_lo;
    t.x_max = w.x_hi;
    const double gap = t.smallest_gap().second;  // {x, gap}
    if (gap >= 0.0 || attempt == 3) {
      t.check();
      w.area = surface.integral(w.x_lo, w.x_hi) - floor.integral(w.x_lo, w.x_hi);
      window = w;
      terrain = std::move(t);
      return true;
    }
    f.array() -= 2.0 * (-gap) + 1e-3;  // the two interpolants cross between knots: lower the floor
  }
}

}  // namespace excaplan
