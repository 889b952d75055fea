#pragma once
/// @file terrain_curve.hpp
/// @brief One terrain curve z(x), the surface or the target: a Polynomial (eq. (5)) or a
///        HeightField (sampled), with one templated API and no virtual calls.

#include "excaplan/common.hpp"
#include "excaplan/env/height_field.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/polynomial.hpp"

#include <string>
#include <utility>
#include <variant>

namespace excaplan {

/// @brief z(x) as a Polynomial or a HeightField, implicitly constructible from either, so code
///        written for polynomials (`terrain.surface.value(x)`) takes both. Each call branches
///        once on the alternative; a polynomial evaluates exactly as Polynomial does.
class TerrainCurve {
 public:
  /// @brief The zero polynomial.
  TerrainCurve() = default;
  /// @brief A polynomial curve (eq. (5)).
  TerrainCurve(Polynomial p) : curve_(std::move(p)) {}  // NOLINT(google-explicit-constructor)
  /// @brief A sampled curve.
  TerrainCurve(HeightField h) : curve_(std::move(h)) {}  // NOLINT(google-explicit-constructor)

  bool is_polynomial() const noexcept { return std::holds_alternative<Polynomial>(curve_); }
  bool is_height_field() const noexcept { return std::holds_alternative<HeightField>(curve_); }

  /// @brief The polynomial. @throws excaplan::invalid_argument if the curve is a height field.
  const Polynomial& polynomial() const;
  /// @brief The height field. @throws excaplan::invalid_argument if the curve is a polynomial.
  const HeightField& height_field() const;

  /// @brief z(x).
  template <typename Scalar>
  Scalar value(const Scalar& x) const noexcept {
    if (const Polynomial* p = std::get_if<Polynomial>(&curve_)) return p->value(x);
    return std::get_if<HeightField>(&curve_)->value(x);
  }
  /// @brief dz/dx.
  template <typename Scalar>
  Scalar derivative(const Scalar& x) const noexcept {
    if (const Polynomial* p = std::get_if<Polynomial>(&curve_)) return p->derivative(x);
    return std::get_if<HeightField>(&curve_)->derivative(x);
  }
  /// @brief d²z/dx² (for a height field, of the cell holding x).
  template <typename Scalar>
  Scalar second_derivative(const Scalar& x) const noexcept {
    if (const Polynomial* p = std::get_if<Polynomial>(&curve_)) return p->second_derivative(x);
    return std::get_if<HeightField>(&curve_)->second_derivative(x);
  }
  /// @brief The exact integral ∫_a^b z dx; negative for b < a.
  template <typename Scalar>
  Scalar integral(const Scalar& a, const Scalar& b) const noexcept {
    if (const Polynomial* p = std::get_if<Polynomial>(&curve_)) return p->integral(a, b);
    return std::get_if<HeightField>(&curve_)->integral(a, b);
  }

  /// @brief Points [x; z] (one per column) at x0 + i·dx, i = 0..N, N the smallest cell count
  ///        with dx = (x1 − x0)/N ≤ max_spacing: for plots and files.
  /// @throws excaplan::invalid_argument unless x0 < x1 and max_spacing > 0, all finite.
  Eigen::Matrix2Xd sample(double x0, double x1, double max_spacing) const;

  /// @brief The curve as a height field on uniform knots as in HeightField::resample().
  HeightField to_height_field(double x0, double x1, double spacing = 0.05) const;

  /// @brief The piecewise-linear profile the plant cuts, on the grid of
  ///        HeightProfile(Polynomial, x_start, x_end, max_spacing) (that very profile for a
  ///        polynomial).
  HeightProfile to_profile(double x_start, double x_end, double max_spacing) const;

  /// @brief Raises unless the curve is usable: a polynomial with finite coefficients (a
  ///        height field is checked when built). `name` starts the message.
  void validate(const std::string& name) const;

 private:
  std::variant<Polynomial, HeightField> curve_;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/env/terrain_curve.hxx"
#endif
