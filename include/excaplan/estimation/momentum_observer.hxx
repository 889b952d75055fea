#pragma once
/// @file momentum_observer.hxx
/// @brief Definitions of momentum_observer.hpp (included by it in header-only mode; compiled by
///        src/estimation/momentum_observer.cpp into excaplan::compiled otherwise).
#include "excaplan/estimation/momentum_observer.hpp"

#include <cmath>

namespace excaplan {

EXCAPLAN_INLINE MomentumObserver::MomentumObserver(const Model& model, const Options& options)
    : model_(&model), options_(options) {
  for (int j = 0; j < 4; ++j)
    if (!(std::isfinite(options_.gain(j)) && options_.gain(j) > 0.0))
      detail::raise("MomentumObserver: gain K_E must be finite and positive");
}

EXCAPLAN_INLINE void MomentumObserver::reset(const Eigen::Vector4d& q0, const Eigen::Vector4d& qdot0, double payload_mass,
                                             const Eigen::Vector4d& initial_estimate) {
  if (!detail::all_finite(q0) || !detail::all_finite(qdot0) || !std::isfinite(payload_mass) ||
      !detail::all_finite(initial_estimate))
    detail::raise("MomentumObserver::reset: non-finite input");
  sample(q0, qdot0, payload_mass, p0_, J_prev_, cg_prev_);
  estimate_ = initial_estimate;
  // Delta_hat = K (p − p0 − I) at the start: I = −K^{-1} Delta_hat_0.
  integral_ = -initial_estimate.cwiseQuotient(options_.gain);
  initialized_ = true;
  status_ = ObserverStatus::ok;
}

EXCAPLAN_INLINE ObserverStatus MomentumObserver::update(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot,
                                                        const Eigen::Vector4d& u, double dt,
                                                        double payload_mass) noexcept {
  if (!initialized_) return status_ = ObserverStatus::not_initialized;
  if (!detail::all_finite(q) || !detail::all_finite(qdot) || !detail::all_finite(u) || !std::isfinite(payload_mass))
    return status_ = ObserverStatus::not_finite;
  if (!(std::isfinite(dt) && dt > 0.0)) return status_ = ObserverStatus::invalid_time_step;
  Eigen::Vector4d p, J, cg;
  sample(q, qdot, payload_mass, p, J, cg);
  const Eigen::Vector4d b_prev = J_prev_.cwiseProduct(u) + cg_prev_;
  const Eigen::Vector4d b_now = J.cwiseProduct(u) + cg;
  const Eigen::Vector4d I_known = integral_ + (0.5 * dt) * (b_prev + b_now);
  const Eigen::Vector4d& K = options_.gain;
  const Eigen::Vector4d rhs = K.cwiseProduct(p - p0_ - I_known - (0.5 * dt) * estimate_);
  const Eigen::Vector4d next = rhs.cwiseQuotient((Eigen::Vector4d::Ones() + (0.5 * dt) * K));
  if (!detail::all_finite(next)) return status_ = ObserverStatus::not_finite;
  integral_ = I_known + (0.5 * dt) * (estimate_ + next);
  estimate_ = next;
  J_prev_ = J;
  cg_prev_ = cg;
  return status_ = ObserverStatus::ok;
}

EXCAPLAN_INLINE Eigen::Vector4d MomentumObserver::estimate_cylinder(const Eigen::Vector4d& q_L) const noexcept {
  return model_->linkage().evaluate_lengths(q_L).dtheta_dL().cwiseProduct(estimate_);
}

EXCAPLAN_INLINE Eigen::Vector4d MomentumObserver::estimate_cylinder_at_angles(const Eigen::Vector4d& q_theta) const noexcept {
  return model_->linkage().evaluate_angles(q_theta).dtheta_dL().cwiseProduct(estimate_);
}

EXCAPLAN_INLINE void MomentumObserver::sample(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot, double payload_mass,
                                              Eigen::Vector4d& p, Eigen::Vector4d& J, Eigen::Vector4d& cg) const noexcept {
  const JointSpaceTerms<double> t = model_->joint_dynamics().terms(q, qdot, payload_mass);
  J = model_->linkage().evaluate_angles(q).dL_dtheta;
  p.noalias() = t.M * qdot;
  cg.noalias() = t.C.transpose() * qdot;
  cg -= t.G;
}

}  // namespace excaplan
