#pragma once
/// @file local_planner.hxx
/// @brief Definitions of local_planner.hpp: included by it in header-only mode, compiled into
///        excaplan::compiled by src/local/local_planner.cpp otherwise.

#include "excaplan/local/local_planner.hpp"

namespace excaplan::local {

EXCAPLAN_INLINE const LocalPlan& LocalPlanner::plan(double t, const Vector8d& x_in, const Eigen::Vector4d& delta_in, double payload_mass) noexcept {
  const auto start = Clock::now();
  // Copies: the caller may pass a state of the plan that this call overwrites.
  const Vector8d x_measured = x_in;
  const Eigen::Vector4d delta_hat_L = delta_in;
  if (!std::isfinite(t) || !excaplan::detail::all_finite(x_measured) ||
      !excaplan::detail::all_finite(delta_hat_L) || !(std::isfinite(payload_mass) && payload_mass >= 0.0))
    return reject(start, t, x_measured, delta_hat_L, payload_mass);

  // Reference samples x_r,k = x_r(t + k dt), and the feed-forward of v.
  const int n = options_.horizon;
  const bool feedforward = options_.use_reference_acceleration && reference_->has_acceleration();
  for (int k = 0; k <= n; ++k) {
    const ReferencePoint r = reference_->evaluate(t + k * options_.dt);
    if (!excaplan::detail::all_finite(r.q) || !excaplan::detail::all_finite(r.qdot) ||
        (feedforward && k < n && !excaplan::detail::all_finite(r.qddot)))
      return reject(start, t, x_measured, delta_hat_L, payload_mass);
    Vector8d& xr = problem_.reference_state(k);
    xr.head<4>() = r.q;
    xr.tail<4>() = r.qdot;
    if (k < n) problem_.reference_acceleration(k) = feedforward ? r.qddot : Eigen::Vector4d::Zero();
  }

  // Warm start: shift by the elapsed steps, or start cold.
  int steps = 0;
  bool warm = false;
  if (has_solution_) {
    const double s = std::round((t - t_previous_) / options_.dt);
    if (s >= 0.0 && s <= static_cast<double>(options_.max_shift_steps)) {
      warm = true;
      steps = static_cast<int>(s);
    }
  }
  if (warm) {
    for (int i = 0; i < steps; ++i) {
      solver_.shift();
      problem_.shift_cache();
    }
  } else {
    // The cold options first: reset() sets every penalty to their initial one. Both option
    // sets were validated by the constructor: set_options() cannot throw here.
    solver_.set_options(cold_options_);
    solver_.reset();
    for (int k = 0; k < n; ++k) initial_inputs_.col(k) = problem_.reference_acceleration(k);
    solver_.set_initial_inputs(initial_inputs_);
  }

  // Reused constraint Jacobians (AlDdpOptions::jacobian_reuse_tolerance) belong to the
  // model with the payload they were computed with.
  if (payload_mass != problem_.payload_mass()) solver_.invalidate_jacobians();
  problem_.set_disturbance(delta_hat_L, payload_mass);
  problem_.set_initial_state(x_measured);
  // Penalties raised by a solve that stopped early are a transient's, not this problem's.
  if (warm && plan_.status != solver::Status::solved) solver_.reset_penalties();
  const Solver::Result info = solver_.solve(x_measured);
  if (!warm) solver_.set_options(warm_options_);

  LocalPlan& p = plan_;
  p.status = info.status;
  p.t0 = t;
  p.iterations = info.iterations;
  p.outer_iterations = info.outer_iterations;
  p.polish_steps = info.polish_steps;
  p.rollouts = info.rollouts;
  p.cost = info.cost;
  p.warm_started = warm;
  p.shifted_steps = steps;
  p.solver_violation = solver_violation();
  if (options_.feasibility_filter) {
    filter(x_measured, p);
  } else {
    const auto& xs = solver_.states();
    const auto& vs = solver_.inputs();
    for (int k = 0; k <= n; ++k) p.states[static_cast<std::size_t>(k)] = xs[static_cast<std::size_t>(k)];
    for (int k = 0; k < n; ++k) {
      const auto s = static_cast<std::size_t>(k);
      p.v[s] = vs[s];
      p.u[s] = problem_.feedback_linearization(p.states[s], p.v[s]);
    }
    p.filtered_stages = p.infeasible_stages = 0;
    p.filter_max_change = 0.0;
  }
  if (!plan_finite(p)) {
    hold(x_measured.head<4>(), delta_hat_L, payload_mass);
    p.status = solver::Status::numerical_error;
  }
  report(p);
  // The solver flags as `infeasible` a solve whose only violation is in the stage-0 rows fixed
  // by x0, measured with the smoothed flows (an upper bound). When the exact formulas find
  // x0 and the solver's own plan within tolerance, the start was feasible after all. The
  // filtered plan does not count: a solve the filter had to repair did not converge.
  const double tol = options_.solver.constraint_tolerance;
  if (p.status == solver::Status::infeasible && p.solver_violation.max() <= tol && p.initial_violation.max() <= tol)
    p.status = solver::Status::solved;
  // After a numerical failure the stored trajectory is no warm start worth keeping.
  has_solution_ = p.status != solver::Status::numerical_error;
  has_plan_ = true;
  t_previous_ = t;
  p.solve_time = seconds_since(start);
  return p;
}

EXCAPLAN_INLINE void LocalPlanner::reset() noexcept {
  has_solution_ = false;
  solver_.reset();
}

EXCAPLAN_INLINE auto LocalPlanner::checked(const Options& o) -> const Options& {
  if (o.horizon < 1) excaplan::detail::raise("LocalPlannerOptions::horizon must be >= 1");
  if (!(std::isfinite(o.dt) && o.dt > 0.0)) excaplan::detail::raise("LocalPlannerOptions::dt must be > 0");
  if (o.max_iterations < 1) excaplan::detail::raise("LocalPlannerOptions::max_iterations must be >= 1");
  if (!(std::isfinite(o.max_time) && o.max_time >= 0.0))
    excaplan::detail::raise("LocalPlannerOptions::max_time must be >= 0");
  if (o.max_shift_steps < 0) excaplan::detail::raise("LocalPlannerOptions::max_shift_steps must be >= 0");
  if (o.cold_start_max_iterations < 1)
    excaplan::detail::raise("LocalPlannerOptions::cold_start_max_iterations must be >= 1");
  if (!(std::isfinite(o.cold_start_max_time) && o.cold_start_max_time >= 0.0))
    excaplan::detail::raise("LocalPlannerOptions::cold_start_max_time must be >= 0");
  if (o.cold_start_inner_iterations < 1)
    excaplan::detail::raise("LocalPlannerOptions::cold_start_inner_iterations must be >= 1");
  solver::detail::validate(solver_options(o));
  solver::detail::validate(cold_solver_options(o));
  return o;
}

EXCAPLAN_INLINE solver::AlDdpOptions LocalPlanner::cold_solver_options(const Options& o) {
  solver::AlDdpOptions s = o.solver;
  s.max_iterations = o.cold_start_max_iterations;
  s.max_time = o.max_time == 0.0 ? 0.0 : o.cold_start_max_time;
  s.inner_iterations = o.cold_start_inner_iterations;
  return s;
}

EXCAPLAN_INLINE solver::AlDdpOptions LocalPlanner::solver_options(const Options& o) {
  solver::AlDdpOptions s = o.solver;
  s.max_iterations = o.max_iterations;
  s.max_time = o.max_time;
  return s;
}

EXCAPLAN_INLINE bool LocalPlanner::plan_finite(const LocalPlan& p) noexcept {
  for (const auto& x : p.states)
    if (!excaplan::detail::all_finite(x)) return false;
  for (std::size_t k = 0; k < p.v.size(); ++k)
    if (!excaplan::detail::all_finite(p.v[k]) || !excaplan::detail::all_finite(p.u[k])) return false;
  return true;
}

EXCAPLAN_INLINE void LocalPlanner::filter(const Vector8d& x0, LocalPlan& p) const noexcept {
  const auto& xs = solver_.states();
  const auto& vs = solver_.inputs();
  const auto& K = solver_.feedback_gains();
  const int n = options_.horizon;
  Vector8d x = x0;
  Eigen::Matrix4d M;
  Eigen::Vector4d h, v;
  double cost = 0.0;
  p.filtered_stages = p.infeasible_stages = 0;
  p.filter_max_change = 0.0;
  for (int k = 0; k < n; ++k) {
    const auto s = static_cast<std::size_t>(k);
    const Eigen::Vector4d v_des = vs[s] + K[s] * (x - xs[s]);
    problem_.feedback_linearization_terms(x, M, h);
    const FeasibilityFilter::StageResult r = filter_.project(x, M, h, v_des, v);
    p.filtered_stages += r.changed ? 1 : 0;
    if (r.changed) p.filter_max_change = std::max(p.filter_max_change, (v - v_des).cwiseAbs().maxCoeff());
    p.infeasible_stages += r.feasible ? 0 : 1;
    p.states[s] = x;
    p.v[s] = v;
    p.u[s] = M * v + h;
    cost += problem_.stage_cost(k, x, v);
    Vector8d next;
    problem_.dynamics(k, x, v, next);
    x = next;
  }
  p.states[static_cast<std::size_t>(n)] = x;
  p.cost = cost + problem_.terminal_cost(x);
}

namespace detail {

/// Largest violation per family of eq. (10) along states x_0..x_N with inputs u_at(k): force
/// and power at k = 0..N-1, strokes and flows at k = 1..N (x_0 is the measurement).
template <class States, class InputAt>
FamilyViolation trajectory_violation(const PhysicalConstraints& c, const States& xs, int n, InputAt u_at) noexcept {
  FamilyViolation out;
  for (int k = 0; k < n; ++k) c.report_stage(xs[static_cast<std::size_t>(k)], u_at(k), true, k > 0, out);
  PhysicalConstraints::TerminalVector cN;
  c.terminal_values(xs[static_cast<std::size_t>(n)], false, cN);
  for (int i = 0; i < ConstraintIndex::terminal_count; ++i) out.include(ConstraintIndex::terminal_family(i), cN(i));
  return out;
}

}  // namespace detail

EXCAPLAN_INLINE FamilyViolation LocalPlanner::solver_violation() const noexcept {
  const auto& xs = solver_.states();
  const auto& vs = solver_.inputs();
  return detail::trajectory_violation(problem_.constraints(), xs, options_.horizon, [&](int k) {
    const auto s = static_cast<std::size_t>(k);
    return problem_.feedback_linearization(xs[s], vs[s]);
  });
}

EXCAPLAN_INLINE void LocalPlanner::report(LocalPlan& p) const noexcept {
  const PhysicalConstraints& c = problem_.constraints();
  p.violation = detail::trajectory_violation(c, p.states, p.horizon(),
                                             [&](int k) { return p.u[static_cast<std::size_t>(k)]; });
  p.initial_violation = FamilyViolation{};
  c.report_stage(p.states.front(), p.u.front(), false, true, p.initial_violation);
}

EXCAPLAN_INLINE void LocalPlanner::hold(const Eigen::Vector4d& q, const Eigen::Vector4d& delta, double payload_mass) noexcept {
  Vector8d x = Vector8d::Zero();
  x.head<4>() = q;
  const Eigen::Vector4d d = excaplan::detail::all_finite(delta) ? delta : Eigen::Vector4d::Zero();
  const double m = std::isfinite(payload_mass) && payload_mass >= 0.0 ? payload_mass : 0.0;
  const Eigen::Vector4d qc = problem_.clamped(q);
  Eigen::Vector4d u = model_->cylinder_dynamics().inverse_dynamics(qc, Eigen::Vector4d::Zero(),
                                                                    Eigen::Vector4d::Zero(), m) - d;
  if (!excaplan::detail::all_finite(u)) u.setZero();
  for (auto& s : plan_.states) s = x;
  for (auto& v : plan_.v) v.setZero();
  for (auto& w : plan_.u) w = u;
}

EXCAPLAN_INLINE const LocalPlan& LocalPlanner::reject(Clock::time_point start, double t, const Vector8d& x, const Eigen::Vector4d& delta, double payload_mass) noexcept {
  LocalPlan& p = plan_;
  if (!has_plan_) {
    // Hold the measured position, else the reference's, else mid-stroke.
    Eigen::Vector4d q = x.head<4>();
    if (!excaplan::detail::all_finite(q)) {
      const ReferencePoint r = reference_->evaluate(std::isfinite(t) ? t : 0.0);
      q = r.q;
    }
    if (!excaplan::detail::all_finite(q)) {
      const Limits& l = model_->limits();
      q << 0.0, 0.5 * (l.cylinder_length_min + l.cylinder_length_max);
    }
    hold(q, delta, payload_mass);
    p.t0 = std::isfinite(t) ? t : 0.0;
    report(p);
    p.cost = 0.0;
    p.warm_started = false;
    p.shifted_steps = 0;
    has_plan_ = true;
  }
  p.status = solver::Status::invalid_input;
  p.iterations = 0;
  p.outer_iterations = 0;
  p.polish_steps = 0;
  p.rollouts = 0;
  p.solve_time = seconds_since(start);
  return p;
}

}  // namespace excaplan::local
