#pragma once
/// @file kinematics.hpp
/// @brief Forward kinematics of the planar boom-arm-bucket chain in the cabin frame F_C, the
///        bucket triangle (Q, T, H), the tip Jacobian, swing to the base frame F_B and closed-form
///        inverse kinematics from a tip pose E = [E_x, E_z, theta] to cylinder lengths.

#include "excaplan/common.hpp"
#include "excaplan/model/linkage.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <cmath>

namespace excaplan {

/// Joint origins, absolute link angles and bucket points of one configuration, all in F_C.
template <typename Scalar>
struct ChainPose {
  Vector2<Scalar> boom_foot;   ///< boom foot pin (origin of the boom frame)
  Vector2<Scalar> arm_pin;     ///< arm pin (origin of the arm frame)
  Vector2<Scalar> bucket_pin;  ///< Q (origin of the bucket frame)
  Vector2<Scalar> tip;         ///< T
  Vector2<Scalar> heel;        ///< H
  Vector3<Scalar> link_angle;  ///< absolute angles of boom, arm, bucket (theta_B, +theta_A, +theta_K)
  Vector3<Scalar> link_cos;    ///< cos(link_angle), kept because the dynamics need them again
  Vector3<Scalar> link_sin;    ///< sin(link_angle)

  /// E = [E_x, E_z, theta].
  Vector3<Scalar> tip_pose() const { return Vector3<Scalar>(tip(0), tip(1), link_angle(2)); }
  /// Origin of the frame rotated by pitch joint j (1 boom, 2 arm, 3 bucket).
  const Vector2<Scalar>& joint_origin(int j) const {
    return j == 1 ? boom_foot : (j == 2 ? arm_pin : bucket_pin);
  }
};

namespace detail {

/// The points of a chain pose whose link angles, cosines and sines are set.
template <typename Scalar>
void place_chain(const Geometry& g, ChainPose<Scalar>& p) {
  const Vector3<Scalar>& c = p.link_cos;
  const Vector3<Scalar>& s = p.link_sin;
  p.boom_foot = g.boom_foot_in_cabin.cast<Scalar>();
  p.arm_pin = p.boom_foot + Scalar(g.boom_length) * Vector2<Scalar>(c(0), -s(0));
  p.bucket_pin = p.arm_pin + Scalar(g.arm_length) * Vector2<Scalar>(c(1), -s(1));
  p.tip = p.bucket_pin + Scalar(g.bucket_length) * Vector2<Scalar>(c(2), -s(2));
  p.heel = p.bucket_pin + rotate(c(2), s(2), g.bucket_heel_in_bucket.cast<Scalar>());
}

}  // namespace detail

/// Forward kinematics of the planar chain (docs/design.md, Frames and signs: every link frame
/// aligned with F_C at zero).
template <typename Derived>
ChainPose<typename Derived::Scalar> chain_pose(const Geometry& g, const Eigen::MatrixBase<Derived>& q_theta) {
  using Scalar = typename Derived::Scalar;
  using std::cos;
  using std::sin;
  ChainPose<Scalar> p;
  p.link_angle << q_theta(1), q_theta(1) + q_theta(2), q_theta(1) + q_theta(2) + q_theta(3);
  for (int i = 0; i < 3; ++i) {
    p.link_cos(i) = cos(p.link_angle(i));
    p.link_sin(i) = sin(p.link_angle(i));
  }
  detail::place_chain(g, p);
  return p;
}

/// chain_pose() of a linkage state: the links' cosines and sines by angle addition from the
/// joints' that the linkage found, with no trigonometric call (link_angle is NaN for a state
/// without angles, Linkage::evaluate_lengths<false>).
template <typename Scalar>
ChainPose<Scalar> chain_pose(const Geometry& g, const LinkageState<Scalar>& s) {
  ChainPose<Scalar> p;
  const Vector4<Scalar>& q = s.q_theta;
  p.link_angle << q(1), q(1) + q(2), q(1) + q(2) + q(3);
  p.link_cos(0) = s.pitch_cos(0);
  p.link_sin(0) = s.pitch_sin(0);
  for (int i = 1; i < 3; ++i) {
    p.link_cos(i) = p.link_cos(i - 1) * s.pitch_cos(i) - p.link_sin(i - 1) * s.pitch_sin(i);
    p.link_sin(i) = p.link_sin(i - 1) * s.pitch_cos(i) + p.link_cos(i - 1) * s.pitch_sin(i);
  }
  detail::place_chain(g, p);
  return p;
}

/// Bucket-tip pose E = [E_x, E_z, theta] in F_C from joint angles.
template <typename Derived>
Vector3<typename Derived::Scalar> tip_pose(const Geometry& g, const Eigen::MatrixBase<Derived>& q_theta) {
  return chain_pose(g, q_theta).tip_pose();
}

/// Bucket-tip pose from cylinder lengths (E(L) of the paper).
template <typename Derived>
Vector3<typename Derived::Scalar> tip_pose_from_lengths(const Geometry& g, const Linkage& linkage,
                                                        const Eigen::MatrixBase<Derived>& q_L) {
  return tip_pose(g, linkage.joint_angles(q_L));
}

/// dE/dq_theta (3x4; the swing column is zero in F_C).
template <typename Derived>
Matrix34<typename Derived::Scalar> tip_jacobian(const Geometry& g, const Eigen::MatrixBase<Derived>& q_theta) {
  using Scalar = typename Derived::Scalar;
  const ChainPose<Scalar> p = chain_pose(g, q_theta);
  Matrix34<Scalar> J = Matrix34<Scalar>::Zero();
  for (int j = 1; j < 4; ++j) {
    J.template block<2, 1>(0, j) = perp(Vector2<Scalar>(p.tip - p.joint_origin(j)));
    J(2, j) = Scalar(1);
  }
  return J;
}

/// dE/dq_L = dE/dq_theta J_L.
template <typename Derived>
Matrix34<typename Derived::Scalar> tip_jacobian_from_lengths(const Geometry& g, const Linkage& linkage,
                                                             const Eigen::MatrixBase<Derived>& q_L) {
  const auto s = linkage.evaluate_lengths(q_L);
  return tip_jacobian(g, s.q_theta) * s.dtheta_dL().asDiagonal();
}

/// A point [x, y, z] of F_C expressed in F_B for swing angle psi (rotation about +z).
template <typename Scalar, typename Derived>
Vector3<Scalar> cabin_to_base(const Scalar& psi, const Eigen::MatrixBase<Derived>& p) {
  using std::cos;
  using std::sin;
  const Scalar c = cos(psi), s = sin(psi);
  return Vector3<Scalar>(c * p(0) - s * p(1), s * p(0) + c * p(1), p(2));
}

/// Bucket tip position in F_B (swing included).
template <typename Derived>
Vector3<typename Derived::Scalar> tip_position_base(const Geometry& g, const Eigen::MatrixBase<Derived>& q_theta) {
  using Scalar = typename Derived::Scalar;
  const Vector3<Scalar> E = tip_pose(g, q_theta);
  return cabin_to_base(Scalar(q_theta(0)), Vector3<Scalar>(E(0), Scalar(0), E(1)));
}

/// Result of inverse kinematics.
struct InverseKinematicsResult {
  LinkageStatus status = LinkageStatus::unreachable;
  Eigen::Vector4d q_theta = Eigen::Vector4d::Constant(std::numeric_limits<double>::quiet_NaN());
  Eigen::Vector4d q_L = Eigen::Vector4d::Constant(std::numeric_limits<double>::quiet_NaN());
  bool ok() const { return status == LinkageStatus::ok; }
};

/// Closed-form inverse kinematics of the planar chain: tip pose E = [x, z, theta] in F_C and a
/// swing angle to q_theta and q_L. The arm branch is the one with theta_A > 0 (the only one
/// inside the arm stroke). Status `unreachable` when no elbow reaches the bucket pin,
/// `out_of_range` when a joint leaves the region its cylinder can reach.
inline InverseKinematicsResult inverse_kinematics(const Geometry& g, const Linkage& linkage,
                                                  const Eigen::Vector3d& E, double swing = 0.0) {
  InverseKinematicsResult r;
  if (!detail::all_finite(E) || !std::isfinite(swing)) {
    r.status = LinkageStatus::not_finite;
    return r;
  }
  const Eigen::Vector2d Q = Eigen::Vector2d(E(0), E(1)) - rotate(E(2), Eigen::Vector2d(g.bucket_length, 0.0));
  const Eigen::Vector2d w = Q - g.boom_foot_in_cabin;
  const double lb = g.boom_length, la = g.arm_length;
  const double c = (w.squaredNorm() - lb * lb - la * la) / (2.0 * lb * la);
  if (!(c >= -1.0 && c <= 1.0)) {
    r.status = LinkageStatus::unreachable;
    return r;
  }
  const double theta_A = std::acos(c);
  const Eigen::Vector2d v(lb + la * std::cos(theta_A), -la * std::sin(theta_A));
  const double theta_B = std::atan2(cross2(w, v), w.dot(v));
  double theta_K = E(2) - theta_B - theta_A;
  theta_K = std::remainder(theta_K, 2.0 * M_PI);
  r.q_theta << swing, theta_B, theta_A, theta_K;
  const LinkageStatus s = linkage.check_angles(r.q_theta);
  if (s != LinkageStatus::ok) {
    r.status = s;
    return r;
  }
  r.q_L = linkage.cylinder_lengths(r.q_theta);
  r.status = linkage.check_lengths(r.q_L, 1e-7);
  return r;
}

}  // namespace excaplan
