#pragma once
/// @file height_profile.hpp
/// @brief The sampled height profile the simulator cuts (docs/design.md, Plant): heights on a
///        uniform grid with linear interpolation, lowered by the tip path, and its polynomial fit.

#include "excaplan/common.hpp"
#include "excaplan/env/polynomial.hpp"

#include <cmath>
#include <limits>

namespace excaplan {

/// @brief The terrain surface as heights on a uniform grid with linear interpolation, for the
///        plant simulator: the surface is lowered by each cut, z_surf ← min(z_surf, tip path)
///        (docs/design.md, Plant), and the removed area measured.
///
/// Outside [x_start, x_end] the profile continues at the height of the nearest end node (zero
/// slope). Heights are in the cabin frame's z, x in its x.
class HeightProfile {
 public:
  /// @brief Samples `surface` at the nodes x_start + i·dx, i = 0..N, where N is the smallest
  ///        cell count with dx = (x_end − x_start)/N ≤ max_spacing (so x_end is a node).
  /// @throws excaplan::invalid_argument unless x_start < x_end and max_spacing > 0, all finite.
  HeightProfile(const Polynomial& surface, double x_start, double x_end, double max_spacing);

  /// @brief A profile from node heights h_0 … h_N at x_start + i·spacing.
  /// @throws excaplan::invalid_argument unless ≥ 2 finite heights, finite x_start and a finite
  ///         positive spacing.
  HeightProfile(double x_start, double spacing, Eigen::VectorXd heights);

  /// @brief The first node.
  double x_start() const noexcept { return x_start_; }
  /// @brief The last node.
  double x_end() const noexcept { return x_at(h_.size() - 1); }
  /// @brief The grid spacing dx.
  double spacing() const noexcept { return dx_; }
  /// @brief The number of nodes N + 1.
  Eigen::Index size() const noexcept { return h_.size(); }
  /// @brief The position of node i.
  double x_at(Eigen::Index i) const noexcept { return x_start_ + double(i) * dx_; }
  /// @brief The node heights.
  const Eigen::VectorXd& heights() const noexcept { return h_; }

  /// @brief z_surf(x) by linear interpolation; constant beyond the ends.
  template <typename Scalar>
  Scalar height(const Scalar& x) const noexcept {
    const double xv = detail::value_of(x);
    const Eigen::Index last = h_.size() - 1;
    if (std::isnan(xv)) return detail::constant_like(x, std::numeric_limits<double>::quiet_NaN());
    if (xv <= x_start_) return detail::constant_like(x, h_(0));
    if (xv >= x_end()) return detail::constant_like(x, h_(last));
    const Eigen::Index i = cell_of(xv);
    const double slope = (h_(i + 1) - h_(i)) / dx_;
    return Scalar(h_(i)) + (x - Scalar(x_at(i))) * Scalar(slope);
  }

  /// @brief dz_surf/dx: the slope of the cell containing x (the right cell at a node), zero
  ///        beyond the ends. A constant for AutoDiffScalar (the profile is piecewise linear).
  template <typename Scalar>
  Scalar slope(const Scalar& x) const noexcept {
    const double xv = detail::value_of(x);
    if (std::isnan(xv)) return detail::constant_like(x, std::numeric_limits<double>::quiet_NaN());
    if (xv < x_start_ || xv > x_end()) return detail::constant_like(x, 0.0);
    const Eigen::Index i = cell_of(xv);
    return detail::constant_like(x, (h_(i + 1) - h_(i)) / dx_);
  }

  /// @brief Applies a cut: every node under the piecewise-linear tip path, columns [x, z], is
  ///        lowered to the path, z_surf ← min(z_surf, path) (docs/design.md, Plant). The path may
  ///        run in either direction and turn back; nodes outside its x-span are untouched; a
  ///        vertical segment lowers a node it passes through to the segment's lowest point.
  ///        Resolution is the grid: features narrower than dx are sampled at the nodes only, so a
  ///        vertical trench wall becomes a one-cell slope. Columns with a non-finite entry break
  ///        the path (their segments are skipped).
  /// @return the removed area ∫ (z_before − z_after) dx over the profile, m² (multiply by
  ///         the bucket width for a volume).
  double cut(const Eigen::Ref<const Eigen::Matrix2Xd>& path) noexcept;

  /// @brief Raises the nodes with x in [min(x0, x1), max(x0, x1)] by one common height so that
  ///        the profile's integral over its grid grows by exactly `area` (m², ≥ 0): soil put
  ///        back, e.g. what spills from a full bucket. A window that holds no node takes the
  ///        node nearest its centre; a window beyond the grid is moved onto its end nodes.
  ///        Non-finite or negative areas and non-finite bounds deposit nothing.
  /// @return the area deposited, m² (`area` or 0).
  double deposit(double x0, double x1, double area) noexcept;

  /// @brief The exact integral ∫_{x0}^{x1} z(x) dx of the interpolated profile (including the
  ///        constant continuation beyond the ends); negative if x1 < x0.
  double integral(double x0, double x1) const noexcept;

  /// @brief The signed area ∫_{x0}^{x1} (this(x) − other(x)) dx, m², exact for the two
  ///        piecewise-linear profiles (grids may differ). `before.volume_between(after, a, b)`
  ///        is the area removed by a cut; multiply by the bucket width for the volume.
  double volume_between(const HeightProfile& other, double x0, double x1) const noexcept {
    return integral(x0, x1) - other.integral(x0, x1);
  }

  /// @brief Least-squares polynomial fit of the profile over its whole grid.
  PolynomialFit to_polynomial_fit(int degree) const {
    return to_polynomial_fit(degree, x_start_, x_end());
  }

  /// @brief Least-squares polynomial fit of degree `degree` of the profile over
  ///        [x_min, x_max] (at the nodes inside and both ends), so the global planner, which
  ///        takes polynomials (eq. (5)), can re-plan on a cut surface. The fit is computed in
  ///        x scaled to [−1, 1] by Householder QR and expanded to monomials in x. Its error is
  ///        reported, not bounded: a sharp cut needs a high degree; use
  ///        PolynomialFit::lowered() for a fit at most 1 cm above the profile.
  /// @throws excaplan::invalid_argument for degree < 0 or > 20, a range not inside the grid,
  ///         or fewer than degree + 1 points in range.
  PolynomialFit to_polynomial_fit(int degree, double x_min, double x_max) const;

 private:
  // The cell i (nodes i, i+1) containing x ∈ [x_start, x_end], the right one at a node.
  Eigen::Index cell_of(double x) const noexcept {
    const double f = std::floor((x - x_start_) / dx_);
    const Eigen::Index last_cell = h_.size() - 2;
    if (!(f > 0.0)) return 0;
    if (f >= double(last_cell)) return last_cell;
    return Eigen::Index(f);
  }

  double x_start_ = 0.0;
  double dx_ = 1.0;
  Eigen::VectorXd h_;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/env/height_profile.hxx"
#endif
