#pragma once
/// @file constraints.hxx
/// @brief Definitions of constraints.hpp: included by it in header-only mode, compiled into
///        excaplan::compiled by src/local/constraints.cpp otherwise.

#include "excaplan/local/constraints.hpp"

namespace excaplan::local {

EXCAPLAN_INLINE double PhysicalConstraints::smooth_max_curvature(double s) const noexcept {
  const double r2 = s * s + eps_ * eps_;
  return 0.5 * eps_ * eps_ / (r2 * std::sqrt(r2));
}

EXCAPLAN_INLINE Eigen::Vector2d PhysicalConstraints::flows(const Eigen::Vector4d& qdot) const noexcept {
  const Eigen::Vector4d ext = qdot.cwiseMax(0.0), ret = (-qdot).cwiseMax(0.0);
  return limits_.pump_area_extend * ext + limits_.pump_area_retract * ret;
}

EXCAPLAN_INLINE Eigen::Vector2d PhysicalConstraints::smooth_flows(const Eigen::Vector4d& qdot) const noexcept {
  Eigen::Vector4d ext, ret;
  for (int j = 0; j < 4; ++j) {
    ext(j) = smooth_max(qdot(j));
    ret(j) = smooth_max(-qdot(j));
  }
  return limits_.pump_area_extend * ext + limits_.pump_area_retract * ret;
}

EXCAPLAN_INLINE void PhysicalConstraints::stage_values(const Vector8d& x, const Eigen::Vector4d& u, bool smooth, StageVector& c) const noexcept {
  input_values(x, u, c);
  state_values(x, smooth, c.template segment<8>(ConstraintIndex::state_only_begin));
}

EXCAPLAN_INLINE void PhysicalConstraints::input_values(const Vector8d& x, const Eigen::Vector4d& u, StageVector& c) const noexcept {
  c.template segment<4>(ConstraintIndex::force_upper) = (u - limits_.force_max).cwiseProduct(inv_force_max_);
  c.template segment<4>(ConstraintIndex::force_lower) = (limits_.force_min - u).cwiseProduct(inv_force_min_);
  c(ConstraintIndex::power) = (u.dot(x.template tail<4>()) - limits_.power_max) * inv_power_;
}

EXCAPLAN_INLINE void PhysicalConstraints::input_jacobians(const Vector8d& x, const Eigen::Vector4d& u, const Eigen::Matrix<double, 4, 8>& du_dx, const Eigen::Matrix4d& du_dv, StageJacobianX& cx, StageJacobianU& cu) const noexcept {
  cx.template middleRows<4>(ConstraintIndex::force_upper) = inv_force_max_.asDiagonal() * du_dx;
  cx.template middleRows<4>(ConstraintIndex::force_lower) = -(inv_force_min_.asDiagonal() * du_dx);
  cu.template middleRows<4>(ConstraintIndex::force_upper) = inv_force_max_.asDiagonal() * du_dv;
  cu.template middleRows<4>(ConstraintIndex::force_lower) = -(inv_force_min_.asDiagonal() * du_dv);
  // p = u^T qdot: dp/dx = qdot^T du/dx + [0, u^T], dp/dv = qdot^T du/dv.
  const Eigen::Vector4d qdot = x.template tail<4>();
  cx.row(ConstraintIndex::power).noalias() = inv_power_ * (qdot.transpose() * du_dx);
  cx.row(ConstraintIndex::power).template tail<4>() += inv_power_ * u.transpose();
  cu.row(ConstraintIndex::power).noalias() = inv_power_ * (qdot.transpose() * du_dv);
}

EXCAPLAN_INLINE Eigen::Vector4d PhysicalConstraints::flow_curvature(const Eigen::Vector4d& qdot, const Eigen::Vector2d& w) const noexcept {
  Eigen::Vector4d h;
  for (int j = 0; j < 4; ++j) {
    const double ce = smooth_max_curvature(qdot(j)), cr = smooth_max_curvature(-qdot(j));
    h(j) = 0.0;
    for (int i = 0; i < 2; ++i)
      h(j) += w(i) * inv_flow_(i) * (limits_.pump_area_extend(i, j) * ce + limits_.pump_area_retract(i, j) * cr);
  }
  return h;
}

EXCAPLAN_INLINE void PhysicalConstraints::report_stage(const Vector8d& x, const Eigen::Vector4d& u, bool with_input, bool with_state, FamilyViolation& out) const noexcept {
  StageVector c;
  stage_values(x, u, false, c);
  for (int i = 0; i < ConstraintIndex::stage_count; ++i) {
    const bool state_only = i >= ConstraintIndex::state_only_begin;
    if ((state_only && with_state) || (!state_only && with_input))
      out.include(ConstraintIndex::stage_family(i), c(i));
  }
}

}  // namespace excaplan::local
