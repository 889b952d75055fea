#pragma once
/// @file cylinder_dynamics.hxx
/// @brief Definitions of cylinder_dynamics.hpp: included by it in header-only mode, compiled into
///        excaplan::compiled by src/model/cylinder_dynamics.cpp otherwise.

#include "excaplan/model/cylinder_dynamics.hpp"

#include <cstddef>

namespace excaplan {

EXCAPLAN_INLINE void CylinderDynamics::inverse_dynamics_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, const Eigen::Vector4d& v, double payload_mass, InverseDynamicsJacobian& out) const noexcept {
  // u = jl .* tau(theta(q_L), jl .* qdot_L, jl .* v + j2 .* qdot_L^2), jl = dtheta/dL and
  // j2, j3 its derivatives, each joint's a function of its own cylinder only. The chain rule on
  // the joint-space partials is exact and needs no AD (docs/design.md, Eq. (3)).
  const LinkageState<double> s = linkage_.evaluate_lengths<false>(q_L);
  const Eigen::Vector4d jl = s.dtheta_dL(), j2 = s.d2theta_dL2(), j3 = s.d3theta_dL3();
  const Eigen::Vector4d w = jl.cwiseProduct(qdot_L);
  const Eigen::Vector4d qdot2 = qdot_L.cwiseProduct(qdot_L);
  const Eigen::Vector4d a = jl.cwiseProduct(v) + j2.cwiseProduct(qdot2);
  const InverseDynamicsPartials<double> p =
      joint_.inverse_dynamics_partials(chain_pose(joint_.geometry(), s), w, a, payload_mass);
  out.u = jl.cwiseProduct(p.tau);
  // Per cylinder j: dtheta_j/dL_j = jl_j, dw_j/dL_j = j2_j qdot_j, da_j/dL_j = j2_j v_j + j3_j qdot_j^2.
  const Eigen::Vector4d dw = j2.cwiseProduct(qdot_L);
  const Eigen::Vector4d da = j2.cwiseProduct(v) + j3.cwiseProduct(qdot2);
  Eigen::Matrix4d dtau_dL = p.dtau_dq * jl.asDiagonal();
  dtau_dL.noalias() += p.dtau_dqdot * dw.asDiagonal();
  dtau_dL.noalias() += p.M * da.asDiagonal();
  out.du_dx.template block<4, 4>(0, 0) = jl.asDiagonal() * dtau_dL;
  out.du_dx.template block<4, 4>(0, 0).diagonal() += j2.cwiseProduct(p.tau);
  // qdot_L enters through w and through j2 .* qdot_L^2 in a.
  const Eigen::Matrix4d dtau_dqdot = p.dtau_dqdot * jl.asDiagonal() + p.M * (2.0 * dw).asDiagonal();
  out.du_dx.template block<4, 4>(0, 4) = jl.asDiagonal() * dtau_dqdot;
  out.du_dv = jl.asDiagonal() * p.M * jl.asDiagonal();
}

EXCAPLAN_INLINE void CylinderDynamics::terms_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, double payload_mass, TermsJacobian& out) const noexcept {
  // h_L is u at v = 0, so its Jacobian is inverse_dynamics_jacobian's; M_L = jl M jl with
  // jl = dtheta/dL changing at rate j2 along its own cylinder and M at dM/dtheta_j jl_j.
  InverseDynamicsJacobian u;
  inverse_dynamics_jacobian(q_L, qdot_L, Eigen::Vector4d::Zero(), payload_mass, u);
  out.h_L = u.u;
  out.dh_L_dx = u.du_dx;
  out.M_L = u.du_dv;
  const LinkageState<double> s = linkage_.evaluate_lengths(q_L);
  const Eigen::Vector4d jl = s.dtheta_dL(), j2 = s.d2theta_dL2();
  const MassMatrixDerivatives<double> d = joint_.mass_matrix_derivatives(s.q_theta, payload_mass);
  for (int j = 0; j < 4; ++j) {
    Eigen::Matrix4d& D = out.dM_L_dq_L[static_cast<std::size_t>(j)];
    D = jl(j) * (jl.asDiagonal() * d.dM[static_cast<std::size_t>(j)] * jl.asDiagonal());
    const double r = j2(j) / jl(j);  // d(jl_j)/dL_j / jl_j
    D.row(j) += r * out.M_L.row(j);
    D.col(j) += r * out.M_L.col(j);
  }
}

EXCAPLAN_INLINE Eigen::Matrix4d CylinderDynamics::velocity_jacobian(const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L, double payload_mass, Eigen::Matrix4d& M_L) const noexcept {
  const LinkageState<double> s = linkage_.evaluate_lengths<false>(q_L);
  const Eigen::Vector4d jl = s.dtheta_dL(), j2 = s.d2theta_dL2();
  // dtau/dqdot does not depend on qddot: evaluate at rest acceleration.
  const InverseDynamicsPartials<double> p =
      joint_.inverse_dynamics_partials(chain_pose(joint_.geometry(), s), Eigen::Vector4d(jl.cwiseProduct(qdot_L)),
                                       Eigen::Vector4d::Zero(), payload_mass);
  // h_L = jl .* tau(q, jl .* qdot_L, j2 .* qdot_L^2).
  const Eigen::Matrix4d dtau = p.M * (2.0 * j2.cwiseProduct(qdot_L)).asDiagonal() + p.dtau_dqdot * jl.asDiagonal();
  M_L = jl.asDiagonal() * p.M * jl.asDiagonal();
  return jl.asDiagonal() * dtau;
}

}  // namespace excaplan
