#pragma once
/// @file motion_controller.hxx
/// @brief Definitions of motion_controller.hpp (included by it in header-only mode; compiled by
///        src/control/motion_controller.cpp into excaplan::compiled otherwise).
#include "excaplan/control/motion_controller.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace excaplan {

EXCAPLAN_INLINE local::ReferencePoint MotionController::NoReference::evaluate(double) const noexcept {
  local::ReferencePoint r;
  r.q.setConstant(std::numeric_limits<double>::quiet_NaN());
  return r;
}

EXCAPLAN_INLINE MotionController::MotionController(const Model& model, const Options& options)
    : model_(&model), options_(checked(options)), planner_(model, no_reference_, planner_options(options_)),
      observer_(model, options_.observer), pid_(model, options_.controller),
      interpolator_(model.linkage(), options_.local.horizon + 1) {
  knots_.resize(8, options_.local.horizon + 1);
  inputs_.resize(4, options_.local.horizon);
  knots_.setZero();
  inputs_.setZero();
  mpc_every_ = std::max(1, int(std::lround(options_.dt_mpc / options_.dt)));
}

EXCAPLAN_INLINE void MotionController::set_reference(const local::Reference& reference) noexcept {
  reference_ = &reference;
  planner_.set_reference(reference);
  if (owned_reference_ && &reference != owned_reference_.get()) {
    owned_reference_.reset();
    owned_trajectory_.reset();
  }
}

EXCAPLAN_INLINE void MotionController::set_reference(const GlobalTrajectory& trajectory, double t0) {
  if (!std::isfinite(t0)) detail::raise("MotionController::set_reference: t0 must be finite");
  auto copy = std::make_unique<GlobalTrajectory>(trajectory);
  auto reference = std::make_unique<GlobalReference>(*copy, t0);
  reference_ = reference.get();
  planner_.set_reference(*reference);
  // The previous owned pair (if any) is released only now that the planner points elsewhere.
  owned_reference_ = std::move(reference);
  owned_trajectory_ = std::move(copy);
}

EXCAPLAN_INLINE void MotionController::reset(const ControllerInput& in) {
  if (!valid(in, false))
    detail::raise("MotionController::reset: t, q_theta and qdot_theta must be finite, payload_mass finite and >= 0");
  start(in);
}

EXCAPLAN_INLINE bool MotionController::valid(const ControllerInput& in, bool needs_u) const noexcept {
  return std::isfinite(in.t) && detail::all_finite(in.q_theta) && detail::all_finite(in.qdot_theta) &&
         std::isfinite(in.payload_mass) && in.payload_mass >= 0.0 && (!needs_u || detail::all_finite(in.u_applied));
}

EXCAPLAN_INLINE void MotionController::start(const ControllerInput& in) noexcept {
  // Finite input (checked by the callers): MomentumObserver::reset cannot throw.
  observer_.reset(in.q_theta, in.qdot_theta, in.payload_mass);
  pid_.reset();
  planner_.reset();
  interpolator_.clear();
  calls_ = 0;
  skipped_ = 0;
  started_ = true;
  observer_pending_ = false;
  mpc_due_ = false;
  has_plan_ = false;
  has_valid_ = true;
  q_valid_ = in.q_theta;
  payload_valid_ = in.payload_mass;
  const LinkageState<double> ls = model_->linkage().evaluate_angles(in.q_theta);
  x_L_valid_ << ls.q_L, ls.dL_dtheta.cwiseProduct(in.qdot_theta);
}

EXCAPLAN_INLINE Eigen::Vector4d MotionController::holding_force(const Eigen::Vector4d& q,
                                                               const Eigen::Vector4d& delta_hat,
                                                               double payload_mass) const noexcept {
  // J_theta^T u = G − Delta_hat at rest; J_theta is diagonal.
  const Eigen::Vector4d J = model_->linkage().evaluate_angles(q).dL_dtheta;
  Eigen::Vector4d u = (model_->joint_dynamics().gravity(q, payload_mass) - delta_hat).cwiseQuotient(J);
  if (!detail::all_finite(u)) u.setZero();
  const Limits& lim = model_->limits();
  if (options_.controller.saturate) u = u.cwiseMax(lim.force_min).cwiseMin(lim.force_max);
  return u;
}

