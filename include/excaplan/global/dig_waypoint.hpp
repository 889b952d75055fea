#pragma once
/// @file dig_waypoint.hpp
/// @brief Building blocks of the phase-2 (dig) NLP (section III-A): the geometry of one
///        waypoint L_k (tip E_k, bucket angle θ_k, heel H_k) with its exact first and second
///        derivatives with respect to the three cylinder lengths, and the signed distance of a
///        point from a directed line with its gradient and Hessian (clearance and heel rows).

#include "excaplan/common.hpp"
#include "excaplan/model/model.hpp"

#include <Eigen/Core>

#include <array>

namespace excaplan::global {

/// @brief Geometry of one dig waypoint and its derivatives with respect to L = [L_B, L_A, L_K].
///
/// Features y = [E_x, E_z, θ, H_x, H_z] in F_C (tip, bucket orientation, heel of the bucket
/// triangle). Each depends on its own waypoint only, which is what makes the dig NLP's
/// Jacobian sparse and its Hessian cheap: J = dy/dL is 5 x 3 and hess[m] = d²y_m/dL² is 3 x 3.
struct DigWaypoint {
  enum Feature : int { kTipX = 0, kTipZ = 1, kTheta = 2, kHeelX = 3, kHeelZ = 4 };
  static constexpr int kFeatures = 5;

  Eigen::Matrix<double, 5, 1> y = Eigen::Matrix<double, 5, 1>::Zero();
  Eigen::Matrix<double, 5, 3> jacobian = Eigen::Matrix<double, 5, 3>::Zero();
  std::array<Eigen::Matrix3d, 5> hessian{};

  /// @brief The tip pose E = [E_x, E_z, θ].
  Eigen::Vector3d tip_pose() const { return y.head<3>(); }
  /// @brief The tip T = [E_x, E_z].
  Eigen::Vector2d tip() const { return y.head<2>(); }
  /// @brief The heel H = [H_x, H_z].
  Eigen::Vector2d heel() const { return y.tail<2>(); }
};

/// @brief Evaluates a waypoint from its cylinder lengths, analytically.
///
/// The linkage maps each length to one joint angle (θ_j(L_j), diagonal J_L), and a point P of
/// the planar chain (tip or heel) satisfies ∂P/∂θ_j = perp(P − O_j) and
/// ∂²P/∂θ_j∂θ_l = −(P − O_max(j,l)) with O_j the origin of joint j; θ = θ_B + θ_A + θ_K is
/// linear in the angles. By the chain rule through θ_j(L_j):
/// ∂y/∂L_j = ∂y/∂θ_j θ_j',  ∂²y/∂L_j∂L_l = ∂²y/∂θ_j∂θ_l θ_j' θ_l' + δ_jl ∂y/∂θ_j θ_j''.
/// @param swing the (fixed) swing angle; F_C quantities do not depend on it.
/// @return false if a value is not finite (L outside the assembly range).
bool evaluate_dig_waypoint(const Model& model, double swing, const Eigen::Vector3d& L,
                           DigWaypoint& w) noexcept;

/// @brief How far P lies above the directed line A → B, in the smooth product form used by the
///        clearance and heel rows, with derivatives with respect to
///        v = [P_x, P_z, A_x, A_z, B_x, B_z].
///
/// c = cross(P − A, B − A) − κ |B − A| with cross(a, b) = a_x b_z − a_z b_x. Since
/// cross(P − A, B − A) = |B − A| · s, with s the signed distance of P from the line (positive
/// above a line that runs toward the cabin, −x: the uncut side of a dig segment),
/// c = |B − A| (s − κ), and c ≥ 0 ⇔ s ≥ κ for any segment of non-zero length. Unlike s itself,
/// c has no 1/|B − A| factor: bilinear for κ = 0, so it stays well conditioned for short
/// segments and for a heel far from the segment (a normalised distance made Ipopt's Hessian
/// regularisation explode). |B − A| is regularised as sqrt(|B − A|² + 1e-18).
/// With w = P − A, d = B − A, r = |d|, Pm the matrix of perp(p) = [p_z, −p_x]:
///   ∂c/∂w = perp(d),  ∂c/∂d = −perp(w) − κ d/r,
///   ∂²c/∂w² = 0,  ∂²c/∂w∂d = Pm,  ∂²c/∂d² = −κ (I − d dᵀ/r²)/r.
struct LineClearance {
  double value = 0.0;
  Eigen::Matrix<double, 6, 1> gradient = Eigen::Matrix<double, 6, 1>::Zero();
  Eigen::Matrix<double, 6, 6> hessian = Eigen::Matrix<double, 6, 6>::Zero();
};

/// @param kappa the required signed distance κ ≥ 0 (m)
/// @param order 0 value only, 1 value and gradient, 2 also the Hessian.
void line_clearance(const Eigen::Vector2d& P, const Eigen::Vector2d& A, const Eigen::Vector2d& B,
                    double kappa, int order, LineClearance& out) noexcept;

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/dig_waypoint.hxx"
#endif
