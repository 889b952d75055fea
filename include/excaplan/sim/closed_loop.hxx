#pragma once
/// @file closed_loop.hxx
/// @brief Definitions of closed_loop.hpp (included by it in header-only mode; compiled by
///        src/sim/closed_loop.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/closed_loop.hpp"
#include "excaplan/detail/cholesky.hpp"

#include <algorithm>
#include <cstdio>

#include <chrono>
#include <cmath>
#include <vector>

namespace excaplan {

EXCAPLAN_INLINE double ClosedLoopStats::solve_ms_quantile(double q) const {
  if (mpc_solve_ms.empty()) return 0.0;
  std::vector<double> s = mpc_solve_ms;
  std::sort(s.begin(), s.end());
  const double pos = q * double(s.size() - 1);
  const std::size_t i = std::size_t(pos);
  const double f = pos - double(i);
  return i + 1 < s.size() ? s[i] * (1.0 - f) + s[i + 1] * f : s.back();
}

EXCAPLAN_INLINE double ClosedLoopStats::iterations_quantile(double q) const {
  if (mpc_iterations.empty()) return 0.0;
  std::vector<int> s = mpc_iterations;
  const auto k = static_cast<std::size_t>(std::clamp(q, 0.0, 1.0) * double(s.size() - 1) + 0.5);
  std::nth_element(s.begin(), s.begin() + static_cast<std::ptrdiff_t>(k), s.end());
  return s[k];
}

EXCAPLAN_INLINE void ClosedLoopStats::merge(const ClosedLoopStats& other) {
  mpc_solve_ms.insert(mpc_solve_ms.end(), other.mpc_solve_ms.begin(), other.mpc_solve_ms.end());
  mpc_iterations.insert(mpc_iterations.end(), other.mpc_iterations.begin(), other.mpc_iterations.end());
  max_violation.merge(other.max_violation);
  max_solver_violation.merge(other.max_solver_violation);
  max_applied_violation.merge(other.max_applied_violation);
  if (std::isnan(plan_exceeded_at)) plan_exceeded_at = other.plan_exceeded_at;
  if (std::isnan(applied_exceeded_at)) applied_exceeded_at = other.applied_exceeded_at;
  mpc_calls += other.mpc_calls;
  mpc_not_solved += other.mpc_not_solved;
  filtered_plans += other.filtered_plans;
  filtered_stages += other.filtered_stages;
  infeasible_stages += other.infeasible_stages;
  max_filter_change = std::max(max_filter_change, other.max_filter_change);
  mpc_unusable += other.mpc_unusable;
  plant_steps += other.plant_steps;
  saturated_steps += other.saturated_steps;
  flow_limited_time += other.flow_limited_time;
  tip_square_error_sum += other.tip_square_error_sum;
  tip_samples += other.tip_samples;
  observer_error_square_sum += other.observer_error_square_sum;
  disturbance_square_sum += other.disturbance_square_sum;
  simulated_time += other.simulated_time;
  wall_time += other.wall_time;
  plant_failures += other.plant_failures;
}

EXCAPLAN_INLINE std::string ClosedLoopStats::limit_report(double tolerance) const {
  const auto worst = [](const local::FamilyViolation& v, std::string& family) {
    double w = -1.0;
    for (int f = 0; f < local::kConstraintFamilies; ++f) {
      const auto fam = static_cast<local::ConstraintFamily>(f);
      if (v[fam] > w) {
        w = v[fam];
        family = local::to_string(fam);
      }
    }
    return w;
  };
  const auto percent = [](double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.2f %%", 100.0 * v);
    return std::string(buf);
  };
  const auto time = [](double t) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.3f s", t);
    return std::string(buf);
  };
  std::string out, family;
  const double plan = worst(max_violation, family);
  if (plan > tolerance)
    out += "local plans exceeded " + family + " by " + percent(plan) + " (first at t = " + time(plan_exceeded_at) + ")";
  const double applied = worst(max_applied_violation, family);
  if (applied > tolerance) {
    if (!out.empty()) out += "; ";
    out += "the applied input and state exceeded " + family + " by " + percent(applied) + " (first at t = " +
           time(applied_exceeded_at) + ")";
  }
  if (!out.empty() && infeasible_stages > 0)
    out += "; " + std::to_string(infeasible_stages) +
           " plan stages had no input within the limits (a load beyond what the cylinders can hold, or a start "
           "outside the limits)";
  return out;
}

