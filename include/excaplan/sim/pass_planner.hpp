#pragma once
/// @file pass_planner.hpp
/// @brief The next pass of a multi-pass excavation: its dig window and layer from the material
///        left above the achievable goal, as the terrain the dig NLP plans on
///        (docs/excavation.md).

#include "excaplan/common.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/sim/excavation_goal.hpp"

#include <vector>

namespace excaplan {

/// @brief Settings of plan_next_pass().
struct PassPlannerOptions {
  double layer_depth = 0.6;      ///< a pass cuts at most this far below the current ground, m
  /// A window holds fill × V_max of material (the dig NLP then fills the bucket up to its
  /// capacity at the final bucket angle).
  double fill = 1.0;
  double done_tolerance = 0.03;  ///< soil thinner than this above the goal is left alone, m
  /// A window whose material is nowhere thicker than this is cut down to the goal itself (the
  /// grading pass), m.
  double grading_depth = 0.25;
  /// Layers other than the grading pass stop this far above the goal, m: the timed reference
  /// between the dig's waypoints, and the tracking, can cut deeper than the waypoints.
  double floor_margin = 0.1;
  double grading_margin = 0.0;   ///< the grading pass stops this far above the goal, m
  /// The floor keeps this far from the goal's walls horizontally, m (the highest goal within
  /// it, plus the margin): a tip that lags outward by a few cm while it dives cuts a steep wall
  /// several times as deep (×3.7 at 75°). Layer passes, then the grading pass.
  double wall_margin = 0.05;
  /// The grading pass's: a diving tip lags into a far wall by up to 3.5 cm (measured), which
  /// at 75° is 13 cm below the goal. With 1.5 cm (or 0.5 cm on the cabin's side only) the deep
  /// job left 1.36 (0.46) m³ instead of 0.16: the guard stopped its dives down the 3 m walls.
  double grading_wall_margin = 0.02;
  double min_window = 0.8;       ///< shortest window, m
  /// Longest window, m: over a longer cut the dig NLP's waypoints are too sparse for the timed
  /// reference between them to stay on a thin layer.
  double max_window = 2.5;
  double grading_window = 1.8;  ///< longest window of a grading pass, m (see max_window)
  /// A layer pass whose floor leaves less than this × V_max to cut in its window (the soil left
  /// stands on a wall, within wall_margin, or within floor_margin of the goal) is a grading pass.
  double min_layer_fill = 0.15;
  double overlap = 0.5;     ///< a window reaches this far back over the ground already cut, m
  double spacing = 0.05;    ///< knots of the pass terrain's height fields, m

  /// @throws excaplan::invalid_argument naming the first bad option.
  void check() const;
};

/// @brief One pass's window.
struct PassWindow {
  double x_lo = 0.0, x_hi = 0.0;  ///< the pass's dig region, m
  double layer_depth = 0.0;       ///< its layer cap, m (the smallest over the window)
  bool grading = false;           ///< the floor is the goal over the whole window
  double area = 0.0;              ///< ∫ (ground − floor) dx over the window, m² (× width: m³)
};

/// @brief Chooses the next pass: layers from the far end of the region toward the cabin, each
///        window holding about one bucket of the thickest material left. `terrain` becomes the
///        pass's terrain: surface the ground, target the layer floor max(goal, ground − depth),
///        both as height fields over the window.
/// @param capacity_area the bucket's V_max divided by its width, m²
/// @param avoid windows not to dig now (their plans failed): their material is left for later
/// @param depth_cap where given, a layer is at most depth_cap->height(x) thick at x (as well as
///        layer_depth): force_limited_layer_depth() of sim/layer_depth.hpp
/// @return false (and leaves `window` and `terrain` alone) when no soil thicker than
///         done_tolerance is left above the goal outside `avoid`.
bool plan_next_pass(const HeightProfile& ground, const ExcavationGoal& goal, double capacity_area,
                    const PassPlannerOptions& options, PassWindow& window, Terrain& terrain,
                    const std::vector<PassWindow>& avoid = {}, const HeightProfile* depth_cap = nullptr);

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/pass_planner.hxx"
#endif
