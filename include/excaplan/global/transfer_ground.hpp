#pragma once
/// @file transfer_ground.hpp
/// @brief The ground a transfer (phase 1 or 3) must keep the bucket above: the terrain
///        surface of the dig plane, lowered by the trench the dig has cut, and the clearance
///        of a bucket point above it with exact first and second derivatives in q_L.
///
/// Geometry. The terrain (eq. (5)) is a profile z_surf(x) in the dig plane's cabin frame. A
/// transfer swings, and nothing is known about the ground off that plane, so the profile is
/// taken as the ground at every swing angle (a surface of revolution about the swing axis):
/// the clearance of a bucket point P = [P_x, P_z] in F_C (P_x is its radial distance from the
/// swing axis) is P_z − z_ground. Outside [x_min, x_max] the surface continues at the height
/// of the nearest end (zero slope), as HeightProfile does, instead of extrapolating the
/// polynomial.
///
/// Trench. After the dig (phase 3) the ground in the dig plane is the cut: between the dig's
/// end points x_n₂ ≤ x ≤ x_0 it lies at the tip path z_path(x) (piecewise linear through the
/// waypoints), depth d(x) = z_surf(x) − z_path(x) ≥ 0 (zero at both ends, where the path is
/// on the surface). The trench is as wide as the bucket, so it only exists near the dig's
/// swing angle: z_ground = z_surf − c(ψ) d with c = 1 − smoothstep(|ψ − ψ_dig| / δ) (δ =
/// `trench_half_width`, rad), 1 in the dig plane and 0 from δ on, so a bucket that swings
/// away must first have left the trench. c is C¹ in ψ (and C² at ψ_dig).
///
/// Clearance h(q_L) = P_z − z_surf(P_x) + c(ψ) d(P_x) for P = tip T or heel H of the bucket
/// triangle (Q, T, H): with T and H above a locally flat ground the whole triangle is (Q lies
/// above the line TH on this bucket). Derivatives: P(L) from evaluate_dig_waypoint (exact
/// Jacobian and Hessians through the linkage), composed with the partial derivatives of h in
/// (ψ, P_x, P_z). The trench path's kinks make h only piecewise smooth in P_x there.

#include "excaplan/common.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/model/model.hpp"

#include <Eigen/Core>

#include <vector>

namespace excaplan::global {

/// @brief Which end of a transfer touches the ground (no clearance margin is asked there).
enum class GroundContact { none, start, end };

/// @brief Bucket points whose clearance is constrained.
enum class BucketPoint : int { tip = 0, heel = 1 };

/// @brief Clearance of one bucket point and its derivatives with respect to q_L.
struct GroundClearance {
  double value = 0.0;                                     ///< h, m (≥ 0: above the ground)
  Eigen::Vector4d gradient = Eigen::Vector4d::Zero();     ///< ∂h/∂q_L
  Eigen::Matrix4d hessian = Eigen::Matrix4d::Zero();      ///< ∂²h/∂q_L²
};

/// @brief A TransferGround's terrain from a ground profile: the profile as the surface over its
///        own knots (the target, unused by a transfer, 1 m below it).
Terrain ground_terrain(const HeightField& surface);

/// @brief The ground of a transfer (see the file comment). Off unless `enabled`.
struct TransferGround {
  bool enabled = false;
  Terrain terrain;                      ///< surface (and region) of the dig plane
  std::vector<Eigen::Vector2d> trench;  ///< the dig's tip path [x, z], x decreasing (empty: none)
  double swing_dig = 0.0;               ///< ψ of the dig plane, rad
  /// δ, rad: the trench is as wide as the 1.4 m bucket, ±0.1 rad at 7 m reach, so with the
  /// bucket's centre swung by δ its side is over the trench's edge. Lenient (the bucket may
  /// start to swing while still low in the trench: the walls are not modelled), but the
  /// ground then rises smoothly enough in ψ for 16 samples (0.05 let the heel cut 2 cm into
  /// the trench's side between two samples on the shallow scenario).
  double trench_half_width = 0.1;
  GroundContact contact = GroundContact::none;

  /// @brief z_ground(ψ, x) and its partial derivatives ∂/∂ψ, ∂/∂x and second ones.
  struct Height {
    double z = 0.0, d_psi = 0.0, d_x = 0.0, d_psi_psi = 0.0, d_psi_x = 0.0, d_x_x = 0.0;
  };

  Height height(double psi, double x) const noexcept;

  /// @brief Clearance of the tip or heel at q_L above the ground, with derivatives (order 0:
  ///        value only, 1: and gradient, 2: and Hessian). False if q_L is outside the linkage's
  ///        assembly range.
  bool clearance(const Model& model, const Eigen::Vector4d& q_L, BucketPoint point, int order,
                 GroundClearance& out) const noexcept;
};

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/transfer_ground.hxx"
#endif
