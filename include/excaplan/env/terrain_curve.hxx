#pragma once
/// @file terrain_curve.hxx
/// @brief Definitions of terrain_curve.hpp (included by it in header-only mode; compiled by
///        src/env/terrain_curve.cpp into excaplan::compiled otherwise).
#include "excaplan/env/terrain_curve.hpp"

#include <string>
#include <utility>

namespace excaplan {

EXCAPLAN_INLINE const Polynomial& TerrainCurve::polynomial() const {
  const Polynomial* p = std::get_if<Polynomial>(&curve_);
  if (p == nullptr) detail::raise("TerrainCurve::polynomial: the curve is a height field");
  return *p;
}

EXCAPLAN_INLINE const HeightField& TerrainCurve::height_field() const {
  const HeightField* h = std::get_if<HeightField>(&curve_);
  if (h == nullptr) detail::raise("TerrainCurve::height_field: the curve is a polynomial");
  return *h;
}

EXCAPLAN_INLINE Eigen::Matrix2Xd TerrainCurve::sample(double x0, double x1, double max_spacing) const {
  const Eigen::VectorXd x = detail::uniform_knots(x0, x1, max_spacing, "TerrainCurve::sample");
  Eigen::Matrix2Xd out(2, x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) out.col(i) << x(i), value(x(i));
  return out;
}

EXCAPLAN_INLINE HeightField TerrainCurve::to_height_field(double x0, double x1, double spacing) const {
  if (const Polynomial* p = std::get_if<Polynomial>(&curve_)) return HeightField::sample(*p, x0, x1, spacing);
  Eigen::VectorXd x = detail::uniform_knots(x0, x1, spacing, "TerrainCurve::to_height_field");
  Eigen::VectorXd z(x.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) z(i) = value(x(i));
  return HeightField(std::move(x), std::move(z), "TerrainCurve::to_height_field");
}

EXCAPLAN_INLINE HeightProfile TerrainCurve::to_profile(double x_start, double x_end, double max_spacing) const {
  if (const Polynomial* p = std::get_if<Polynomial>(&curve_)) return HeightProfile(*p, x_start, x_end, max_spacing);
  // The polynomial constructor's grid, then this curve's heights on it.
  const HeightProfile grid(Polynomial(), x_start, x_end, max_spacing);
  Eigen::VectorXd h(grid.size());
  for (Eigen::Index i = 0; i < h.size(); ++i) h(i) = value(grid.x_at(i));
  return HeightProfile(grid.x_start(), grid.spacing(), std::move(h));
}

EXCAPLAN_INLINE void TerrainCurve::validate(const std::string& name) const {
  if (const Polynomial* p = std::get_if<Polynomial>(&curve_)) detail::validate_coefficients(p->coefficients(), name);
}

}  // namespace excaplan
