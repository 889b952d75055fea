#pragma once
/// @file height_field.hpp
/// @brief A terrain profile z(x) as a shape-preserving piecewise cubic (PCHIP) through sampled
///        knots, evaluated with its derivatives and exact integral in any scalar type, so the
///        planner can dig a surface no polynomial describes (a trench after its first scoop).

#include "excaplan/common.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/polynomial.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

namespace excaplan {

namespace detail {

/// Knots x0 + i·(x1 − x0)/N, i = 0..N, N ≥ 1 the smallest cell count with spacing ≤ `spacing`
/// (x1 exactly the last). Raises, starting with `who`, unless x0 < x1 and spacing > 0, all
/// finite, and N ≤ 1e7.
Eigen::VectorXd uniform_knots(double x0, double x1, double spacing, const std::string& who);

}  // namespace detail

/// @brief z(x) as the C¹ piecewise cubic Hermite interpolant of knots (x_i, z_i) with
///        Fritsch–Carlson (PCHIP) slopes: monotone data stays monotone and a step, e.g. a
///        trench wall, does not overshoot.
///
/// On [x_0, x_n] it is a cubic per cell; beyond the end knots it continues at the end height
/// with zero slope (as HeightProfile does), so the first derivative may jump at an end knot.
/// The second derivative jumps at interior knots (the interpolant is C¹, not C²).
/// Uniform knots, the common case, are found in O(1); others by binary search.
class HeightField {
 public:
  /// @brief The flat field z = 0 on the knots {0, 1}.
  HeightField();

  /// @brief The interpolant through (x_i, z_i).
  /// @param name starts error messages, e.g. "terrain.surface".
  /// @throws excaplan::invalid_argument unless x and z have the same size ≥ 2, all finite,
  ///         and x strictly increases.
  HeightField(Eigen::VectorXd x, Eigen::VectorXd z, const std::string& name = "height field");

  /// @brief The interpolant through heights h_0 … h_N at x_start + i·spacing.
  /// @throws excaplan::invalid_argument as the vector constructor, or for a non-finite or
  ///         non-positive spacing.
  HeightField(double x_start, double spacing, const Eigen::VectorXd& heights,
              const std::string& name = "height field");

  /// @brief The interpolant through points [x, z]. @throws as the vector constructor.
  static HeightField from_points(const std::vector<std::array<double, 2>>& points,
                                 const std::string& name = "height field");

  /// @brief The interpolant through the heights of `profile` at uniform knots x0 + i·dx,
  ///        i = 0..N, N the smallest cell count with dx = (x1 − x0)/N ≤ spacing.
  ///        With the profile's own grid (x_start, x_end, spacing) the knots are its nodes.
  /// @throws excaplan::invalid_argument unless x0 < x1 and spacing > 0, all finite, and
  ///         N ≤ 1e7.
  static HeightField resample(const HeightProfile& profile, double x0, double x1, double spacing = 0.05);

  /// @brief The interpolant through p(x) at uniform knots as in resample().
  static HeightField sample(const Polynomial& p, double x0, double x1, double spacing = 0.05);

  /// @brief The knots x_0 < … < x_n.
  const Eigen::VectorXd& knots() const noexcept { return x_; }
  /// @brief The heights z_i at the knots.
  const Eigen::VectorXd& heights() const noexcept { return z_; }
  /// @brief The PCHIP slopes dz/dx at the knots.
  const Eigen::VectorXd& slopes() const noexcept { return d_; }
  /// @brief The number of knots n + 1.
  Eigen::Index size() const noexcept { return x_.size(); }
  /// @brief x_0, the first knot.
  double x_front() const noexcept { return x_(0); }
  /// @brief x_n, the last knot.
  double x_back() const noexcept { return x_(x_.size() - 1); }
  /// @brief Whether the knots are uniformly spaced (to 1e-9 of a cell).
  bool uniform() const noexcept { return uniform_; }

  /// @brief The cell i (knots i, i + 1) holding x: the right one at an interior knot, clamped
  ///        to the first or last cell outside [x_0, x_n].
  Eigen::Index cell_of(double x) const noexcept {
    const Eigen::Index last_cell = x_.size() - 2;
    if (uniform_) {
      const double f = std::floor((x - x_(0)) * inverse_spacing_);
      if (!(f > 0.0)) return 0;
      if (f >= double(last_cell)) return last_cell;
      return Eigen::Index(f);
    }
    const double* first = x_.data() + 1;
    const Eigen::Index i = Eigen::Index(std::upper_bound(first, x_.data() + last_cell + 1, x) - first);
    return i;
  }

