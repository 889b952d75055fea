#pragma once
/// @file excavation_goal.hpp
/// @brief What can be dug: the target clipped to where a digging pose reaches it, with walls no
///        steeper than the machine and the soil allow (docs/excavation.md).

#include "excaplan/common.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/model/model.hpp"

#include <cmath>
#include <utility>
#include <vector>

namespace excaplan {

/// @brief Settings of achievable_goal().
struct ExcavationGoalOptions {
  double spacing = 0.05;  ///< grid of the goal, m
  /// Steepest wall, rad from the horizontal: 75° is a short-term cut of a few metres in cohesive
  /// soil; loose soil needs less (its angle of repose, about 35°).
  double max_wall_slope = 75.0 * M_PI / 180.0;
  double reach_margin = 0.05;  ///< the goal stays this far above the lowest digging pose, m
  /// A digging pose has its heel above a level cut line by bucket-bottom length × sin of this,
  /// rad (the dig NLP's clearance α_min plus a margin).
  double digging_clearance = 10.0 * M_PI / 180.0;
  int reach_samples = 40;  ///< samples per cylinder of the workspace scan (≥ 4)

  /// @throws excaplan::invalid_argument naming the first bad option.
  void check() const;
};

/// @brief The achievable goal over the dig region and the ground next to it.
struct ExcavationGoal {
  HeightProfile goal{0.0, 1.0, Eigen::VectorXd::Zero(2)};    ///< z_goal on the goal grid: ground outside [x_min, x_max]
  HeightProfile target{0.0, 1.0, Eigen::VectorXd::Zero(2)};  ///< the target on the same grid (ground outside the region)
  /// Lowest tip height of a digging pose at each goal node, m (+inf: no digging pose there).
  Eigen::VectorXd reach_floor;
  double x_min = 0.0, x_max = 0.0;  ///< the dig region
  /// Cross-section between goal and target inside the region, m²: raised because no digging
  /// pose reaches the target, and raised by the wall slope.
  double unreachable_area = 0.0, wall_area = 0.0;
  /// Where the goal lies above the target by more than 1 mm inside the region, [x_a, x_b], m.
  std::vector<std::pair<double, double>> departures;
  /// Fraction of [x_min, x_max] where the goal equals the target (within 1 mm).
  double target_fraction = 0.0;

  double height(double x) const noexcept { return goal.height(x); }
};

/// @brief Gaps between a ground profile and the goal over the dig region (on the ground's nodes
///        inside it).
struct GoalGap {
  double remaining_area = 0.0;  ///< ∫ max(0, ground − goal) dx, m² (× bucket width: m³)
  double mean_abs = 0.0;        ///< mean |ground − goal|, m
  double max_abs = 0.0;         ///< largest |ground − goal|, m
  double max_above = 0.0;       ///< largest ground − goal (soil left), m
  double max_below = 0.0;       ///< largest goal − ground (dug too deep), m
};

/// @brief The achievable goal for `terrain`'s target on the ground `ground`, dug at swing
///        angle `swing` (see the file comment).
/// @throws excaplan::invalid_argument for bad options or a region outside the ground's grid.
ExcavationGoal achievable_goal(const Model& model, const Terrain& terrain, const HeightProfile& ground,
                               double swing, const ExcavationGoalOptions& options = {});

/// @brief Lowest tip height of a digging pose (ExcavationGoalOptions::digging_clearance) at
///        each of `x`, m, +inf where none reaches: a scan of the cylinder strokes.
Eigen::VectorXd digging_reach_floor(const Model& model, const Eigen::VectorXd& x, double swing,
                                    const ExcavationGoalOptions& options = {});

/// @brief Gap statistics of `ground` against `goal` over the region.
GoalGap goal_gap(const HeightProfile& ground, const ExcavationGoal& goal);

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/excavation_goal.hxx"
#endif
