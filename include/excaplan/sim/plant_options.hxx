#pragma once
/// @file plant_options.hxx
/// @brief Definitions of plant_options.hpp (included by it in header-only mode; compiled by
///        src/sim/plant_options.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/plant_options.hpp"

#include <cmath>

namespace excaplan {

EXCAPLAN_INLINE Eigen::Vector4d ExternalDisturbance::evaluate(double t, const Eigen::Vector4d& q,
                                                              const Eigen::Vector4d& qdot) const noexcept {
  Eigen::Vector4d d = constant;
  if (sine_amplitude.any()) {
    for (int j = 0; j < 4; ++j) d(j) += sine_amplitude(j) * std::sin(2.0 * M_PI * t / sine_period + sine_phase(j));
  }
  if (t >= step_time && t - step_time < step_duration) d += step_value;
  if (callback) d += callback(t, q, qdot);
  return d;
}

}  // namespace excaplan