EXCAPLAN_INLINE double ClosedLoopStats::solve_ms_mean() const {
  double sum = 0.0;
  for (double v : mpc_solve_ms) sum += v;
  return mpc_solve_ms.empty() ? 0.0 : sum / double(mpc_solve_ms.size());
}

EXCAPLAN_INLINE double ClosedLoopStats::solve_ms_max() const {
  return mpc_solve_ms.empty() ? 0.0 : *std::max_element(mpc_solve_ms.begin(), mpc_solve_ms.end());
}

EXCAPLAN_INLINE ClosedLoop::ClosedLoop(const Model& model, Plant& plant, const local::Reference& reference,
                                       const Options& options)
    : model_(&model), plant_(&plant), reference_(&reference), options_(checked(options)),
      controller_(model, controller_options(options_)), constraints_(model.limits()) {
  controller_.set_reference(reference);
  restart(plant.time());
}

EXCAPLAN_INLINE void ClosedLoop::restart(double t) {
  const Vector8d& x = plant_->measured_state();
  ControllerInput in;
  in.t = t;
  in.q_theta = x.head<4>();
  in.qdot_theta = x.tail<4>();
  in.payload_mass = controller_payload();
  controller_.reset(in);
  u_applied_.setZero();
  t_ = t;
  t_restart_ = t;
  steps_ = 0;
}

EXCAPLAN_INLINE bool ClosedLoop::run(double t_end, ClosedLoopStats& stats, std::vector<ClosedLoopSample>* log,
                                     const ClosedLoopStopTest& stop) {
  using Clock = std::chrono::steady_clock;
  const auto wall_start = Clock::now();
  const double t_begin = t_;
  const int log_every = std::max(1, options_.log_every);
  if (log) log->reserve(log->size() + std::size_t((t_end - t_) / options_.dt_plant / log_every) + 2);

  ControllerOutput& out = out_;
  bool stopped = false;
  while (!stopped && t_ < t_end - 0.5 * options_.dt_plant) {
    // The controller: the observer to this sample (with the input of the step just taken),
    // the MPC when due, the reference, the FL-PID command.
    const Vector8d measured = plant_->measured_state();
    ControllerInput in;
    in.t = t_;
    in.q_theta = measured.head<4>();
    in.qdot_theta = measured.tail<4>();
    in.u_applied = u_applied_;
    in.payload_mass = controller_payload();
    controller_.update(in, out);
    const Vector8d& x_L = out.x_L;
    const Eigen::Vector4d& dh = out.disturbance_estimate;

    double solve_ms = -1.0;
    if (out.replanned && out.plan) {
      const local::LocalPlan& p = *out.plan;
      solve_ms = 1e3 * p.solve_time;
      stats.mpc_solve_ms.push_back(solve_ms);
      ++stats.mpc_calls;
      stats.mpc_iterations.push_back(p.iterations);
      if (p.status != solver::Status::solved) ++stats.mpc_not_solved;
      if (!p.usable()) {
        ++stats.mpc_unusable;  // the controller keeps tracking the previous plan
      } else {
        stats.max_violation.merge(p.violation);
        stats.max_solver_violation.merge(p.solver_violation);
        if (p.violation.max() > kLimitTolerance && std::isnan(stats.plan_exceeded_at)) stats.plan_exceeded_at = t_;
        if (p.filtered_stages > 0) ++stats.filtered_plans;
        stats.filtered_stages += p.filtered_stages;
        stats.infeasible_stages += p.infeasible_stages;
        stats.max_filter_change = std::max(stats.max_filter_change, p.filter_max_change);
      }
    }

    const Vector8d x_true = plant_->state();
    const PlantStepResult r = plant_->step(out.u, options_.dt_plant);
    u_applied_ = r.actuator_force();  // measured, as pressures would be; reaches the observer with the next update()
    {
      local::FamilyViolation applied;
      constraints_.report_stage(x_L, r.u_applied, true, true, applied);
      stats.max_applied_violation.merge(applied);
      if (applied.max() > kLimitTolerance && std::isnan(stats.applied_exceeded_at)) stats.applied_exceeded_at = t_;
    }
    if (!r.ok()) ++stats.plant_failures;
    const DisturbanceLog& truth = plant_->true_disturbance();
    const Eigen::Vector4d d = nominal_disturbance(x_true, truth, r.u_applied, in.payload_mass);

    // Statistics against the global reference and the true disturbance.
    const local::ReferencePoint g = reference_->evaluate(t_);
    const Eigen::Vector4d q_global = model_->joint_angles(g.q);
    const Eigen::Vector3d tip_global = tip_position_base(model_->geometry(), q_global);
    const Eigen::Vector3d tip = tip_position_base(model_->geometry(), Eigen::Vector4d(x_true.head<4>()));
    stats.tip_square_error_sum += (tip - tip_global).squaredNorm();
    ++stats.tip_samples;
    if (t_ - t_restart_ >= options_.observer_warmup) {
      // The pumps' cut is in the measured actuator force, so it is not the observer's to estimate.
      const Eigen::Vector4d to_estimate = d - truth.pump;
      stats.observer_error_square_sum += (dh - to_estimate).squaredNorm();
      stats.disturbance_square_sum += to_estimate.squaredNorm();
    }
    ++stats.plant_steps;
    if (r.saturated) ++stats.saturated_steps;
    stats.flow_limited_time += r.flow_limited_time;

    if (log && steps_ % log_every == 0) {
      ClosedLoopSample s;
      s.t = t_;
      s.q_theta = x_true.head<4>();
      s.qdot_theta = x_true.tail<4>();
      s.q_L = x_L.head<4>();
      s.qdot_L = x_L.tail<4>();
      s.u = r.u_applied;
      s.d = d;
      s.dh = dh;
      s.q_L_global = g.q;
      CylinderReference cref;
      controller_.interpolator().cylinder(t_, cref);
      s.q_L_local = cref.q_L;
      s.tip = tip;
      s.tip_global = tip_global;
      s.power = r.u_applied.dot(x_L.tail<4>());
      s.flow = constraints_.flows(x_L.tail<4>());
      s.payload_kg = truth.payload_mass;
      s.mpc_solve_ms = solve_ms;
      s.saturated = r.saturated;
      log->push_back(s);
    }
    if (stop) {
      ClosedLoopProbe probe;
      probe.t = t_;
      probe.q_theta = measured.head<4>();
      probe.q_theta_reference = q_global;
      probe.tip = tip_position_base(model_->geometry(), probe.q_theta);
      probe.tip_reference = tip_global;
      stopped = stop(probe);
    }
    t_ += options_.dt_plant;
    ++steps_;
  }
  stats.simulated_time += t_ - t_begin;
  stats.wall_time += std::chrono::duration<double>(Clock::now() - wall_start).count();
  return stopped;
}

