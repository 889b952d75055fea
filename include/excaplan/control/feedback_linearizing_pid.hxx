#pragma once
/// @file feedback_linearizing_pid.hxx
/// @brief Definitions of feedback_linearizing_pid.hpp (included by it in header-only mode; compiled by
///        src/control/feedback_linearizing_pid.cpp into excaplan::compiled otherwise).
#include "excaplan/control/feedback_linearizing_pid.hpp"
#include "excaplan/detail/cholesky.hpp"
#include "excaplan/model/pump_flow.hpp"


#include <algorithm>
#include <array>
#include <cmath>

namespace excaplan {

EXCAPLAN_INLINE FeedbackLinearizingPid::FeedbackLinearizingPid(const Model& model, const Options& options)
    : model_(&model), options_(options) {
  const Options& o = options_;
  const bool ok = detail::all_finite(o.kp) && detail::all_finite(o.kd) && detail::all_finite(o.ki) &&
                  detail::all_finite(o.integral_limit) && (o.kp.array() >= 0.0).all() &&
                  (o.kd.array() >= 0.0).all() && (o.ki.array() >= 0.0).all() &&
                  (o.integral_limit.array() >= 0.0).all();
  if (!ok) detail::raise("FeedbackLinearizingPid: gains and integral_limit must be finite and non-negative");
}

EXCAPLAN_INLINE ControlOutput FeedbackLinearizingPid::compute(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot,
                                                              const JointReference& ref,
                                                              const Eigen::Vector4d& disturbance_estimate, double dt,
                                                              double payload_mass) noexcept {
  if (!detail::all_finite(q) || !detail::all_finite(qdot) || !detail::all_finite(ref.q) ||
      !detail::all_finite(ref.qdot) || !detail::all_finite(ref.qddot) || !detail::all_finite(disturbance_estimate) ||
      !(std::isfinite(dt) && dt >= 0.0) || !std::isfinite(payload_mass)) {
    last_.status = ControlStatus::not_finite;
    return last_;
  }
  const Options& o = options_;
  ControlOutput out;
  out.error = ref.q - q;
  const Eigen::Vector4d edot = ref.qdot - qdot;
  const MassMatrixDerivatives<double> d = model_->joint_dynamics().mass_matrix_derivatives(q, payload_mass);
  const Eigen::Vector4d h = JointDynamics::nonlinear_effects_from(d, qdot);
  const Eigen::Vector4d J = model_->linkage().evaluate_angles(q).dL_dtheta;
  const Eigen::Vector4d base = ref.qddot + o.kd.cwiseProduct(edot) + o.kp.cwiseProduct(out.error);

  // Tentative integral, clamped to |K_I ∫e| ≤ limit.
  Eigen::Vector4d integral = integral_ + dt * out.error;
  clamp_integral(integral);
  Eigen::Vector4d u = command(d.M, h, J, disturbance_estimate, base + o.ki.cwiseProduct(integral));
  const Limits& lim = model_->limits();
  bool frozen = false;
  for (int j = 0; j < 4; ++j) {
    const double push = (integral(j) - integral_(j)) * (J(j) > 0.0 ? 1.0 : -1.0);  // sign of du_j
    if ((u(j) > lim.force_max(j) && push > 0.0) || (u(j) < lim.force_min(j) && push < 0.0)) {
      integral(j) = integral_(j);
      frozen = true;
    }
  }
  Eigen::Vector4d acceleration = base + o.ki.cwiseProduct(integral);
  if (o.limit_flow && dt > 0.0) {
    const Eigen::Vector4d qdot_next = qdot + dt * acceleration;
    const Eigen::Vector4d share = pump_share(J, qdot_next);
    for (int j = 0; j < 4; ++j) {
      if (share(j) < 1.0) {
        acceleration(j) = (share(j) * qdot_next(j) - qdot(j)) / dt;
        integral(j) = integral_(j);
        out.flow_limited = frozen = true;
      }
    }
  }
  if (frozen) u = command(d.M, h, J, disturbance_estimate, acceleration);
  integral_ = integral;
  out.u_pid = acceleration;
  for (int j = 0; j < 4; ++j) {
    out.saturated_axes[size_t(j)] = u(j) > lim.force_max(j) || u(j) < lim.force_min(j);
    out.saturated = out.saturated || out.saturated_axes[size_t(j)];
  }
  if (o.saturate && o.decouple_saturation && out.saturated) {
    decouple(d.M, h, J, disturbance_estimate, acceleration, u);
    // The axes at a limit now: the others' commands no longer carry the held axes' coupling.
    for (int j = 0; j < 4; ++j)
      out.saturated_axes[size_t(j)] = u(j) >= lim.force_max(j) || u(j) <= lim.force_min(j);
  }
  out.u = o.saturate ? Eigen::Vector4d(u.cwiseMax(lim.force_min).cwiseMin(lim.force_max)) : u;
  last_ = out;
  return out;
}

EXCAPLAN_INLINE void FeedbackLinearizingPid::decouple(const Eigen::Matrix4d& M, const Eigen::Vector4d& h,
                                                      const Eigen::Vector4d& J, const Eigen::Vector4d& delta_hat,
                                                      const Eigen::Vector4d& a, Eigen::Vector4d& u) const noexcept {
  const Limits& lim = model_->limits();
  std::array<bool, 4> held{{false, false, false, false}};
  for (int pass = 0; pass < 4; ++pass) {
    // One axis at a time, the most beyond its limit: the others' excess may be only its coupling.
    int worst = -1;
    double excess = 0.0;
    for (int j = 0; j < 4; ++j) {
      if (held[size_t(j)]) continue;
      const double e = std::max((u(j) - lim.force_max(j)) / std::abs(lim.force_max(j)),
                                (lim.force_min(j) - u(j)) / std::abs(lim.force_min(j)));
      if (e > excess) {
        excess = e;
        worst = j;
      }
    }
    if (worst < 0) return;
    held[size_t(worst)] = true;
    u(worst) = std::clamp(u(worst), lim.force_min(worst), lim.force_max(worst));
    // Held rows: M_SS qddot_S = J_S u_S − h_S + Delta_S − M_SF a_F; free rows keep a_F.
    Eigen::Matrix4d A = Eigen::Matrix4d::Identity();
    Eigen::Vector4d b = a;
    for (int i = 0; i < 4; ++i) {
      if (!held[size_t(i)]) continue;
      b(i) = J(i) * u(i) - h(i) + delta_hat(i);
      for (int k = 0; k < 4; ++k) {
        if (held[size_t(k)]) A(i, k) = M(i, k);
        else b(i) -= M(i, k) * a(k);
      }
    }
    Eigen::Vector4d qddot;
    if (!detail::spd_solve(A, b, qddot)) return;
    const Eigen::Vector4d tau = M * qddot + h - delta_hat;
    Eigen::Vector4d next = u;
    for (int j = 0; j < 4; ++j)
      if (!held[size_t(j)]) next(j) = tau(j) / J(j);
    if (!detail::all_finite(next)) return;  // keeps the plain clamp of the command
    u = next;
  }
}

EXCAPLAN_INLINE Eigen::Vector4d FeedbackLinearizingPid::command(const Eigen::Matrix4d& M, const Eigen::Vector4d& h,
                                                                const Eigen::Vector4d& J, const Eigen::Vector4d& delta_hat,
                                                                const Eigen::Vector4d& u_pid) noexcept {
  Eigen::Vector4d tau = h - delta_hat;
  tau.noalias() += M * u_pid;
  return tau.cwiseQuotient(J);
}

EXCAPLAN_INLINE Eigen::Vector4d FeedbackLinearizingPid::pump_share(const Eigen::Vector4d& J,
                                                                   const Eigen::Vector4d& qdot_next) const noexcept {
  const Limits& lim = model_->limits();
  const Eigen::Vector4d qdot_L = J.cwiseProduct(qdot_next);
  const Eigen::Vector2d demand = pump_flows(lim, qdot_L);
  Eigen::Vector4d share = Eigen::Vector4d::Ones();
  for (int i = 0; i < 2; ++i) {
    if (!(demand(i) > lim.pump_flow_max(i))) continue;
    const double fraction = lim.pump_flow_max(i) / demand(i);
    for (int j = 0; j < 4; ++j) {
      const double area = qdot_L(j) >= 0.0 ? lim.pump_area_extend(i, j) : lim.pump_area_retract(i, j);
      if (area > 0.0 && qdot_L(j) != 0.0) share(j) = std::min(share(j), fraction);
    }
  }
  return share;
}

EXCAPLAN_INLINE void FeedbackLinearizingPid::clamp_integral(Eigen::Vector4d& integral) const noexcept {
  for (int j = 0; j < 4; ++j) {
    if (options_.ki(j) > 0.0) {
      const double bound = options_.integral_limit(j) / options_.ki(j);
      integral(j) = std::clamp(integral(j), -bound, bound);
    } else {
      integral(j) = 0.0;
    }
  }
}

}  // namespace excaplan
