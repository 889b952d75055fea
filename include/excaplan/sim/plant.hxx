#pragma once
/// @file plant.hxx
/// @brief Definitions of plant.hpp (included by it in header-only mode; compiled by
///        src/sim/plant.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/plant.hpp"

#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/model/kinematics.hpp"

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace excaplan {

EXCAPLAN_INLINE Plant::Plant(const Model& model, const Options& options, const Eigen::Vector4d& q0)
    : Plant(model, HeightProfile(Polynomial{0.0}, 0.0, 12.0, options.terrain_spacing), options, q0) {}

EXCAPLAN_INLINE Plant::Plant(const Model& model, HeightProfile terrain, const Options& options,
                             const Eigen::Vector4d& q0)
    : model_(&model), options_(options),
      friction_(options.friction_parameters.value_or(model.parameters().friction), options.friction_options),
      soil_(soil_machine(model, options), options.soil_options), terrain_(std::move(terrain)),
      cut_(terrain_), rng_(options.noise.seed) {
  if (!(std::isfinite(options_.dt) && options_.dt > 0.0)) detail::raise("Plant: dt must be finite and positive");
  if (!(std::isfinite(options_.stiffness_guard) && options_.stiffness_guard >= 0.0))
    detail::raise("Plant: stiffness_guard must be finite and non-negative");
  const EndStopOptions& e = options_.end_stop;
  if (!(std::isfinite(e.stiffness) && e.stiffness > 0.0 && std::isfinite(e.damping_ratio) &&
        e.damping_ratio >= 0.0 && std::isfinite(e.onset) && e.onset > 0.0))
    detail::raise("Plant: end_stop stiffness and onset must be positive, damping_ratio non-negative");
  if (!(std::isfinite(options_.external.sine_period) && options_.external.sine_period > 0.0))
    detail::raise("Plant: external.sine_period must be finite and positive");
  if (!detail::all_finite(options_.external.constant) || !detail::all_finite(options_.external.sine_amplitude) ||
      !detail::all_finite(options_.external.sine_phase) || !detail::all_finite(options_.external.step_value) ||
      std::isnan(options_.external.step_time) || std::isnan(options_.external.step_duration))
    detail::raise("Plant: the external disturbance must be finite");
  if (!detail::all_finite(options_.noise.position_std) || !detail::all_finite(options_.noise.velocity_std) ||
      (options_.noise.position_std.array() < 0.0).any() || (options_.noise.velocity_std.array() < 0.0).any())
    detail::raise("Plant: sensor noise deviations must be finite and non-negative");
  reset(q0);
}

EXCAPLAN_INLINE void Plant::reset(const Eigen::Vector4d& q0, const Eigen::Vector4d& qdot0, double t0) {
  if (!detail::all_finite(q0) || !detail::all_finite(qdot0) || !std::isfinite(t0))
    detail::raise("Plant::reset: the state and time must be finite");
  if (model_->linkage().check_angles(q0, 1e-6) != LinkageStatus::ok)
    detail::raise("Plant::reset: q0 lies outside the joint range of the strokes");
  x_.head<4>() = q0;
  x_.tail<4>() = qdot0;
  time_ = t0;
  tip_ = chain_pose(model_->geometry(), q0).tip;
  digging_ = surface_depth(tip_) > 0.0;
  update_payload_cap();
  log_ = DisturbanceLog{};
  log_.payload_mass = payload_mass();
  last_ = PlantStepResult{};
  sample_measurement();
}

EXCAPLAN_INLINE void Plant::set_terrain(HeightProfile terrain) {
  terrain_ = std::move(terrain);
  cut_ = terrain_;
  digging_ = surface_depth(tip_) > 0.0;
}

EXCAPLAN_INLINE void Plant::set_payload_volume(double volume) {
  if (!(std::isfinite(volume) && volume >= 0.0)) detail::raise("Plant: payload volume must be finite and >= 0");
  gathered_ = volume;
  payload_volume_ = std::min(gathered_, capacity());
}

EXCAPLAN_INLINE PlantStepResult Plant::step(const Eigen::Vector4d& u, double dt) noexcept {
  PlantStepResult r;
  if (!detail::all_finite(u)) {
    r.status = PlantStatus::not_finite_input;
    last_ = r;
    return r;
  }
  if (!(std::isfinite(dt) && dt > 0.0)) {
    r.status = PlantStatus::invalid_time_step;
    last_ = r;
    return r;
  }
  const Limits& lim = model_->limits();
  r.u_applied = u.cwiseMax(lim.force_min).cwiseMin(lim.force_max);
  for (int j = 0; j < 4; ++j) {
    r.saturated_axes[size_t(j)] = r.u_applied(j) != u(j);
    r.saturated = r.saturated || r.saturated_axes[size_t(j)];
  }
  const double m_p = payload_mass();
  DisturbanceLog log;
  const Vector8d k1 = rhs(x_, r.u_applied, time_, m_p, dt, &log);
  const Vector8d k2 = rhs(x_ + 0.5 * dt * k1, r.u_applied, time_ + 0.5 * dt, m_p, dt, nullptr);
  const Vector8d k3 = rhs(x_ + 0.5 * dt * k2, r.u_applied, time_ + 0.5 * dt, m_p, dt, nullptr);
  const Vector8d k4 = rhs(x_ + dt * k3, r.u_applied, time_ + dt, m_p, dt, nullptr);
  const Vector8d next = x_ + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  if (!detail::all_finite(next)) {
    r.status = PlantStatus::numerical_failure;
    last_ = r;
    return r;
  }
  x_ = next;
  time_ += dt;
  log_ = log;
  update_terrain();
  sample_measurement();
  last_ = r;
  return r;
}

EXCAPLAN_INLINE DisturbanceLog Plant::disturbance_at(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot,
                                                     const Eigen::Vector4d& u, double t) const noexcept {
  DisturbanceLog log;
  Vector8d x;
  x << q, qdot;
  rhs(x, u, t, payload_mass(), options_.dt, &log);
  return log;
}

EXCAPLAN_INLINE double Plant::capacity() const noexcept {
  const Eigen::Vector4d q = x_.head<4>();
  return bucket_capacity(model_->parameters().bucket_capacity, q(1) + q(2) + q(3));
}

EXCAPLAN_INLINE Eigen::Vector3d Plant::tip_pose() const noexcept { return excaplan::tip_pose(model_->geometry(), Eigen::Vector4d(x_.head<4>())); }

EXCAPLAN_INLINE double Plant::energy() const noexcept {
  const Eigen::Vector4d q = x_.head<4>(), qd = x_.tail<4>();
  const JointDynamics& jd = model_->joint_dynamics();
  const double m = payload_mass();
  double e = jd.kinetic_energy(q, qd, m) + jd.potential_energy(q, m);
  if (options_.end_stop.enabled) {
    const Eigen::Vector4d L = model_->linkage().cylinder_lengths(q);
    const Eigen::Vector4d lo = model_->limits().q_L_min(), hi = model_->limits().q_L_max();
    for (int j = 0; j < 4; ++j) e += stop_energy(lo(j) - L(j)) + stop_energy(L(j) - hi(j));
  }
  return e;
}

EXCAPLAN_INLINE MachineParameters Plant::soil_machine(const Model& model, const Options& options) {
  MachineParameters m = model.parameters();
  if (options.soil_parameters) m.soil = *options.soil_parameters;
  return m;
}

EXCAPLAN_INLINE double Plant::stop_force(double p) const noexcept {
  const double k = options_.end_stop.stiffness, d = options_.end_stop.onset;
  if (!(p > 0.0)) return 0.0;
  return p <= d ? k * p * p / (2.0 * d) : k * (p - 0.5 * d);
}

EXCAPLAN_INLINE double Plant::stop_energy(double p) const noexcept {
  const double k = options_.end_stop.stiffness, d = options_.end_stop.onset;
  if (!(p > 0.0)) return 0.0;
  if (p <= d) return k * p * p * p / (6.0 * d);
  return k * d * d / 6.0 + 0.5 * k * (p * p - d * d) - 0.5 * k * d * (p - d);
}

EXCAPLAN_INLINE Eigen::Vector4d Plant::end_stop_force(const Eigen::Vector4d& L, const Eigen::Vector4d& Ldot,
                                                      const Eigen::Matrix4d& M, const Eigen::Vector4d& dL) const noexcept {
  Eigen::Vector4d f = Eigen::Vector4d::Zero();
  if (!options_.end_stop.enabled) return f;
  const EndStopOptions& e = options_.end_stop;
  const Eigen::Vector4d lo = model_->limits().q_L_min(), hi = model_->limits().q_L_max();
  for (int j = 0; j < 4; ++j) {
    const double p_lo = lo(j) - L(j), p_hi = L(j) - hi(j);
    if (!(p_lo > 0.0) && !(p_hi > 0.0)) continue;
    const double m_eff = M(j, j) / (dL(j) * dL(j));
    const double c = 2.0 * e.damping_ratio * std::sqrt(e.stiffness * m_eff);
    if (p_lo > 0.0) {
      const double fade = std::min(p_lo / e.onset, 1.0);
      f(j) = std::max(0.0, stop_force(p_lo) - fade * c * Ldot(j));  // pushes out, never pulls
    } else {
      const double fade = std::min(p_hi / e.onset, 1.0);
      f(j) = std::min(0.0, -stop_force(p_hi) - fade * c * Ldot(j));
    }
  }
  return f;
}

EXCAPLAN_INLINE Vector8d Plant::rhs(const Vector8d& x, const Eigen::Vector4d& u, double t, double payload_mass,
                                    double dt, DisturbanceLog* log) const noexcept {
  const Eigen::Vector4d q = x.head<4>(), qd = x.tail<4>();
  const JointDynamics& jd = model_->joint_dynamics();
  const MassMatrixDerivatives<double> d = jd.mass_matrix_derivatives(q, payload_mass);
  const Eigen::Matrix4d M_inv = d.M.inverse();  // 4x4 SPD: closed-form inverse, no allocation
  const LinkageState<double> ls = model_->linkage().evaluate_angles(q);
  const Eigen::Vector4d& J = ls.dL_dtheta;  // diagonal of J_theta
  const Eigen::Vector4d qdot_L = J.cwiseProduct(qd);
  const double guard = options_.stiffness_guard;

  Eigen::Vector4d f_fric = Eigen::Vector4d::Zero();
  if (options_.friction) {
    Eigen::Vector4d eps = friction_.options().sign_smoothing;
    if (guard > 0.0) {
      // Slope level/eps through the cylinder-space inverse mass (M^-1)_jj / J_j^2 ≤ guard/dt.
      for (int j = 0; j < 4; ++j) {
        const double inv_mass = M_inv(j, j) / (J(j) * J(j));
        eps(j) = std::max(eps(j), friction_.peak_level(j, u(j)) * inv_mass * dt / guard);
      }
    }
    f_fric = friction_.force(qdot_L, u, eps);
  }
  const Eigen::Vector4d f_stop = end_stop_force(ls.q_L, qdot_L, d.M, J);
  SoilForce soil;
  if (options_.soil) {
    double max_slope = std::numeric_limits<double>::infinity();
    if (guard > 0.0) {
      // Largest inverse tip mass: the top eigenvalue of J_xz M^-1 J_xz^T (2x2, closed form).
      const Eigen::Matrix<double, 2, 4> Jt = tip_jacobian(model_->geometry(), q).topRows<2>();
      const Eigen::Matrix2d A = Jt * M_inv * Jt.transpose();
      const double mean = 0.5 * (A(0, 0) + A(1, 1));
      const double dev = std::sqrt(0.25 * (A(0, 0) - A(1, 1)) * (A(0, 0) - A(1, 1)) + A(0, 1) * A(1, 0));
      max_slope = guard / (dt * (mean + dev));
    }
    soil = soil_.evaluate(q, qd, terrain_, payload_volume_, max_slope);
  }
  const Eigen::Vector4d ext = options_.external.evaluate(t, q, qd);
  const Eigen::Vector4d delta = J.cwiseProduct(f_fric + f_stop) + soil.joint + ext;
  const Eigen::Vector4d rhs_tau = J.cwiseProduct(u) + delta - JointDynamics::nonlinear_effects_from(d, qd);
  Vector8d xdot;
  xdot.head<4>() = qd;
  xdot.tail<4>() = M_inv * rhs_tau;
  if (log != nullptr) {
    log->time = t;
    log->total = delta;
    log->friction = J.cwiseProduct(f_fric);
    log->friction_cylinder = f_fric;
    log->end_stop = J.cwiseProduct(f_stop);
    log->soil = soil.joint;
    log->soil_force = soil;
    log->external = ext;
    log->payload_mass = payload_mass;
  }
  return xdot;
}

EXCAPLAN_INLINE void Plant::update_payload_cap() noexcept {
  const double cap = capacity();
  if (!digging_) gathered_ = std::min(gathered_, cap);  // out of the soil, the excess spills
  payload_volume_ = std::min(gathered_, cap);
}

EXCAPLAN_INLINE void Plant::update_terrain() noexcept {
  const Eigen::Vector2d tip = chain_pose(model_->geometry(), Eigen::Vector4d(x_.head<4>())).tip;
  if (options_.terrain_cut || options_.payload) {
    Eigen::Matrix2d segment;
    segment.col(0) = tip_;
    segment.col(1) = tip;
    const double removed = cut_.cut(segment);
    if (options_.payload) gathered_ += removed * model_->geometry().bucket_width;
  }
  tip_ = tip;
  const bool below = surface_depth(tip) > 0.0;
  if (below) {
    digging_ = true;
  } else if (digging_) {
    digging_ = false;
    commit_cut();
  }
  update_payload_cap();
}

EXCAPLAN_INLINE void Plant::sample_measurement() noexcept {
  measured_ = x_;
  const SensorNoise& n = options_.noise;
  for (int j = 0; j < 4; ++j) {
    if (n.position_std(j) > 0.0) measured_(j) += n.position_std(j) * normal_(rng_);
    if (n.velocity_std(j) > 0.0) measured_(4 + j) += n.velocity_std(j) * normal_(rng_);
  }
}

}  // namespace excaplan