EXCAPLAN_INLINE ClosedLoop::Options ClosedLoop::checked(const Options& o) {
  if (!(std::isfinite(o.dt_plant) && o.dt_plant > 0.0)) detail::raise("ClosedLoop: dt_plant must be positive");
  if (!(std::isfinite(o.dt_mpc) && o.dt_mpc >= o.dt_plant)) detail::raise("ClosedLoop: dt_mpc must be >= dt_plant");
  const double ratio = o.dt_mpc / o.dt_plant;
  if (std::abs(ratio - std::round(ratio)) > 1e-9 * ratio)
    detail::raise("ClosedLoop: dt_mpc must be a whole multiple of dt_plant");
  return o;
}

EXCAPLAN_INLINE MotionControllerOptions ClosedLoop::controller_options(const Options& o) {
  MotionControllerOptions c;
  c.dt = o.dt_plant;
  c.dt_mpc = o.dt_mpc;
  c.local = o.local;
  c.observer = o.observer;
  c.controller = o.controller;
  c.use_observer = o.use_observer;
  return c;
}

EXCAPLAN_INLINE Eigen::Vector4d ClosedLoop::nominal_disturbance(const Vector8d& x, const DisturbanceLog& truth,
                                                                const Eigen::Vector4d& u,
                                                                double model_payload) const noexcept {
  if (truth.payload_mass == model_payload) return truth.total;
  const Eigen::Vector4d q = x.head<4>(), qd = x.tail<4>();
  const JointDynamics& dyn = model_->joint_dynamics();
  const Eigen::Vector4d Jt_u = model_->linkage().evaluate_angles(q).dL_dtheta.cwiseProduct(u);
  const MassMatrixDerivatives<double> dp = dyn.mass_matrix_derivatives(q, truth.payload_mass);
  const Eigen::Vector4d rhs = Jt_u + truth.total - JointDynamics::nonlinear_effects_from(dp, qd);
  Eigen::Vector4d qdd;
  if (!detail::spd_solve(dp.M, rhs, qdd)) return truth.total;
  const MassMatrixDerivatives<double> d0 = dyn.mass_matrix_derivatives(q, model_payload);
  return d0.M * qdd + JointDynamics::nonlinear_effects_from(d0, qd) - Jt_u;
}

}  // namespace excaplan
