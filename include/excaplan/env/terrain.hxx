#pragma once
/// @file terrain.hxx
/// @brief Definitions of terrain.hpp (included by it in header-only mode; compiled by
///        src/env/terrain.cpp into excaplan::compiled otherwise).
#include "excaplan/env/terrain.hpp"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

namespace excaplan {

EXCAPLAN_INLINE Terrain::Terrain(TerrainCurve surface_curve, TerrainCurve target_curve, double region_min,
                                 double region_max)
    : surface(std::move(surface_curve)),
      target(std::move(target_curve)),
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
  surface.validate("surface polynomial");
  target.validate("target polynomial");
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
  constexpr int kSamples = 200;
  double best_x = x_min, best = 0.0;
  bool first = true;
  auto keep = [&](double x, double g) {
    if (first || g < best || std::isnan(g)) {
      best = g;
      best_x = x;
      first = false;
    }
  };
  if (surface.is_polynomial() && target.is_polynomial()) {
    // The exact critical points of the polynomial gap.
    const Polynomial gap = surface.polynomial() - target.polynomial();
    auto consider = [&](double x) { keep(x, gap.value(x)); };
    consider(x_min);
    for (int i = 0; i <= kSamples; ++i) consider(x_min + (x_max - x_min) * double(i) / double(kSamples));
    consider(x_max);
    for (double x : gap.derivative_polynomial().root_candidates(x_min, x_max)) consider(x);
    return {best_x, best};
  }
  auto consider = [&](double x) { keep(x, surface.value(x) - target.value(x)); };
  auto slope = [&](double x) { return surface.derivative(x) - target.derivative(x); };
  // Tries the roots inside [l, r] of the quadratic through g' at l, the midpoint and r: the
  // critical points of the gap where it is a cubic.
  auto critical_points = [&](double l, double r) {
    const double h = r - l;
    if (!(h > 0.0)) return;
    const double f0 = slope(l), fm = slope(l + 0.5 * h), f1 = slope(r);
    const double c0 = f0, c1 = -3.0 * f0 + 4.0 * fm - f1, c2 = 2.0 * f0 - 4.0 * fm + 2.0 * f1;
    auto at = [&](double t) {
      if (t > 0.0 && t < 1.0) consider(l + t * h);
    };
    const double scale = std::abs(c0) + std::abs(c1) + std::abs(c2);
    if (!(scale > 0.0)) return;
    if (std::abs(c2) <= 1e-12 * scale) {
      if (c1 != 0.0) at(-c0 / c1);
      return;
    }
    const double disc = c1 * c1 - 4.0 * c2 * c0;
    if (disc < 0.0) return;
    const double q = -0.5 * (c1 + std::copysign(std::sqrt(disc), c1));  // stable roots
    at(q / c2);
    if (q != 0.0) at(c0 / q);
  };
  consider(x_min);
  for (int i = 0; i <= kSamples; ++i) consider(x_min + (x_max - x_min) * double(i) / double(kSamples));
  consider(x_max);
  // Breaks: the ends and every knot inside; the gap is smooth between them.
  std::vector<double> breaks{x_min, x_max};
  int degree = 0;
  for (const TerrainCurve* c : {&surface, &target}) {
    if (c->is_polynomial()) {
      degree = std::max(degree, c->polynomial().degree());
      continue;
    }
    const Eigen::VectorXd& k = c->height_field().knots();
    for (Eigen::Index i = 0; i < k.size(); ++i)
      if (k(i) > x_min && k(i) < x_max) breaks.push_back(k(i));
  }
  std::sort(breaks.begin(), breaks.end());
  breaks.erase(std::unique(breaks.begin(), breaks.end()), breaks.end());
  // A polynomial of degree > 3 makes the gap more than cubic between knots: split each
  // interval so that the quadratic fit of g' stays accurate (at least 8 n pieces in all).
  const int intervals = int(breaks.size()) - 1;
  const int pieces = degree <= 3 ? 1 : std::max(4, (8 * degree + intervals - 1) / intervals);
  for (int j = 0; j < intervals; ++j) {
    const double a = breaks[std::size_t(j)], b = breaks[std::size_t(j) + 1];
    consider(a);
    for (int p = 0; p < pieces; ++p)
      critical_points(a + (b - a) * double(p) / double(pieces),
                      p + 1 == pieces ? b : a + (b - a) * double(p + 1) / double(pieces));
  }
  return {best_x, best};
}

}  // namespace excaplan
