#pragma once
/// @file cylinder_dynamics.hxx
/// @brief Definitions of cylinder_dynamics.hpp: included by it in header-only mode, compiled into
///        excaplan::compiled by src/model/cylinder_dynamics.cpp otherwise.

#include "excaplan/model/cylinder_dynamics.hpp"

#include <unsupported/Eigen/AutoDiff>

namespace excaplan {

EXCAPLAN_INLINE void CylinderDynamics::inverse_dynamics_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, const Eigen::Vector4d& v, double payload_mass, InverseDynamicsJacobian& out) const noexcept {
  // u is quadratic in qdot_L and linear in v, so those columns are analytic
  // (JointDynamics::inverse_dynamics_partials); only the dependence on q_L (through the linkage
  // and the configuration) goes through forward-mode AD, in 4 directions instead of 12.
  using AD = Eigen::AutoDiffScalar<Eigen::Vector4d>;
  Vector4<AD> L;
  for (int j = 0; j < 4; ++j) L(j) = AD(q_L(j), 4, j);
  const Vector4<AD> u = inverse_dynamics(L, qdot_L.cast<AD>(), v.cast<AD>(), payload_mass);
  for (int i = 0; i < 4; ++i) {
    out.u(i) = u(i).value();
    out.du_dx.template block<1, 4>(i, 0) = u(i).derivatives().transpose();
  }

  out.du_dx.template block<4, 4>(0, 4) = velocity_jacobian(q_L, qdot_L, payload_mass, out.du_dv);
}

EXCAPLAN_INLINE void CylinderDynamics::terms_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, double payload_mass, TermsJacobian& out) const noexcept {
  using AD = Eigen::AutoDiffScalar<Eigen::Vector4d>;
  Vector4<AD> L;
  for (int j = 0; j < 4; ++j) L(j) = AD(q_L(j), 4, j);
  const CylinderSpaceTerms<AD> t = terms(L, qdot_L.cast<AD>(), payload_mass);
  for (int i = 0; i < 4; ++i) {
    out.h_L(i) = t.h_L(i).value();
    out.dh_L_dx.template block<1, 4>(i, 0) = t.h_L(i).derivatives().transpose();
    for (int k = 0; k < 4; ++k) {
      out.M_L(i, k) = t.M_L(i, k).value();
      for (int j = 0; j < 4; ++j) out.dM_L_dq_L[j](i, k) = t.M_L(i, k).derivatives()(j);
    }
  }
  Eigen::Matrix4d M_L;
  out.dh_L_dx.template block<4, 4>(0, 4) = velocity_jacobian(q_L, qdot_L, payload_mass, M_L);
}

EXCAPLAN_INLINE Eigen::Matrix4d CylinderDynamics::velocity_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, double payload_mass, Eigen::Matrix4d& M_L) const noexcept {
  const LinkageState<double> s = linkage_.evaluate_lengths(q_L);
  const Eigen::Vector4d jl = s.dtheta_dL(), j2 = s.d2theta_dL2();
  // dtau/dqdot does not depend on qddot: evaluate at rest acceleration.
  const InverseDynamicsPartials<double> p =
      joint_.inverse_dynamics_partials(s.q_theta, jl.cwiseProduct(qdot_L), Eigen::Vector4d::Zero(), payload_mass);
  // h_L = jl .* tau(q, jl .* qdot_L, j2 .* qdot_L^2).
  const Eigen::Matrix4d dtau = p.M * (2.0 * j2.cwiseProduct(qdot_L)).asDiagonal() + p.dtau_dqdot * jl.asDiagonal();
  M_L = jl.asDiagonal() * p.M * jl.asDiagonal();
  return jl.asDiagonal() * dtau;
}

}  // namespace excaplan
