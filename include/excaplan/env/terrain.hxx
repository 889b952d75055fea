#pragma once
/// @file terrain.hxx
/// @brief Definitions of terrain.hpp (included by it in header-only mode; compiled by
///        src/env/terrain.cpp into excaplan::compiled otherwise).
#include "excaplan/env/terrain.hpp"

#include <cmath>
#include <utility>

namespace excaplan {

EXCAPLAN_INLINE Terrain::Terrain(Polynomial surface_polynomial, Polynomial target_polynomial, double region_min,
                                 double region_max)
    : surface(std::move(surface_polynomial)),
      target(std::move(target_polynomial)),
      x_min(region_min),
      x_max(region_max) {
  check();
}

EXCAPLAN_INLINE Terrain::Terrain(const Eigen::VectorXd& surface_coefficients,
                                 const Eigen::VectorXd& target_coefficients, double region_min,
                                 double region_max)
    : Terrain(Polynomial(surface_coefficients, "surface polynomial"),
              Polynomial(target_coefficients, "target polynomial"), region_min, region_max) {}

EXCAPLAN_INLINE void Terrain::check() const {
  detail::validate_coefficients(surface.coefficients(), "surface polynomial");
  detail::validate_coefficients(target.coefficients(), "target polynomial");
  if (!std::isfinite(x_min) || !std::isfinite(x_max))
    detail::raise("terrain: x_min and x_max must be finite");
  if (!(x_min < x_max))
    detail::raise("terrain: x_min must be below x_max (x_min = " +
                  detail::format_number(x_min) + ", x_max = " + detail::format_number(x_max) +
                  ")");
  const auto [x, gap] = smallest_gap();
  if (!(gap >= -kTolerance))
    detail::raise("terrain: target above the surface at x = " + detail::format_number(x) +
                  " (z_target - z_surf = " + detail::format_number(-gap) + " m)");
}

EXCAPLAN_INLINE std::pair<double, double> Terrain::smallest_gap() const {
  const Polynomial gap = surface - target;
  double best_x = x_min, best = gap.value(x_min);
  auto consider = [&](double x) {
    const double g = gap.value(x);
    if (g < best || std::isnan(g)) {
      best = g;
      best_x = x;
    }
  };
  constexpr int kSamples = 200;
  for (int i = 0; i <= kSamples; ++i)
    consider(x_min + (x_max - x_min) * double(i) / double(kSamples));
  consider(x_max);
  for (double x : gap.derivative_polynomial().root_candidates(x_min, x_max)) consider(x);
  return {best_x, best};
}

}  // namespace excaplan
