#pragma once
/// @file height_profile.hxx
/// @brief Definitions of height_profile.hpp (included by it in header-only mode; compiled by
///        src/env/height_profile.cpp into excaplan::compiled otherwise).
#include "excaplan/env/height_profile.hpp"
#include "excaplan/detail/cholesky.hpp"


#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

namespace excaplan {

EXCAPLAN_INLINE HeightProfile::HeightProfile(const Polynomial& surface, double x_start, double x_end,
                                             double max_spacing) {
  if (!std::isfinite(x_start) || !std::isfinite(x_end) || !(x_start < x_end))
    detail::raise("HeightProfile: x_start must be below x_end, both finite");
  if (!std::isfinite(max_spacing) || !(max_spacing > 0.0))
    detail::raise("HeightProfile: the spacing must be finite and positive");
  const double cells = std::ceil((x_end - x_start) / max_spacing - 1e-9);
  if (!(cells < 1e8)) detail::raise("HeightProfile: more than 1e8 cells requested");
  const Eigen::Index n = std::max<Eigen::Index>(1, Eigen::Index(cells));
  x_start_ = x_start;
  dx_ = (x_end - x_start) / double(n);
  h_.resize(n + 1);
  for (Eigen::Index i = 0; i <= n; ++i) h_(i) = surface.value(x_at(i));
}

EXCAPLAN_INLINE HeightProfile::HeightProfile(double x_start, double spacing, Eigen::VectorXd heights)
    : h_(std::move(heights)) {
  if (!std::isfinite(x_start)) detail::raise("HeightProfile: x_start must be finite");
  if (!std::isfinite(spacing) || !(spacing > 0.0))
    detail::raise("HeightProfile: the spacing must be finite and positive");
  if (h_.size() < 2) detail::raise("HeightProfile: at least two heights are needed");
  if (!detail::all_finite(h_)) detail::raise("HeightProfile: a height is not finite");
  x_start_ = x_start;
  dx_ = spacing;
}

EXCAPLAN_INLINE double HeightProfile::cut(const Eigen::Ref<const Eigen::Matrix2Xd>& path) noexcept {
  const Eigen::Index last = h_.size() - 1;
  double removed = 0.0;
  auto lower = [&](Eigen::Index i, double z) {
    if (z < h_(i)) {
      const double w = (i == 0 || i == last) ? 0.5 : 1.0;  // trapezoid weights
      removed += w * dx_ * (h_(i) - z);
      h_(i) = z;
    }
  };
  auto finite = [&](Eigen::Index k) {
    return std::isfinite(path(0, k)) && std::isfinite(path(1, k));
  };
  const double eps = 1e-9 * dx_;  // nodes within rounding of a segment end belong to it
  auto segment = [&](Eigen::Index ka, Eigen::Index kb) {
    if (!finite(ka) || !finite(kb)) return;
    const double xa = path(0, ka), za = path(1, ka), xb = path(0, kb), zb = path(1, kb);
    const double lo = std::min(xa, xb), hi = std::max(xa, xb);
    const double first = std::ceil((lo - x_start_ - eps) / dx_);
    const double final_node = std::floor((hi - x_start_ + eps) / dx_);
    if (final_node < 0.0 || first > double(last)) return;
    const Eigen::Index i0 = std::max<Eigen::Index>(0, Eigen::Index(first));
    const Eigen::Index i1 = std::min<Eigen::Index>(last, Eigen::Index(final_node));
    const bool vertical = hi - lo <= eps;
    for (Eigen::Index i = i0; i <= i1; ++i) {
      if (vertical) {
        lower(i, std::min(za, zb));
      } else {
        const double a = std::clamp((x_at(i) - xa) / (xb - xa), 0.0, 1.0);
        lower(i, za + a * (zb - za));
      }
    }
  };
  if (path.cols() == 1) segment(0, 0);
  for (Eigen::Index k = 1; k < path.cols(); ++k) segment(k - 1, k);
  return removed;
}

EXCAPLAN_INLINE double HeightProfile::deposit(double x0, double x1, double area) noexcept {
  if (!std::isfinite(x0) || !std::isfinite(x1) || !std::isfinite(area) || !(area > 0.0)) return 0.0;
  const Eigen::Index last = h_.size() - 1;
  const double eps = 1e-9 * dx_;
  const double lo = std::min(x0, x1), hi = std::max(x0, x1);
  auto node = [&](double f) { return Eigen::Index(std::clamp(f, 0.0, double(last))); };
  Eigen::Index i0 = node(std::ceil((lo - x_start_ - eps) / dx_));
  Eigen::Index i1 = node(std::floor((hi - x_start_ + eps) / dx_));
  if (i0 > i1) i0 = i1 = node(std::round((0.5 * (lo + hi) - x_start_) / dx_));
  // The integral is the trapezoid sum (end nodes weigh dx/2), as in cut().
  double weight = 0.0;
  for (Eigen::Index i = i0; i <= i1; ++i) weight += (i == 0 || i == last) ? 0.5 : 1.0;
  const double rise = area / (weight * dx_);
  for (Eigen::Index i = i0; i <= i1; ++i) h_(i) += rise;
  return area;
}

EXCAPLAN_INLINE double HeightProfile::integral(double x0, double x1) const noexcept {
  if (std::isnan(x0) || std::isnan(x1)) return std::numeric_limits<double>::quiet_NaN();
  if (x1 < x0) return -integral(x1, x0);
  const Eigen::Index last = h_.size() - 1;
  const double xs = x_start_, xe = x_end();
  double sum = 0.0;
  if (x0 < xs) sum += h_(0) * (std::min(x1, xs) - x0);
  if (x1 > xe) sum += h_(last) * (x1 - std::max(x0, xe));
  const double a = std::max(x0, xs), b = std::min(x1, xe);
  if (a < b) {
    const Eigen::Index i0 = cell_of(a), i1 = cell_of(b);
    for (Eigen::Index i = i0; i <= i1; ++i) {
      const double l = std::max(a, x_at(i)), r = std::min(b, x_at(i + 1));
      if (r > l) sum += 0.5 * (r - l) * (height(l) + height(r));
    }
  }
  return sum;
}

EXCAPLAN_INLINE PolynomialFit HeightProfile::to_polynomial_fit(int degree, double x_min, double x_max) const {
  if (degree < 0 || degree > 20)
    detail::raise("HeightProfile::to_polynomial_fit: degree must lie in [0, 20]");
  const double tol = 1e-9 * dx_;
  if (!std::isfinite(x_min) || !std::isfinite(x_max) || !(x_min < x_max) ||
      x_min < x_start_ - tol || x_max > x_end() + tol)
    detail::raise("HeightProfile::to_polynomial_fit: [x_min, x_max] must be a range inside "
                  "the profile's grid");
  std::vector<double> xs;
  xs.push_back(x_min);
  for (Eigen::Index i = 0; i < h_.size(); ++i) {
    const double x = x_at(i);
    if (x > x_min + tol && x < x_max - tol) xs.push_back(x);
  }
  xs.push_back(x_max);
  const Eigen::Index m = Eigen::Index(xs.size());
  if (m < degree + 1)
    detail::raise("HeightProfile::to_polynomial_fit: fewer points in range than coefficients");
  const double c = 0.5 * (x_min + x_max), hw = 0.5 * (x_max - x_min);
  Eigen::MatrixXd V(m, degree + 1);
  Eigen::VectorXd y(m);
  for (Eigen::Index r = 0; r < m; ++r) {
    const double u = (xs[size_t(r)] - c) / hw;
    double p = 1.0;
    for (int j = 0; j <= degree; ++j, p *= u) V(r, j) = p;
    y(r) = height(xs[size_t(r)]);
  }
  Eigen::VectorXd cu;
  if (!detail::least_squares(V, y, cu))
    detail::raise("HeightProfile::to_polynomial_fit: the points do not determine a polynomial of that degree");
  // Expand Σ cu_j ((x − c)/hw)^j in monomials of x (Horner on polynomials).
  Eigen::VectorXd a = Eigen::VectorXd::Zero(degree + 1);
  a(0) = cu(degree);
  for (int j = degree - 1; j >= 0; --j) {
    Eigen::VectorXd next = Eigen::VectorXd::Zero(degree + 1);
    for (int k = 0; k < degree; ++k) {
      next(k) += -c / hw * a(k);
      next(k + 1) += a(k) / hw;
    }
    next(0) += cu(j);
    a = next;
  }
  PolynomialFit fit{Polynomial(a), x_min, x_max, 0.0, 0.0, 0.0};
  double ss = 0.0;
  auto measure = [&](double x) {
    const double e = fit.polynomial.value(x) - height(x);
    fit.max_above = std::max(fit.max_above, e);
    fit.max_below = std::max(fit.max_below, -e);
    return e;
  };
  for (Eigen::Index r = 0; r < m; ++r) {
    const double e = measure(xs[size_t(r)]);
    ss += e * e;
    if (r + 1 < m) measure(0.5 * (xs[size_t(r)] + xs[size_t(r + 1)]));
  }
  fit.rms = std::sqrt(ss / double(m));
  return fit;
}

}  // namespace excaplan