EXCAPLAN_INLINE ControllerStatus MotionController::update(const ControllerInput& in, ControllerOutput& out) noexcept {
  out.replanned = false;
  out.mpc_solve_time = 0.0;
  if (!valid(in, started_ && observer_pending_)) {
    if (started_) {
      if (calls_ % mpc_every_ == 0) mpc_due_ = true;
      ++calls_;
      ++skipped_;
    }
    const Eigen::Vector4d dh = options_.use_observer ? observer_.estimate() : Eigen::Vector4d::Zero();
    out.disturbance_estimate = dh;
    out.u = has_valid_ ? holding_force(q_valid_, dh, payload_valid_) : Eigen::Vector4d::Zero();
    out.reference.q = q_valid_;
    out.reference.qdot.setZero();
    out.reference.qddot.setZero();
    out.x_L = x_L_valid_;
    out.plan = has_plan_ ? &planner_.last_plan() : nullptr;
    out.mpc_status = has_plan_ ? planner_.last_plan().status : solver::Status::invalid_input;
    return ControllerStatus::invalid_input;
  }
  if (!started_) start(in);

  // 1. The observer to this sample, with the command applied since the previous one.
  const double payload = in.payload_mass;
  if (observer_pending_)
    observer_.update(in.q_theta, in.qdot_theta, in.u_applied, options_.dt * double(skipped_ + 1), payload);
  observer_pending_ = true;
  skipped_ = 0;

  const Eigen::Vector4d q = in.q_theta, qd = in.qdot_theta;
  const LinkageState<double> ls = model_->linkage().evaluate_angles(q);
  local::Vector8d x_L;
  x_L << ls.q_L, ls.dL_dtheta.cwiseProduct(qd);
  // 2. Delta_hat.
  const Eigen::Vector4d dh = options_.use_observer ? observer_.estimate() : Eigen::Vector4d::Zero();

  // 3. The local plan, every mpc_every_ calls.
  if (calls_ % mpc_every_ == 0) mpc_due_ = true;
  bool unusable = false;
  if (mpc_due_) {
    mpc_due_ = false;
    const Eigen::Vector4d dh_L = ls.dtheta_dL().cwiseProduct(dh);  // Delta_hat_L = J_L^T Delta_hat
    const local::LocalPlan& p = planner_.plan(in.t, x_L, dh_L, payload);
    has_plan_ = true;
    out.replanned = true;
    out.mpc_solve_time = p.solve_time;
    if (p.usable()) {
      const int n = p.horizon();
      for (int k = 0; k <= n; ++k) knots_.col(k) = p.states[std::size_t(k)];
      for (int k = 0; k < n; ++k) inputs_.col(k) = p.v[std::size_t(k)];
      const ReferenceStatus s = interpolator_.set_plan(p.t0, p.dt, knots_, inputs_);
      unusable = s != ReferenceStatus::ok;
    } else {
      unusable = true;  // keep tracking the previous plan
    }
  }

  // 4. The joint reference; no plan yet: hold still.
  JointReference& ref = out.reference;
  const ReferenceStatus rs = interpolator_.joint(in.t, ref);
  const bool holding = rs == ReferenceStatus::empty;
  if (holding) {
    ref.q = q;
    ref.qdot.setZero();
    ref.qddot.setZero();
  }

  // 5. FL-PID.
  const ControlOutput c = pid_.compute(q, qd, ref, dh, options_.dt, payload);
  out.u = c.u;
  out.disturbance_estimate = dh;
  out.x_L = x_L;
  out.plan = has_plan_ ? &planner_.last_plan() : nullptr;
  out.mpc_status = has_plan_ ? planner_.last_plan().status : solver::Status::invalid_input;

  ++calls_;
  has_valid_ = true;
  q_valid_ = q;
  payload_valid_ = payload;
  x_L_valid_ = x_L;
  if (holding) return ControllerStatus::holding;
  return unusable ? ControllerStatus::replanned_unusable : ControllerStatus::ok;
}

EXCAPLAN_INLINE const MotionController::Options& MotionController::checked(const Options& o) {
  if (!(std::isfinite(o.dt) && o.dt > 0.0)) detail::raise("MotionController: dt must be positive");
  if (!(std::isfinite(o.dt_mpc) && o.dt_mpc >= o.dt)) detail::raise("MotionController: dt_mpc must be >= dt");
  const double ratio = o.dt_mpc / o.dt;
  if (std::abs(ratio - std::round(ratio)) > 1e-9 * ratio)
    detail::raise("MotionController: dt_mpc must be a whole multiple of dt");
  return o;
}

EXCAPLAN_INLINE local::LocalPlannerOptions MotionController::planner_options(const Options& o) {
  local::LocalPlannerOptions l = o.local;
  l.dt = o.dt_mpc;
  return l;
}

}  // namespace excaplan
