#pragma once
/// @file plant.hxx
/// @brief Definitions of plant.hpp (included by it in header-only mode; compiled by
///        src/sim/plant.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/plant.hpp"
#include "excaplan/detail/cholesky.hpp"

#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/model/kinematics.hpp"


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
      friction_(options.parameters.friction, options.friction_options),
      soil_(options.parameters.soil, model.parameters(), options.soil_options), pump_(model.limits()),
      terrain_(std::move(terrain)), cut_(terrain_), rng_(options.noise.seed) {
  validate(options_.parameters);
  if (!(std::isfinite(options_.dt) && options_.dt > 0.0)) detail::raise("Plant: dt must be finite and positive");
  if (!(std::isfinite(options_.substep_stability) && options_.substep_stability > 0.0 &&
        options_.substep_stability <= 2.78))
    detail::raise("Plant: substep_stability must lie in (0, 2.78] (RK4's real-axis stability limit)");
  if (options_.max_substeps < 1 || options_.max_substeps > 4096)
    detail::raise("Plant: max_substeps must lie in [1, 4096]");
  if (!(std::isfinite(options_.spill_spread) && options_.spill_spread > 0.0))
    detail::raise("Plant: spill_spread must be finite and positive");
  if (!(std::isfinite(options_.spill_repose_angle) && options_.spill_repose_angle > 0.0 &&
        options_.spill_repose_angle < 0.5 * M_PI))
    detail::raise("Plant: spill_repose_angle must lie in (0, pi/2)");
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
  spill_excess();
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
  if (!(std::isfinite(volume) && volume >= 0.0))
    detail::raise("Plant::set_payload_volume: the volume must be finite and >= 0");
  payload_volume_ = std::min(volume, capacity());
}

EXCAPLAN_INLINE double Plant::dump_payload() noexcept {
  const double v = payload_volume_;
  payload_volume_ = 0.0;
  ledger_.dumped += v;
  return v;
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
  StageInfo info;
  Vector8d k1 = rhs(x_, r.u_applied, time_, m_p, &log, &info);
  const double n_wanted = std::ceil(stiffness(info, k1, r.u_applied, dt) * dt / options_.substep_stability);
  const int n = n_wanted > double(options_.max_substeps) ? options_.max_substeps : std::max(1, int(n_wanted));
  r.substeps = n;
  r.substeps_capped = n_wanted > double(options_.max_substeps);
  const double h = dt / double(n);
  Vector8d x = x_;
  Eigen::Vector4d impulse = Eigen::Vector4d::Zero();
  for (int i = 0; i < n; ++i) {
    const double t = time_ + double(i) * h;
    if (i > 0) k1 = rhs(x, r.u_applied, t, m_p, nullptr, nullptr);
    const Vector8d k2 = rhs(x + 0.5 * h * k1, r.u_applied, t + 0.5 * h, m_p, nullptr, nullptr);
    const Vector8d k3 = rhs(x + 0.5 * h * k2, r.u_applied, t + 0.5 * h, m_p, nullptr, nullptr);
    const Vector8d k4 = rhs(x + h * k3, r.u_applied, t + h, m_p, nullptr, nullptr);
    x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    if (options_.pump_limits && detail::all_finite(x)) limit_speeds(x, r.u_applied, m_p, h, r, impulse);
  }
  if (!detail::all_finite(x)) {
    r.status = PlantStatus::numerical_failure;
    r.substeps = 0;
    r.flow_limited_time = r.at_flow_max_time = r.at_power_max_time = 0.0;
    r.pump_force.setZero();
    last_ = r;
    return r;
  }
  r.pump_force = impulse / dt;
  log.pump = info.dL.cwiseProduct(r.pump_force);
  log.total += log.pump;
  x_ = x;
  time_ += dt;
  log_ = log;
  ++counters_.steps;
  counters_.substeps += n;
  counters_.max_substeps = std::max(counters_.max_substeps, n);
  if (r.substeps_capped) ++counters_.capped_steps;
  counters_.flow_limited_time += r.flow_limited_time;
  counters_.at_flow_max_time += r.at_flow_max_time;
  counters_.at_power_max_time += r.at_power_max_time;
  update_terrain();
  sample_measurement();
  last_ = r;
  return r;
}

