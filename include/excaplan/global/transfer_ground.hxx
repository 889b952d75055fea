#pragma once
/// @file transfer_ground.hxx
/// @brief Definitions of transfer_ground.hpp (included by it in header-only mode; compiled by
///        src/global/transfer_ground.cpp into excaplan::compiled otherwise).

#include "excaplan/global/transfer_ground.hpp"

#include "excaplan/global/dig_waypoint.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>

namespace excaplan::global {

EXCAPLAN_INLINE Terrain ground_terrain(const HeightField& surface) {
  const Eigen::VectorXd& x = surface.knots();
  Terrain t;
  t.surface = surface;
  t.target = HeightField(x, surface.heights().array() - 1.0, "transfer floor");
  t.x_min = x(0);
  t.x_max = x(x.size() - 1);
  return t;
}

EXCAPLAN_INLINE TransferGround::Height TransferGround::height(double psi, double x) const noexcept {
  Height out;
  const bool inside = x > terrain.x_min && x < terrain.x_max;
  const double xs = std::clamp(x, terrain.x_min, terrain.x_max);
  out.z = terrain.surface.value(xs);
  const double ds = inside ? terrain.surface.derivative(x) : 0.0;
  const double dds = inside ? terrain.surface.second_derivative(x) : 0.0;
  out.d_x = ds;
  out.d_x_x = dds;
  if (trench.size() < 2) return out;
  const double x_hi = trench.front()(0), x_lo = trench.back()(0);
  if (!(x > x_lo && x < x_hi)) return out;
  const double u = std::abs(psi - swing_dig) / trench_half_width;
  if (!(u < 1.0)) return out;
  // Segment with trench[k](0) ≥ x ≥ trench[k + 1](0).
  std::size_t k = 0;
  while (k + 2 < trench.size() && trench[k + 1](0) > x) ++k;
  const Eigen::Vector2d& a = trench[k];
  const Eigen::Vector2d& b = trench[k + 1];
  const double dx = b(0) - a(0);
  const double slope = dx != 0.0 ? (b(1) - a(1)) / dx : 0.0;
  const double z_path = a(1) + slope * (x - a(0));
  const double depth = out.z - z_path, depth_x = ds - slope, depth_xx = dds;
  const double sign = psi >= swing_dig ? 1.0 : -1.0;
  const double c = 1.0 - u * u * (3.0 - 2.0 * u);
  const double c_psi = -6.0 * u * (1.0 - u) * sign / trench_half_width;
  const double c_psi_psi = -(6.0 - 12.0 * u) / (trench_half_width * trench_half_width);
  out.z -= c * depth;
  out.d_x -= c * depth_x;
  out.d_x_x -= c * depth_xx;
  out.d_psi = -c_psi * depth;
  out.d_psi_psi = -c_psi_psi * depth;
  out.d_psi_x = -c_psi * depth_x;
  return out;
}

EXCAPLAN_INLINE bool TransferGround::clearance(const Model& model, const Eigen::Vector4d& q_L, BucketPoint point,
                                              int order, GroundClearance& out) const noexcept {
  DigWaypoint w;
  if (!evaluate_dig_waypoint(model, q_L(0), q_L.tail<3>(), w)) return false;
  const int ix = point == BucketPoint::tip ? DigWaypoint::kTipX : DigWaypoint::kHeelX;
  const double px = w.y(ix), pz = w.y(ix + 1);
  const Height g = height(q_L(0), px);
  out.value = pz - g.z;
  if (order < 1) return std::isfinite(out.value);
  // h = P_z − z_ground(ψ, P_x): ∂h/∂ψ = −∂z/∂ψ, ∂h/∂P_x = −∂z/∂x, ∂h/∂P_z = 1.
  const Eigen::Matrix<double, 1, 3> jx = w.jacobian.row(ix), jz = w.jacobian.row(ix + 1);
  out.gradient(0) = -g.d_psi;
  out.gradient.tail<3>() = (jz - g.d_x * jx).transpose();
  if (order >= 2) {
    out.hessian(0, 0) = -g.d_psi_psi;
    out.hessian.block<1, 3>(0, 1) = -g.d_psi_x * jx;
    out.hessian.block<3, 1>(1, 0) = out.hessian.block<1, 3>(0, 1).transpose();
    out.hessian.block<3, 3>(1, 1) = w.hessian[std::size_t(ix + 1)] - g.d_x * w.hessian[std::size_t(ix)] -
                                    g.d_x_x * (jx.transpose() * jx);
  }
  return excaplan::detail::all_finite(out.gradient) && excaplan::detail::all_finite(out.hessian);
}

}  // namespace excaplan::global
