#pragma once
/// @file pump_limit.hxx
/// @brief Definitions of pump_limit.hpp (included by it in header-only mode; compiled by
///        src/sim/pump_limit.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/pump_limit.hpp"

#include <algorithm>
#include <cmath>

namespace excaplan {

EXCAPLAN_INLINE PumpLimit::PumpLimit(const Limits& limits)
    : extend_(limits.pump_area_extend), retract_(limits.pump_area_retract), flow_max_(limits.pump_flow_max),
      power_max_(limits.power_max) {
  if (!(std::isfinite(flow_max_(0)) && flow_max_(0) > 0.0 && std::isfinite(flow_max_(1)) && flow_max_(1) > 0.0))
    detail::raise("PumpLimit: limits.pump_flow_max must be finite and positive");
  if (!(std::isfinite(power_max_) && power_max_ > 0.0))
    detail::raise("PumpLimit: limits.power_max must be finite and positive");
  if (!detail::all_finite(extend_) || !detail::all_finite(retract_) || (extend_.array() < 0.0).any() ||
      (retract_.array() < 0.0).any())
    detail::raise("PumpLimit: limits.pump_area_extend and pump_area_retract must be finite and non-negative");
}

EXCAPLAN_INLINE Eigen::Vector2d PumpLimit::flows(const Eigen::Vector4d& qdot_L) const noexcept {
  Eigen::Vector2d f = Eigen::Vector2d::Zero();
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 4; ++j) f(i) += area(i, j, qdot_L(j)) * std::abs(qdot_L(j));
  return f;
}

EXCAPLAN_INLINE PumpShare PumpLimit::share(const Eigen::Vector4d& qdot_L, const Eigen::Vector4d& u) const noexcept {
  PumpShare s;
  s.demand_flow = flows(qdot_L);
  s.demand_power = u.dot(qdot_L);
  // Flow: the more over-demanded pump first; its cylinders get its fraction.
  const Eigen::Vector2d ratio = s.demand_flow.cwiseQuotient(flow_max_);
  const int first = ratio(0) >= ratio(1) ? 0 : 1, other = 1 - first;
  if (ratio(first) > 1.0 + kTolerance) {
    s.flow_limited = true;
    const double s_first = 1.0 / ratio(first);
    double fixed = 0.0, free = 0.0;  // the other pump's flow to shared and to its own cylinders
    for (int j = 0; j < 4; ++j) {
      const double v = std::abs(qdot_L(j));
      if (area(first, j, qdot_L(j)) * v > 0.0) {
        s.scale(j) = s_first;
        fixed += area(other, j, qdot_L(j)) * v * s_first;
      } else {
        free += area(other, j, qdot_L(j)) * v;
      }
    }
    if (free - (flow_max_(other) - fixed) > kTolerance * flow_max_(other)) {
      const double s_other = std::max(flow_max_(other) - fixed, 0.0) / free;
      for (int j = 0; j < 4; ++j)
        if (area(first, j, qdot_L(j)) * std::abs(qdot_L(j)) == 0.0 && area(other, j, qdot_L(j)) * std::abs(qdot_L(j)) > 0.0)
          s.scale(j) = s_other;
    }
  }
  // Power of the flow-shared motion; positive-work coordinates share what p_max allows.
  double positive = 0.0, negative = 0.0;
  for (int j = 0; j < 4; ++j) {
    const double p = u(j) * qdot_L(j) * s.scale(j);
    (p > 0.0 ? positive : negative) += p;
  }
  if (positive + negative > power_max_ * (1.0 + kTolerance)) {
    s.power_limited = true;
    const double s_power = (power_max_ - negative) / positive;  // in (0, 1): negative ≤ 0 < p_max
    for (int j = 0; j < 4; ++j)
      if (u(j) * qdot_L(j) * s.scale(j) > 0.0) s.scale(j) *= s_power;
  }
  const Eigen::Vector4d realised = s.scale.cwiseProduct(qdot_L);
  s.flow = flows(realised);
  s.power = u.dot(realised);
  return s;
}

}  // namespace excaplan
