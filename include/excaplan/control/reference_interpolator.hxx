#pragma once
/// @file reference_interpolator.hxx
/// @brief Definitions of reference_interpolator.hpp (included by it in header-only mode; compiled by
///        src/control/reference_interpolator.cpp into excaplan::compiled otherwise).
#include "excaplan/control/reference_interpolator.hpp"

#include <algorithm>
#include <cmath>

namespace excaplan {

EXCAPLAN_INLINE ReferenceInterpolator::ReferenceInterpolator(const Linkage& linkage, int capacity)
    : linkage_(&linkage) {
  if (capacity < 1) detail::raise("ReferenceInterpolator: capacity must be >= 1");
  states_.resize(8, capacity);
  inputs_.resize(4, capacity);
}

EXCAPLAN_INLINE ReferenceStatus ReferenceInterpolator::set_plan(double t0, double knot_dt,
                                                                const Eigen::Ref<const States>& states,
                                                                const Eigen::Ref<const Inputs>& inputs) noexcept {
  const Eigen::Index n = states.cols();
  if (n < 1 || inputs.cols() < n - 1 || !(knot_dt > 0.0)) return ReferenceStatus::bad_sizes;
  if (n > states_.cols()) return ReferenceStatus::too_many_knots;
  if (!std::isfinite(t0) || !std::isfinite(knot_dt) || !states.allFinite() ||
      !inputs.leftCols(n - 1).allFinite())
    return ReferenceStatus::not_finite;
  states_.leftCols(n) = states;
  if (n > 1) inputs_.leftCols(n - 1) = inputs.leftCols(n - 1);
  count_ = n;
  t0_ = t0;
  dt_ = knot_dt;
  return ReferenceStatus::ok;
}

EXCAPLAN_INLINE ReferenceStatus ReferenceInterpolator::cylinder(double t, CylinderReference& out) const noexcept {
  if (count_ == 0) {
    out = CylinderReference{};
    return ReferenceStatus::empty;
  }
  if (!std::isfinite(t)) return ReferenceStatus::not_finite;
  const double s = (t - t0_) / dt_;
  const Eigen::Index last = count_ - 1;
  if (s >= double(last)) {
    // At the last knot itself the plan still holds; beyond it the position is held.
    const bool past = s > double(last) + 1e-9;
    out.q_L = states_.col(last).head<4>();
    out.qdot_L = past ? Eigen::Vector4d::Zero() : Eigen::Vector4d(states_.col(last).tail<4>());
    out.qddot_L.setZero();
    return past ? ReferenceStatus::past_end : ReferenceStatus::ok;
  }
  ReferenceStatus status = ReferenceStatus::ok;
  Eigen::Index k = 0;
  double tau = 0.0;
  if (s < 0.0) {
    status = ReferenceStatus::before_start;
  } else {
    // A knot time belongs to the interval it starts (s may round to just below k).
    k = std::min<Eigen::Index>(Eigen::Index(std::floor(s + 1e-9)), last - 1);
    tau = t - (t0_ + double(k) * dt_);
  }
  const auto x = states_.col(k);
  const auto v = inputs_.col(k);
  out.q_L = x.head<4>() + tau * x.tail<4>() + (0.5 * tau * tau) * v;
  out.qdot_L = x.tail<4>() + tau * v;
  out.qddot_L = v;
  return status;
}

EXCAPLAN_INLINE ReferenceStatus ReferenceInterpolator::joint(double t, JointReference& out) const noexcept {
  CylinderReference c;
  ReferenceStatus status = cylinder(t, c);
  if (status == ReferenceStatus::empty || status == ReferenceStatus::not_finite) {
    out = JointReference{};
    return status;
  }
  const Limits& lim = linkage_->limits();
  const Eigen::Vector4d clamped = c.q_L.cwiseMax(lim.q_L_min()).cwiseMin(lim.q_L_max());
  if (clamped != c.q_L && status == ReferenceStatus::ok) status = ReferenceStatus::clamped;
  to_joint(*linkage_, clamped, c.qdot_L, c.qddot_L, out);
  return status;
}

EXCAPLAN_INLINE void ReferenceInterpolator::to_joint(const Linkage& linkage, const Eigen::Vector4d& q_L,
                                                     const Eigen::Vector4d& qdot_L, const Eigen::Vector4d& qddot_L,
                                                     JointReference& out) noexcept {
  const LinkageState<double> s = linkage.evaluate_lengths(q_L);
  const Eigen::Vector4d jl = s.dtheta_dL();
  out.q = s.q_theta;
  out.qdot = jl.cwiseProduct(qdot_L);
  out.qddot = jl.cwiseProduct(qddot_L) + s.d2theta_dL2().cwiseProduct(qdot_L.cwiseProduct(qdot_L));
}

}  // namespace excaplan
