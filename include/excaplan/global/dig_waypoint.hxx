#pragma once
/// @file dig_waypoint.hxx
/// @brief Definitions of dig_waypoint.hpp (included by it in header-only mode; compiled by
///        src/global/dig_waypoint.cpp into excaplan::compiled otherwise).

#include "excaplan/global/dig_waypoint.hpp"

#include "excaplan/model/kinematics.hpp"
#include "excaplan/model/linkage.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>

namespace excaplan::global {

EXCAPLAN_INLINE bool evaluate_dig_waypoint(const Model& model, double swing, const Eigen::Vector3d& L,
                                           DigWaypoint& w) noexcept {
  const Eigen::Vector4d q_L(swing, L(0), L(1), L(2));
  const LinkageState<double> s = model.linkage().evaluate_lengths(q_L);
  const ChainPose<double> pose = chain_pose(model.geometry(), s.q_theta);
  const Eigen::Vector4d a = s.dtheta_dL();    // θ_j'
  const Eigen::Vector4d b = s.d2theta_dL2();  // θ_j''
  w.y << pose.tip, pose.link_angle(2), pose.heel;

  auto point = [&](const Eigen::Vector2d& P, int row) {
    Eigen::Vector2d first[3];
    for (int j = 0; j < 3; ++j) {
      first[j] = perp(Eigen::Vector2d(P - pose.joint_origin(j + 1)));
      w.jacobian.block<2, 1>(row, j) = first[j] * a(j + 1);
    }
    for (int c = 0; c < 2; ++c) w.hessian[size_t(row + c)].setZero();
    for (int j = 0; j < 3; ++j) {
      for (int l = 0; l < 3; ++l) {
        Eigen::Vector2d h = -(P - pose.joint_origin(std::max(j, l) + 1)) * (a(j + 1) * a(l + 1));
        if (j == l) h += first[j] * b(j + 1);
        for (int c = 0; c < 2; ++c) w.hessian[size_t(row + c)](j, l) = h(c);
      }
    }
  };
  point(pose.tip, DigWaypoint::kTipX);
  point(pose.heel, DigWaypoint::kHeelX);
  w.hessian[DigWaypoint::kTheta].setZero();
  for (int j = 0; j < 3; ++j) {
    w.jacobian(DigWaypoint::kTheta, j) = a(j + 1);
    w.hessian[DigWaypoint::kTheta](j, j) = b(j + 1);
  }
  return excaplan::detail::all_finite(w.y) && excaplan::detail::all_finite(w.jacobian) &&
         excaplan::detail::all_finite(w.hessian[0]) && excaplan::detail::all_finite(w.hessian[1]) &&
         excaplan::detail::all_finite(w.hessian[2]) && excaplan::detail::all_finite(w.hessian[3]) &&
         excaplan::detail::all_finite(w.hessian[4]);
}

EXCAPLAN_INLINE void line_clearance(const Eigen::Vector2d& P, const Eigen::Vector2d& A,
                                    const Eigen::Vector2d& B, double kappa, int order,
                                    LineClearance& out) noexcept {
  const Eigen::Vector2d w = P - A, d = B - A;
  const double r2 = d.squaredNorm() + 1e-18;
  const double r = std::sqrt(r2);
  out.value = cross2(w, d) - kappa * r;
  if (order < 1) return;
  const Eigen::Vector2d gw = perp(d);
  const Eigen::Vector2d gd = -perp(w) - (kappa / r) * d;
  out.gradient << gw, -gw - gd, gd;
  if (order < 2) return;
  Eigen::Matrix2d Pm;
  Pm << 0.0, 1.0, -1.0, 0.0;  // perp(p) = Pm p
  const Eigen::Matrix2d Hdd = -(kappa / r) * (Eigen::Matrix2d::Identity() - d * d.transpose() / r2);
  // v = [P, A, B] with w = P − A, d = B − A: H_v = Mᵀ [[0, Pm], [Pmᵀ, Hdd]] M, by blocks
  // PP = 0, PA = −Pm, PB = Pm, AA = Hdd (Pm is antisymmetric), AB = −Pm − Hdd, BB = Hdd.
  out.hessian.setZero();
  out.hessian.block<2, 2>(0, 2) = -Pm;
  out.hessian.block<2, 2>(0, 4) = Pm;
  out.hessian.block<2, 2>(2, 0) = -Pm.transpose();
  out.hessian.block<2, 2>(4, 0) = Pm.transpose();
  out.hessian.block<2, 2>(2, 2) = Hdd;
  out.hessian.block<2, 2>(2, 4) = -Pm - Hdd;
  out.hessian.block<2, 2>(4, 2) = -Pm.transpose() - Hdd;
  out.hessian.block<2, 2>(4, 4) = Hdd;
}

}  // namespace excaplan::global
