#pragma once
/// @file closed_loop.hxx
/// @brief Definitions of closed_loop.hpp (included by it in header-only mode; compiled by
///        src/sim/closed_loop.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/closed_loop.hpp"

#include <algorithm>
#include <cstdio>

#include <algorithm>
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
      planner_(model, reference, planner_options(options_)), observer_(model, options_.observer),
      controller_(model, options_.controller), interpolator_(model.linkage(), options_.local.horizon + 1),
      constraints_(model.limits()) {
  knots_.resize(8, options_.local.horizon + 1);
  inputs_.resize(4, options_.local.horizon);
  restart(plant.time());
}

EXCAPLAN_INLINE void ClosedLoop::restart(double t) {
  const Vector8d& x = plant_->measured_state();
  observer_.reset(x.head<4>(), x.tail<4>());
  controller_.reset();
  planner_.reset();
  interpolator_.clear();
  t_ = t;
  t_restart_ = t;
  steps_ = 0;
}

EXCAPLAN_INLINE void ClosedLoop::run(double t_end, ClosedLoopStats& stats, std::vector<ClosedLoopSample>* log) {
  using Clock = std::chrono::steady_clock;
  const auto wall_start = Clock::now();
  const double t_begin = t_;
  const int mpc_every = std::max(1, int(std::lround(options_.dt_mpc / options_.dt_plant)));
  const int log_every = std::max(1, options_.log_every);
  if (log) log->reserve(log->size() + std::size_t((t_end - t_) / options_.dt_plant / log_every) + 2);

  while (t_ < t_end - 0.5 * options_.dt_plant) {
    const Vector8d measured = plant_->measured_state();
    const Eigen::Vector4d q = measured.head<4>(), qd = measured.tail<4>();
    const LinkageState<double> ls = model_->linkage().evaluate_angles(q);
    Vector8d x_L;
    x_L << ls.q_L, ls.dL_dtheta.cwiseProduct(qd);
    const Eigen::Vector4d dh = options_.use_observer ? observer_.estimate() : Eigen::Vector4d::Zero();

    double solve_ms = -1.0;
    if (steps_ % mpc_every == 0) {
      const Eigen::Vector4d dh_L = ls.dtheta_dL().cwiseProduct(dh);  // Delta_hat_L = J_L^T Delta_hat
      const local::LocalPlan& p = planner_.plan(t_, x_L, dh_L);
      solve_ms = 1e3 * p.solve_time;
      stats.mpc_solve_ms.push_back(solve_ms);
      ++stats.mpc_calls;
      stats.mpc_iterations.push_back(p.iterations);
      if (p.status != solver::Status::solved) ++stats.mpc_not_solved;
      if (!p.usable()) {
        ++stats.mpc_unusable;  // keep tracking the previous plan
      } else {
        stats.max_violation.merge(p.violation);
        stats.max_solver_violation.merge(p.solver_violation);
        if (p.violation.max() > kLimitTolerance && std::isnan(stats.plan_exceeded_at)) stats.plan_exceeded_at = t_;
        if (p.filtered_stages > 0) ++stats.filtered_plans;
        stats.filtered_stages += p.filtered_stages;
        stats.infeasible_stages += p.infeasible_stages;
        stats.max_filter_change = std::max(stats.max_filter_change, p.filter_max_change);
        for (int k = 0; k <= p.horizon(); ++k) knots_.col(k) = p.states[std::size_t(k)];
        for (int k = 0; k < p.horizon(); ++k) inputs_.col(k) = p.v[std::size_t(k)];
        interpolator_.set_plan(p.t0, p.dt, knots_, inputs_);
      }
    }

    JointReference ref;
    const ReferenceStatus rs = interpolator_.joint(t_, ref);
    if (rs == ReferenceStatus::empty) {  // no plan yet: hold still
      ref.q = q;
      ref.qdot.setZero();
      ref.qddot.setZero();
    }
    const ControlOutput c = controller_.compute(q, qd, ref, dh, options_.dt_plant);
    const Vector8d x_true = plant_->state();
    const PlantStepResult r = plant_->step(c.u, options_.dt_plant);
    {
      local::FamilyViolation applied;
      constraints_.report_stage(x_L, r.u_applied, true, true, applied);
      stats.max_applied_violation.merge(applied);
      if (applied.max() > kLimitTolerance && std::isnan(stats.applied_exceeded_at)) stats.applied_exceeded_at = t_;
    }
    if (!r.ok()) ++stats.plant_failures;
    const DisturbanceLog& truth = plant_->true_disturbance();
    const Eigen::Vector4d d = nominal_disturbance(x_true, truth, r.u_applied);

    const Vector8d& next = plant_->measured_state();
    observer_.update(next.head<4>(), next.tail<4>(), r.u_applied, options_.dt_plant);

    // Statistics against the global reference and the true disturbance.
    const local::ReferencePoint g = reference_->evaluate(t_);
    const Eigen::Vector3d tip_global = tip_position_base(model_->geometry(), model_->joint_angles(g.q));
    const Eigen::Vector3d tip = tip_position_base(model_->geometry(), Eigen::Vector4d(x_true.head<4>()));
    stats.tip_square_error_sum += (tip - tip_global).squaredNorm();
    ++stats.tip_samples;
    if (t_ - t_restart_ >= options_.observer_warmup) {
      stats.observer_error_square_sum += (dh - d).squaredNorm();
      stats.disturbance_square_sum += d.squaredNorm();
    }
    ++stats.plant_steps;
    if (r.saturated) ++stats.saturated_steps;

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
      interpolator_.cylinder(t_, cref);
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
    t_ += options_.dt_plant;
    ++steps_;
  }
  stats.simulated_time += t_ - t_begin;
  stats.wall_time += std::chrono::duration<double>(Clock::now() - wall_start).count();
}

