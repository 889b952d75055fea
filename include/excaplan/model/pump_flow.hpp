#pragma once
/// @file pump_flow.hpp
/// @brief The pump flows of eq. (10d) (docs/design.md, eq. (10)) for the global planner: the exact
///        flows, and their description as a maximum of linear functions, which bounds the flow of a
///        whole Bernstein curve by linear rows on its derivative control points.
///
/// f_i(q̇) = Σ_j A⁺_ij max(q̇_j, 0) + A⁻_ij max(−q̇_j, 0) (the formula of local/constraints.hpp,
/// `PhysicalConstraints::flows`). Per coordinate, A⁺ max(v, 0) + A⁻ max(−v, 0) = max over
/// σ ∈ {+1, −1} of a(σ) σ v (a(+) = A⁺, a(−) = A⁻, both ≥ 0), so f_i is the maximum over the
/// sign patterns σ of the coordinates pump i serves (a non-zero A⁺ or A⁻: on the default
/// machine pump 1 feeds boom and bucket, pump 2 swing, boom and arm) of the linear functions
/// Σ_j a_ij(σ_j) σ_j q̇_j. f_i is therefore convex and positively homogeneous, and for a curve
/// q̇(s) = (1/T) Σ_k d_k B_k(s) (B_k ≥ 0, Σ B_k = 1) f_i(q̇(s)) ≤ (1/T) max_k f_i(d_k): the rows
/// Σ_j a_ij(σ_j) σ_j d_kj ≤ f_max,i T for every k and σ bound the flow along the whole curve.

#include "excaplan/common.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <vector>

namespace excaplan {

/// @brief Exact pump flows f (eq. (10d)), m³/s.
inline Eigen::Vector2d pump_flows(const Limits& limits, const Eigen::Vector4d& qdot_L) noexcept {
  const Eigen::Vector4d extend = qdot_L.cwiseMax(0.0), retract = (-qdot_L).cwiseMax(0.0);
  return limits.pump_area_extend * extend + limits.pump_area_retract * retract;
}

/// @brief max_i f_i(q̇) / f_max,i: the fraction of the pump limits q̇ uses.
inline double pump_flow_ratio(const Limits& limits, const Eigen::Vector4d& qdot_L) noexcept {
  return pump_flows(limits, qdot_L).cwiseQuotient(limits.pump_flow_max).maxCoeff();
}

/// @brief One linear piece of a pump flow: f_pump(q̇) ≥ coefficients · q̇, with equality on the
///        orthant of its sign pattern.
struct PumpFlowPiece {
  int pump = 0;
  Eigen::Vector4d coefficients = Eigen::Vector4d::Zero();  ///< a_j(σ_j) σ_j, zero where not served
};

/// @brief Every linear piece of both pumps (2^|served| per pump), pump by pump.
inline std::vector<PumpFlowPiece> pump_flow_pieces(const Limits& limits) {
  std::vector<PumpFlowPiece> pieces;
  for (int i = 0; i < 2; ++i) {
    int served[4], count = 0;
    for (int j = 0; j < 4; ++j)
      if (limits.pump_area_extend(i, j) > 0.0 || limits.pump_area_retract(i, j) > 0.0) served[count++] = j;
    for (int pattern = 0; pattern < (1 << count); ++pattern) {
      PumpFlowPiece p;
      p.pump = i;
      for (int c = 0; c < count; ++c) {
        const int j = served[c];
        const bool extend = (pattern >> c) & 1;
        p.coefficients(j) = extend ? limits.pump_area_extend(i, j) : -limits.pump_area_retract(i, j);
      }
      pieces.push_back(p);
    }
  }
  return pieces;
}

}  // namespace excaplan