  /// @brief z(x).
  template <typename Scalar>
  Scalar value(const Scalar& x) const noexcept {
    const double xv = detail::value_of(x);
    if (std::isnan(xv)) return detail::constant_like(x, std::numeric_limits<double>::quiet_NaN());
    if (xv < x_front()) return detail::constant_like(x, z_(0));
    if (xv > x_back()) return detail::constant_like(x, z_(z_.size() - 1));
    const Eigen::Index i = cell_of(xv);
    const Scalar s = x - Scalar(x_(i));
    return ((s * Scalar(c3_(i)) + Scalar(c2_(i))) * s + Scalar(d_(i))) * s + Scalar(z_(i));
  }

  /// @brief dz/dx; zero beyond the end knots.
  template <typename Scalar>
  Scalar derivative(const Scalar& x) const noexcept {
    const double xv = detail::value_of(x);
    if (std::isnan(xv)) return detail::constant_like(x, std::numeric_limits<double>::quiet_NaN());
    if (xv < x_front() || xv > x_back()) return detail::constant_like(x, 0.0);
    const Eigen::Index i = cell_of(xv);
    const Scalar s = x - Scalar(x_(i));
    return (s * Scalar(3.0 * c3_(i)) + Scalar(2.0 * c2_(i))) * s + Scalar(d_(i));
  }

  /// @brief d²z/dx² of the cell holding x (the right cell at a knot); zero beyond the ends.
  template <typename Scalar>
  Scalar second_derivative(const Scalar& x) const noexcept {
    const double xv = detail::value_of(x);
    if (std::isnan(xv)) return detail::constant_like(x, std::numeric_limits<double>::quiet_NaN());
    if (xv < x_front() || xv > x_back()) return detail::constant_like(x, 0.0);
    const Eigen::Index i = cell_of(xv);
    const Scalar s = x - Scalar(x_(i));
    return s * Scalar(6.0 * c3_(i)) + Scalar(2.0 * c2_(i));
  }

  /// @brief The exact integral ∫_a^b z(x) dx (closed form per cell, the constant continuation
  ///        beyond the ends included); negative for b < a.
  template <typename Scalar>
  Scalar integral(const Scalar& a, const Scalar& b) const noexcept {
    const double av = detail::value_of(a), bv = detail::value_of(b);
    if (std::isnan(av) || std::isnan(bv))
      return detail::constant_like(b, std::numeric_limits<double>::quiet_NaN());
    Eigen::Index ia = 0, ib = 0;
    const Scalar la = local_antiderivative(a, ia), lb = local_antiderivative(b, ib);
    // The cumulative parts first, so a short interval in one cell loses no digits to them.
    return Scalar(cumulative_(ib) - cumulative_(ia)) + (lb - la);
  }

 private:
  void build(const std::string& name);

  // G(x) − cumulative_(i) for the antiderivative G with G(x_0) = 0: the piece of ∫_{x_0}^x
  // inside one cell i (index n for the continuation beyond x_n, 0 with a negative part below
  // x_0).
  template <typename Scalar>
  Scalar local_antiderivative(const Scalar& x, Eigen::Index& i) const noexcept {
    const double xv = detail::value_of(x);
    const Eigen::Index n = x_.size() - 1;
    if (xv < x_front()) {
      i = 0;
      return (x - Scalar(x_(0))) * Scalar(z_(0));
    }
    if (xv > x_back()) {
      i = n;
      return (x - Scalar(x_(n))) * Scalar(z_(n));
    }
    i = cell_of(xv);
    const Scalar s = x - Scalar(x_(i));
    return (((s * Scalar(0.25 * c3_(i)) + Scalar(c2_(i) / 3.0)) * s + Scalar(0.5 * d_(i))) * s + Scalar(z_(i))) * s;
  }

  Eigen::VectorXd x_, z_, d_;  // knots, heights, slopes
  Eigen::VectorXd c2_, c3_;    // per cell: z = z_i + d_i s + c2 s² + c3 s³, s = x − x_i
  Eigen::VectorXd cumulative_;  // ∫_{x_0}^{x_i} z dx, i = 0..n
  bool uniform_ = true;
  double inverse_spacing_ = 1.0;  // 1/dx when uniform
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/env/height_field.hxx"
#endif