EXCAPLAN_INLINE double Plant::stiffness(const StageInfo& info, const Vector8d& xdot, const Eigen::Vector4d& u,
                                        double dt) const noexcept {
  const Eigen::Vector4d qdd = xdot.tail<4>();
  double lambda = 0.0;
  for (int j = 0; j < 4; ++j) {
    const double inv_mass = info.dL(j) * info.dL(j) * info.M_inv(j, j);  // cylinder-space, 1/kg
    double slope = info.stop_damping(j);
    if (options_.friction) {
      // The lowest speed this step can reach, with a margin for an acceleration that grows.
      const double reach = 2.0 * dt * std::abs(info.dL(j) * qdd(j)) + 2.0 * friction_.options().sign_smoothing(j);
      slope += friction_.slope_bound(j, std::max(0.0, std::abs(info.qdot_L(j)) - reach), u(j));
    }
    lambda += slope * inv_mass;  // the trace bounds the largest eigenvalue of the PSD sum
  }
  const SoilForce& f = info.soil;
  if (f.in_contact() && f.resistance > 0.0) {
    const Eigen::Vector2d& e = f.direction;
    const double s_dot = -e.dot(info.J_tip * qdd);
    const double band = 2.0 * dt * std::abs(s_dot) + 0.25 * soil_.options().loading_speed;
    const double slope = f.resistance * soil_.max_mobilisation_slope(f.loading_speed - band, f.loading_speed + band);
    lambda += slope * e.dot(info.J_tip * info.M_inv * info.J_tip.transpose() * e);
  }
  return std::isfinite(lambda) ? lambda : std::numeric_limits<double>::infinity();
}

EXCAPLAN_INLINE void Plant::limit_speeds(Vector8d& x, const Eigen::Vector4d& u, double payload_mass, double h,
                                         PlantStepResult& r, Eigen::Vector4d& impulse) const noexcept {
  std::array<bool, 4> held{{false, false, false, false}};
  for (int pass = 0; pass < 4; ++pass) {
    const Eigen::Vector4d q = x.head<4>();
    const Eigen::Vector4d dL = model_->linkage().evaluate_angles(q).dL_dtheta;
    const Eigen::Vector4d v = dL.cwiseProduct(x.tail<4>());
    const PumpShare share = pump_.share(v, u);
    if (!share.limited()) break;
    if (pass == 0) {
      r.flow_limited_time += h;
      if (share.flow_limited) r.at_flow_max_time += h;
      if (share.power_limited) r.at_power_max_time += h;
    }
    // Cylinders held at their share keep it in later passes (their share is 1 then).
    Eigen::Vector4d target = v;
    for (int j = 0; j < 4; ++j) {
      if (share.scale(j) < 1.0) held[size_t(j)] = true;
      target(j) = share.scale(j) * v(j);
    }
    // Impulse lambda on the held cylinders only: W_SS lambda_S = target_S − v_S with
    // W = J_theta M^-1 J_theta the cylinder-space inverse mass.
    Eigen::Matrix4d M_inv;
    if (!detail::spd_inverse(model_->joint_dynamics().mass_matrix(q, payload_mass), M_inv)) return;
    Eigen::Matrix4d A = Eigen::Matrix4d::Identity();
    Eigen::Vector4d b = Eigen::Vector4d::Zero();
    for (int i = 0; i < 4; ++i) {
      if (!held[size_t(i)]) continue;
      b(i) = target(i) - v(i);
      for (int j = 0; j < 4; ++j)
        if (held[size_t(j)]) A(i, j) = dL(i) * M_inv(i, j) * dL(j);
    }
    Eigen::Vector4d lambda;
    if (!detail::spd_solve(A, b, lambda)) return;
    x.tail<4>() += M_inv * dL.cwiseProduct(lambda);
    impulse += lambda;
  }
}

