#pragma once
/// @file height_field.hxx
/// @brief Definitions of height_field.hpp (included by it in header-only mode; compiled by
///        src/env/height_field.cpp into excaplan::compiled otherwise).
#include "excaplan/env/height_field.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

namespace excaplan {

namespace detail {

EXCAPLAN_INLINE Eigen::VectorXd uniform_knots(double x0, double x1, double spacing, const std::string& who) {
  if (!std::isfinite(x0) || !std::isfinite(x1) || !(x0 < x1))
    raise(who + ": x0 must be below x1, both finite");
  if (!std::isfinite(spacing) || !(spacing > 0.0)) raise(who + ": the spacing must be finite and positive");
  const double cells = std::ceil((x1 - x0) / spacing - 1e-9);
  if (!(cells <= 1e7)) raise(who + ": more than 1e7 cells requested");
  const Eigen::Index n = std::max<Eigen::Index>(1, Eigen::Index(cells));
  Eigen::VectorXd x(n + 1);
  const double dx = (x1 - x0) / double(n);
  for (Eigen::Index i = 0; i < n; ++i) x(i) = x0 + double(i) * dx;
  x(n) = x1;
  return x;
}

// The Fritsch–Carlson end slope (three-point, shape-preserving), as in PCHIP.
EXCAPLAN_INLINE double pchip_end_slope(double h0, double h1, double del0, double del1) {
  double d = ((2.0 * h0 + h1) * del0 - h0 * del1) / (h0 + h1);
  if (std::signbit(d) != std::signbit(del0) || del0 == 0.0) {
    d = 0.0;
  } else if (std::signbit(del0) != std::signbit(del1) && std::abs(d) > 3.0 * std::abs(del0)) {
    d = 3.0 * del0;
  }
  return d;
}

}  // namespace detail

EXCAPLAN_INLINE HeightField::HeightField() : x_(2), z_(Eigen::VectorXd::Zero(2)) {
  x_ << 0.0, 1.0;
  build("height field");
}

EXCAPLAN_INLINE HeightField::HeightField(Eigen::VectorXd x, Eigen::VectorXd z, const std::string& name)
    : x_(std::move(x)), z_(std::move(z)) {
  build(name);
}

EXCAPLAN_INLINE HeightField::HeightField(double x_start, double spacing, const Eigen::VectorXd& heights,
                                         const std::string& name)
    : z_(heights) {
  if (!std::isfinite(x_start)) detail::raise(name + ": x_start must be finite");
  if (!std::isfinite(spacing) || !(spacing > 0.0)) detail::raise(name + ": the spacing must be finite and positive");
  x_.resize(z_.size());
  for (Eigen::Index i = 0; i < x_.size(); ++i) x_(i) = x_start + double(i) * spacing;
  build(name);
}

EXCAPLAN_INLINE HeightField HeightField::from_points(const std::vector<std::array<double, 2>>& points,
                                                     const std::string& name) {
  Eigen::VectorXd x(Eigen::Index(points.size())), z(Eigen::Index(points.size()));
  for (std::size_t i = 0; i < points.size(); ++i) {
    x(Eigen::Index(i)) = points[i][0];
    z(Eigen::Index(i)) = points[i][1];
  }
  return HeightField(std::move(x), std::move(z), name);
}

EXCAPLAN_INLINE HeightField HeightField::resample(const HeightProfile& profile, double x0, double x1,
                                                  double spacing) {
  Eigen::VectorXd x = detail::uniform_knots(x0, x1, spacing, "HeightField::resample");
  Eigen::VectorXd z(x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) z(i) = profile.height(x(i));
  return HeightField(std::move(x), std::move(z), "HeightField::resample");
}

EXCAPLAN_INLINE HeightField HeightField::sample(const Polynomial& p, double x0, double x1, double spacing) {
  Eigen::VectorXd x = detail::uniform_knots(x0, x1, spacing, "HeightField::sample");
  Eigen::VectorXd z(x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) z(i) = p.value(x(i));
  return HeightField(std::move(x), std::move(z), "HeightField::sample");
}

EXCAPLAN_INLINE void HeightField::build(const std::string& name) {
  const Eigen::Index m = x_.size();
  if (m != z_.size())
    detail::raise(name + ": " + std::to_string(m) + " knots but " + std::to_string(z_.size()) + " heights");
  if (m < 2) detail::raise(name + ": at least two points are needed (got " + std::to_string(m) + ")");
  for (Eigen::Index i = 0; i < m; ++i) {
    if (!std::isfinite(x_(i)) || !std::isfinite(z_(i)))
      detail::raise(name + ": point " + std::to_string(i) + " is not finite (x = " + detail::format_number(x_(i)) +
                    ", z = " + detail::format_number(z_(i)) + ")");
    if (i > 0 && !(x_(i) > x_(i - 1)))
      detail::raise(name + ": x must increase (x[" + std::to_string(i) + "] = " + detail::format_number(x_(i)) +
                    " after " + detail::format_number(x_(i - 1)) + ")");
  }
  const Eigen::Index n = m - 1;  // cells
  Eigen::VectorXd h(n), del(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    h(i) = x_(i + 1) - x_(i);
    del(i) = (z_(i + 1) - z_(i)) / h(i);
  }
  d_.resize(m);
  if (n == 1) {
    d_.setConstant(del(0));
  } else {
    // Interior: the weighted harmonic mean of the neighbouring secants, zero at an extremum,
    // which keeps each cell monotone where the data are (Fritsch–Carlson).
    for (Eigen::Index i = 1; i < n; ++i) {
      if (del(i - 1) == 0.0 || del(i) == 0.0 || std::signbit(del(i - 1)) != std::signbit(del(i))) {
        d_(i) = 0.0;
      } else {
        const double w1 = 2.0 * h(i) + h(i - 1), w2 = h(i) + 2.0 * h(i - 1);
        d_(i) = (w1 + w2) / (w1 / del(i - 1) + w2 / del(i));
      }
    }
    d_(0) = detail::pchip_end_slope(h(0), h(1), del(0), del(1));
    d_(n) = detail::pchip_end_slope(h(n - 1), h(n - 2), del(n - 1), del(n - 2));
  }
  c2_.resize(n);
  c3_.resize(n);
  cumulative_.resize(m);
  cumulative_(0) = 0.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    c2_(i) = (3.0 * del(i) - 2.0 * d_(i) - d_(i + 1)) / h(i);
    c3_(i) = (d_(i) + d_(i + 1) - 2.0 * del(i)) / (h(i) * h(i));
    // ∫ over a Hermite cell: h (z_i + z_{i+1})/2 + h² (d_i − d_{i+1})/12.
    cumulative_(i + 1) = cumulative_(i) + 0.5 * h(i) * (z_(i) + z_(i + 1)) + h(i) * h(i) * (d_(i) - d_(i + 1)) / 12.0;
  }
  const double dx = (x_(n) - x_(0)) / double(n);
  uniform_ = true;
  for (Eigen::Index i = 1; i < n && uniform_; ++i)
    uniform_ = std::abs(x_(i) - (x_(0) + double(i) * dx)) <= 1e-9 * dx;
  inverse_spacing_ = 1.0 / dx;
}

}  // namespace excaplan
