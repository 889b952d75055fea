#pragma once
/// @file layer_depth.hpp
/// @brief How deep a pass may cut where: the deepest layer whose earthmoving-equation force the
///        cylinders hold with a margin, at a digging pose at the layer's floor
///        (docs/excavation.md, The next pass).

#include "excaplan/common.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/soil.hpp"
#include "excaplan/model/model.hpp"

#include <vector>

namespace excaplan {

/// @brief Settings of force_limited_layer_depth().
struct LayerDepthOptions {
  /// The static cylinder forces (gravity, a full bucket, the soil's resistance) may use this
  /// fraction of a limit: the rest is for the motion, the friction and the tracking.
  double force_fraction = 0.8;
  double min_depth = 0.1;    ///< a layer is never thinner than this, m (even if it overloads)
  double spacing = 0.25;     ///< grid of the result, m
  /// Inclination of the bucket bottom above the horizontal at the evaluated pose, rad: a low
  /// rake, as at the start of a cut, where the earthmoving equation's factors are largest.
  double rake = 0.5;
  int bisections = 10;       ///< steps of the search for the depth

  /// @throws excaplan::invalid_argument naming the first bad option.
  void check() const;
};

/// @brief Share of its limit the most loaded pitch cylinder needs to hold the machine still at
///        `q_theta` against gravity, `payload_volume` m³ in the bucket and the soil's full
///        resistance to a cut `depth` deep: max_j u_j / u_max_j (u_j ≥ 0) or u_j / u_min_j.
double static_force_usage(const Model& model, const SoilModel& soil, const Eigen::Vector4d& q_theta, double depth,
                          double payload_volume);

/// @brief The largest static_force_usage() along a planned dig: at each waypoint (cylinder
///        lengths `L` [L_B, L_A, L_K], tip pose `tip` [x, z, θ]) below `ground`, its depth, its
///        own rake and the soil its path has cut from `ground` so far (at most V_max) in the
///        bucket. 0 for an empty or mismatched path.
double dig_force_usage(const Model& model, const SoilModel& soil, const HeightProfile& ground,
                       const std::vector<Eigen::Vector3d>& L, const std::vector<Eigen::Vector3d>& tip);

/// @brief The layer depth cap over [x_min, x_max] on `ground`: at each grid point the largest
///        depth in [min_depth, max_depth] for which a digging pose (the tip at the layer's floor,
///        the bottom at `rake`, a full bucket) keeps static_force_usage() within
///        force_fraction; min_depth where none does or no digging pose reaches, max_depth
///        outside the reach of the search. Read it with height(x).
HeightProfile force_limited_layer_depth(const Model& model, const SoilModel& soil, const HeightProfile& ground,
                                        double x_min, double x_max, double max_depth,
                                        const LayerDepthOptions& options = {});

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/layer_depth.hxx"
#endif