EXCAPLAN_INLINE ClosedLoop::Options ClosedLoop::checked(const Options& o) {
  if (!(std::isfinite(o.dt_plant) && o.dt_plant > 0.0)) detail::raise("ClosedLoop: dt_plant must be positive");
  if (!(std::isfinite(o.dt_mpc) && o.dt_mpc >= o.dt_plant)) detail::raise("ClosedLoop: dt_mpc must be >= dt_plant");
  const double ratio = o.dt_mpc / o.dt_plant;
  if (std::abs(ratio - std::round(ratio)) > 1e-9 * ratio)
    detail::raise("ClosedLoop: dt_mpc must be a whole multiple of dt_plant");
  return o;
}

EXCAPLAN_INLINE local::LocalPlannerOptions ClosedLoop::planner_options(const Options& o) {
  local::LocalPlannerOptions l = o.local;
  l.dt = o.dt_mpc;
  return l;
}

EXCAPLAN_INLINE Eigen::Vector4d ClosedLoop::nominal_disturbance(const Vector8d& x, const DisturbanceLog& truth,
                                                                const Eigen::Vector4d& u) const noexcept {
  if (truth.payload_mass <= 0.0) return truth.total;
  const Eigen::Vector4d q = x.head<4>(), qd = x.tail<4>();
  const JointDynamics& dyn = model_->joint_dynamics();
  const Eigen::Vector4d Jt_u = model_->linkage().evaluate_angles(q).dL_dtheta.cwiseProduct(u);
  const MassMatrixDerivatives<double> dp = dyn.mass_matrix_derivatives(q, truth.payload_mass);
  const Eigen::Vector4d qdd = dp.M.ldlt().solve(Jt_u + truth.total - JointDynamics::nonlinear_effects_from(dp, qd));
  const MassMatrixDerivatives<double> d0 = dyn.mass_matrix_derivatives(q, 0.0);
  return d0.M * qdd + JointDynamics::nonlinear_effects_from(d0, qd) - Jt_u;
}

}  // namespace excaplan
