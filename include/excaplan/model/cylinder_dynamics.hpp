#pragma once
/// @file cylinder_dynamics.hpp
/// @brief Dynamics in cylinder space (eq. 3): M_L(q_L) qddot_L + h_L(q_L, qdot_L) = u + Delta_L,
///        with M_L = J_L^T M_theta J_L and h_L = J_L^T (M_theta Jdot_L qdot_L + h_theta).

#include "excaplan/model/dynamics.hpp"
#include "excaplan/model/linkage.hpp"

#include <array>
#include <limits>

namespace excaplan {

/// M_L and h_L at one cylinder-space state, with the joint-space quantities they came from.
template <typename Scalar>
struct CylinderSpaceTerms {
  Matrix4<Scalar> M_L;
  Vector4<Scalar> h_L;
  Vector4<Scalar> q_theta;
  Vector4<Scalar> qdot_theta;
  Vector4<Scalar> dtheta_dL;  ///< diagonal of J_L
};

/// Cylinder-space dynamics, composed of the linkage and the joint-space dynamics.
class CylinderDynamics {
 public:
  CylinderDynamics() : CylinderDynamics(hx300l_class()) {}
  explicit CylinderDynamics(const MachineParameters& m) : linkage_(m), joint_(m) {}
  CylinderDynamics(const Linkage& linkage, const JointDynamics& joint) : linkage_(linkage), joint_(joint) {}

  /// M_L and h_L at (q_L, qdot_L).
  template <typename D1, typename D2>
  CylinderSpaceTerms<typename D1::Scalar> terms(const Eigen::MatrixBase<D1>& q_L, const Eigen::MatrixBase<D2>& qdot_L,
                                                double payload_mass = 0.0) const {
    using Scalar = typename D1::Scalar;
    const LinkageState<Scalar> s = linkage_.evaluate_lengths(q_L);
    CylinderSpaceTerms<Scalar> out;
    out.q_theta = s.q_theta;
    out.dtheta_dL = s.dtheta_dL();
    out.qdot_theta = out.dtheta_dL.cwiseProduct(qdot_L);
    const Vector4<Scalar> jdot_qdot = s.d2theta_dL2().cwiseProduct(qdot_L.cwiseProduct(qdot_L));
    const auto d = joint_.mass_matrix_derivatives(out.q_theta, payload_mass);
    out.M_L = out.dtheta_dL.asDiagonal() * d.M * out.dtheta_dL.asDiagonal();
    out.h_L = out.dtheta_dL.cwiseProduct(d.M * jdot_qdot + JointDynamics::nonlinear_effects_from(d, out.qdot_theta));
    return out;
  }

  /// Cylinder forces and swing torque for a cylinder-space acceleration:
  /// u = M_L qddot_L + h_L = J_L^T ID(q_theta, J_L qdot_L, J_L qddot_L + Jdot_L qdot_L).
  /// This is FL(x, v) of the local planner without the disturbance estimate.
  template <typename D1, typename D2, typename D3>
  Vector4<typename D1::Scalar> inverse_dynamics(const Eigen::MatrixBase<D1>& q_L, const Eigen::MatrixBase<D2>& qdot_L,
                                                const Eigen::MatrixBase<D3>& qddot_L, double payload_mass = 0.0) const {
    using Scalar = typename D1::Scalar;
    const LinkageState<Scalar> s = linkage_.template evaluate_lengths<false>(q_L);
    const Vector4<Scalar> jl = s.dtheta_dL();
    const Vector4<Scalar> qdd = jl.cwiseProduct(qddot_L) + s.d2theta_dL2().cwiseProduct(qdot_L.cwiseProduct(qdot_L));
    return jl.cwiseProduct(joint_.inverse_dynamics(chain_pose(joint_.geometry(), s), jl.cwiseProduct(qdot_L),
                                                   qdd, payload_mass));
  }

  /// u = M_L v + h_L (FL without the disturbance) and its Jacobians with respect to
  /// x = [q_L; qdot_L] and v, for the local planner's constraint linearization.
  struct InverseDynamicsJacobian {
    Eigen::Vector4d u;
    Eigen::Matrix<double, 4, 8> du_dx;
    Eigen::Matrix4d du_dv;  ///< = M_L
  };
  void inverse_dynamics_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, const Eigen::Vector4d& v, double payload_mass, InverseDynamicsJacobian& out) const noexcept;

  /// M_L, h_L and their derivatives with respect to x = [q_L; qdot_L] (M_L does not depend on
  /// qdot_L).
  struct TermsJacobian {
    Eigen::Matrix4d M_L;
    Eigen::Vector4d h_L;
    std::array<Eigen::Matrix4d, 4> dM_L_dq_L;  ///< dM_L/dq_L,j for j = 0..3
    Eigen::Matrix<double, 4, 8> dh_L_dx;
  };
  void terms_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, double payload_mass, TermsJacobian& out) const noexcept;

  /// qddot_L = M_L^-1 (u + Delta_L - h_L).
  template <typename D1, typename D2, typename D3>
  Vector4<typename D1::Scalar> forward_dynamics(const Eigen::MatrixBase<D1>& q_L, const Eigen::MatrixBase<D2>& qdot_L,
                                                const Eigen::MatrixBase<D3>& force, double payload_mass = 0.0) const {
    using Scalar = typename D1::Scalar;
    const CylinderSpaceTerms<Scalar> t = terms(q_L, qdot_L, payload_mass);
    const Vector4<Scalar> rhs = force - t.h_L;
    Vector4<Scalar> qddot_L;
    if (!detail::spd_solve(t.M_L, rhs, qddot_L))
      qddot_L.setConstant(Scalar(std::numeric_limits<double>::quiet_NaN()));
    return qddot_L;
  }

  const Linkage& linkage() const { return linkage_; }
  const JointDynamics& joint() const { return joint_; }

  /// dh_L/dqdot_L (= du/dqdot_L of the inverse dynamics for any v), and M_L on the side. Affine
  /// in qdot_L (h_L is quadratic in it), which second-order users exploit.
  Eigen::Matrix4d velocity_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, double payload_mass, Eigen::Matrix4d& M_L) const noexcept;

 private:
  Linkage linkage_;
  JointDynamics joint_;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/model/cylinder_dynamics.hxx"
#endif
