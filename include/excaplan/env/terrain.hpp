#pragma once
/// @file terrain.hpp
/// @brief The checked terrain of the global planner (docs/design.md, eq. (5)): surface and target
///        curves (polynomials or height fields) over the region of interest. Includes
///        terrain_curve.hpp (TerrainCurve, Polynomial, PolynomialFit, HeightField) and
///        height_profile.hpp (the sampled profile the simulator cuts).

#include "excaplan/common.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/polynomial.hpp"
#include "excaplan/env/terrain_curve.hpp"

#include <utility>

namespace excaplan {

/// @brief The terrain of one dig (docs/design.md, eq. (5)): surface and target curves over the
///        region of interest [x_min, x_max], in the cabin frame's [x, z]. Each curve is a
///        polynomial (eq. (5)) or a height field (a sampled profile).
///
/// Invariants (checked by the constructors and `check()`): x_min < x_max, both finite, and
/// z_target(x) ≤ z_surf(x) + 1e-9 m on [x_min, x_max]. The members are public so a loader
/// can fill them; call `check()` after changing them.
struct Terrain {
  /// Tolerance of the z_target ≤ z_surf check, m (absorbs rounding when target = surface).
  static constexpr double kTolerance = 1e-9;

  TerrainCurve surface;  ///< z_surf(x)
  TerrainCurve target;   ///< z_target(x)
  double x_min = 0.0;  ///< start of the region of interest, m
  double x_max = 1.0;  ///< end of the region of interest, m

  /// @brief A placeholder (z_surf = z_target = 0 on [0, 1]) that passes check().
  Terrain() = default;

  /// @brief A checked terrain (Polynomial and HeightField convert to TerrainCurve).
  /// @throws excaplan::invalid_argument, see check().
  Terrain(TerrainCurve surface_curve, TerrainCurve target_curve, double region_min, double region_max);

  /// @brief A checked terrain from coefficient vectors a_0 … a_n (eq. (5)).
  /// @throws excaplan::invalid_argument naming "surface polynomial" or "target polynomial"
  ///         for an empty or non-finite coefficient vector, and see check().
  Terrain(const Eigen::VectorXd& surface_coefficients, const Eigen::VectorXd& target_coefficients,
          double region_min, double region_max);

  /// @brief Verifies the invariants.
  /// @throws excaplan::invalid_argument with "x_min and x_max must be finite",
  ///         "x_min must be below x_max", or "target above the surface at x = …" (the point of
  ///         the largest violation). The gap z_surf − z_target is checked on 200 uniform
  ///         samples, at both ends and at every critical point of the gap, so a violation
  ///         between samples is still found: for two polynomials the roots of the gap's
  ///         derivative; with a height field every knot of either curve and, between them,
  ///         the critical points of the gap on short sub-intervals (exact when the gap is
  ///         piecewise cubic: two height fields, or a height field and a polynomial of degree
  ///         ≤ 3).
  void check() const;

  /// @brief The minimum over [x_min, x_max] of z_surf − z_target and where it occurs
  ///        (samples, ends and critical points as in check()).
  std::pair<double, double> smallest_gap() const;

  /// @brief z_surf(x).
  template <typename Scalar>
  Scalar surface_height(const Scalar& x) const noexcept {
    return surface.value(x);
  }
  /// @brief z_target(x).
  template <typename Scalar>
  Scalar target_height(const Scalar& x) const noexcept {
    return target.value(x);
  }
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/env/terrain.hxx"
#endif