EXCAPLAN_INLINE DisturbanceLog Plant::disturbance_at(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot,
                                                     const Eigen::Vector4d& u, double t) const noexcept {
  DisturbanceLog log;
  Vector8d x;
  x << q, qdot;
  rhs(x, u, t, payload_mass(), &log, nullptr);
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
                                                      const Eigen::Matrix4d& M, const Eigen::Vector4d& dL,
                                                      Eigen::Vector4d* damping) const noexcept {
  Eigen::Vector4d f = Eigen::Vector4d::Zero();
  if (!options_.end_stop.enabled) return f;
  const EndStopOptions& e = options_.end_stop;
  const Eigen::Vector4d lo = model_->limits().q_L_min(), hi = model_->limits().q_L_max();
  for (int j = 0; j < 4; ++j) {
    const double p_lo = lo(j) - L(j), p_hi = L(j) - hi(j);
    if (!(p_lo > 0.0) && !(p_hi > 0.0)) continue;
    const double m_eff = M(j, j) / (dL(j) * dL(j));
    const double c = 2.0 * e.damping_ratio * std::sqrt(e.stiffness * m_eff);
    if (damping != nullptr) (*damping)(j) = c;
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
                                    DisturbanceLog* log, StageInfo* info) const noexcept {
  const Eigen::Vector4d q = x.head<4>(), qd = x.tail<4>();
  const JointDynamics& jd = model_->joint_dynamics();
  const MassMatrixDerivatives<double> d = jd.mass_matrix_derivatives(q, payload_mass);
  Eigen::Matrix4d M_inv;
  // A mass matrix that is not positive definite comes from a non-finite state: NaN is what
  // the caller's finiteness check then reports.
  if (!detail::spd_inverse(d.M, M_inv)) M_inv.setConstant(std::numeric_limits<double>::quiet_NaN());
  const LinkageState<double> ls = model_->linkage().evaluate_angles(q);
  const Eigen::Vector4d& J = ls.dL_dtheta;  // diagonal of J_theta
  const Eigen::Vector4d qdot_L = J.cwiseProduct(qd);

  const Eigen::Vector4d f_fric = options_.friction ? friction_.force(qdot_L, u) : Eigen::Vector4d::Zero().eval();
  const Eigen::Vector4d f_stop = end_stop_force(ls.q_L, qdot_L, d.M, J, info != nullptr ? &info->stop_damping : nullptr);
  SoilForce soil;
  if (options_.soil) soil = soil_.evaluate(q, qd, terrain_, carried_volume());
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
  if (info != nullptr) {
    info->M_inv = M_inv;
    info->dL = J;
    info->qdot_L = qdot_L;
    if (soil.in_contact()) info->J_tip = tip_jacobian(model_->geometry(), q).topRows<2>();
    info->soil = soil;
  }
  return xdot;
}

EXCAPLAN_INLINE void Plant::spill_excess() noexcept {
  // In the soil the ground holds the load against the bucket up to its full volume; out of it
  // V_cap(theta) applies (the planners' V = min(V_swept, V_cap(theta_end))).
  const double cap = digging_ ? model_->parameters().bucket_capacity.volume_max : capacity();
  const double excess = payload_volume_ - cap;
  if (!(excess > 0.0)) return;
  payload_volume_ -= excess;
  // Off the profile's plane when the swing turns the tip's track more than half a bucket width
  // away from it (or behind the machine).
  const double psi = x_(0), w = model_->geometry().bucket_width;
  if (std::cos(psi) <= 0.0 || std::abs(tip_(0) * std::sin(psi)) > 0.5 * w) {
    ledger_.spilled_off_profile += excess;
    return;
  }
  // Ahead of the tip: the side away from the heel, where the bucket opens while it drags.
  const ChainPose<double> pose = chain_pose(model_->geometry(), Eigen::Vector4d(x_.head<4>()));
  const double ahead = pose.tip(0) >= pose.heel(0) ? 1.0 : -1.0;
  // The heap already there (soil above the committed surface within 3 m ahead) plus this
  // spill sets the length it spreads over, so that it stands no steeper than its repose angle.
  const double x0 = pose.tip(0), x3 = x0 + ahead * 3.0;
  const double heap = std::max(0.0, ahead * cut_.volume_between(terrain_, x0, x3));
  const double area = excess / w;
  const double length =
      std::max(options_.spill_spread, std::sqrt(2.0 * (heap + area) / std::tan(options_.spill_repose_angle)));
  cut_.deposit(x0, x0 + ahead * std::min(length, 3.0), area);
  ledger_.spilled += excess;
  if (!digging_) commit_cut();  // out of the soil the heap is part of the surface at once
}

EXCAPLAN_INLINE void Plant::update_terrain() noexcept {
  const Eigen::Vector2d tip = chain_pose(model_->geometry(), Eigen::Vector4d(x_.head<4>())).tip;
  if (options_.terrain_cut || options_.payload) {
    Eigen::Matrix2d segment;
    segment.col(0) = tip_;
    segment.col(1) = tip;
    // The bucket width turns the profile's areas into volumes (excavation_volume.hpp does the same).
    const double removed = cut_.cut(segment) * model_->geometry().bucket_width;
    ledger_.removed += removed;
    if (options_.payload) payload_volume_ += removed;
  }
  tip_ = tip;
  const bool below = surface_depth(tip) > 0.0;
  if (below) {
    digging_ = true;
  } else if (digging_) {
    digging_ = false;
    commit_cut();
  }
  spill_excess();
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
