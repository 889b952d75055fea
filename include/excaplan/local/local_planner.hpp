#pragma once
/// @file local_planner.hpp
/// @brief The local planner of section IV (docs/design.md, eqs. (12)-(14)): feedback-linearised MPC
///        (eq. 14) solved by augmented-Lagrangian DDP, warm-started by shifting, every 20 ms.
///
/// Usage:
/// @code
///   excaplan::Model model;
///   excaplan::local::SampledReference ref(t0, 0.01, q, qdot);     // or the global planner's
///   excaplan::local::LocalPlanner planner(model, ref);
///   // every 20 ms, in the real-time loop:
///   const excaplan::local::LocalPlan& p = planner.plan(t, x_L, delta_hat_L, payload_mass);
///   if (p.usable()) controller.track(p);   // states, v, u over the next second
/// @endcode

#include "excaplan/common.hpp"
#include "excaplan/local/constraints.hpp"
#include "excaplan/local/feasibility_filter.hpp"
#include "excaplan/local/mpc_problem.hpp"
#include "excaplan/local/reference.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/solver/al_ddp.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <limits>

namespace excaplan::local {

/// @brief Solver settings of the local planner: the AlDdp defaults, tuned for a warm-started
///        MPC whose constraints are normalised to order one.
inline solver::AlDdpOptions default_mpc_solver_options() noexcept {
  solver::AlDdpOptions o;
  o.max_iterations = 15;
  o.max_time = 5e-3;
  // Short inner loops: a warm start mostly needs one step, and the multipliers should move
  // early when the active set changes.
  o.inner_iterations = 4;
  // Normalised: 1e-6 of a limit (about 1 N of force, 2 um of stroke). The active-set polish
  // reaches it in the steps where limits bind; the augmented Lagrangian alone crawls there.
  o.constraint_tolerance = 1e-6;
  // An MPC re-solves 20 ms later: polishing the cost beyond 1e-6 relative only buys zig-zag
  // iterations between two active sets (docs/design.md, Solver settings).
  o.cost_tolerance = 1e-6;
  // Penalties start low and grow only where a violation does not fall. Started at 1000, the
  // inner problems were stiff and the stall test gave up on limits it would have met: the deep
  // replay solved 55 % against 76 % at 10, and of 240 random recovery cold starts 74 ended
  // infeasible against 1 (with cold_start_inner_iterations; docs/design.md, Solver settings).
  // They are capped: warm starts keep them, and a constraint that was pushed to 1e8 and then
  // leaves the active set makes every later step that touches it tiny.
  o.initial_penalty = 10.0;
  o.penalty_max = 1e6;
  // Keep the curvature of constraints within 1 % of their limit in the model: the normalised
  // constraints of eq. (10) sit that close to their kink for long stretches of a flow-limited
  // move, and a model that ignores them steps far across.
  o.active_set_margin = 1e-2;
  // The model Jacobian is most of an iteration's cost (about 3 us a stage); a stage that moved
  // by less than 1 mm (m, m/s, m/s^2) since its last evaluation reuses it. Constraint values
  // stay exact, and the feasibility filter makes the returned plan exact in any case
  // (docs/design.md, Solver settings).
  o.jacobian_reuse_tolerance = 1e-3;
  // A multiplier left on a limit the shifted start is 2 % inside is stale. On five recordings
  // of bench_mpc's deep replay (no time budget) dropping them converged +0.2 to +15 points
  // more of the solves (docs/design.md, Stale multipliers).
  o.stale_multiplier_margin = 0.02;
  return o;
}

/// @brief Settings of LocalPlanner. An aggregate: set what you need.
struct LocalPlannerOptions {
  int horizon = 50;    ///< N (docs/design.md, eqs. (12)-(14))
  double dt = 0.02;    ///< step of the plan and of the reference samples, s
  MpcWeights weights{};  ///< cost weights of eq. (14), see MpcWeights
  /// @brief Centre the input cost on the reference acceleration, ||v - qddot_r||_R (exact
  ///        tracking of a feasible reference); false gives ||v||_R as printed in eq. (14).
  bool use_reference_acceleration = true;
  double flow_smoothing = PhysicalConstraints::kDefaultFlowSmoothing;  ///< eps of eq. (10d)'s smax
  double model_margin = 0.05;  ///< m beyond the strokes where the model stops following q_L
  /// @brief Iteration budget of one solve (backward passes); overrides solver.max_iterations.
  ///        A warm start needs 2-4 iterations; after an active-set change more, and the
  ///        feasibility filter removes what a truncated solve leaves violated, so the budget
  ///        bounds the worst case rather than the quality (docs/design.md, Solver settings).
  int max_iterations = 15;
  /// @brief Wall-clock budget of one solve, s (0 = none); overrides solver.max_time.
  double max_time = 5e-3;
  /// @brief Budgets of a cold start (the first call, after reset(), a time jump or a failure):
  ///        the multipliers start from zero then and need more outer iterations. It must end
  ///        solved, not truncated, since every warm start inherits it (with force and flow
  ///        limits binding from the first step it takes 8-48 iterations in bench_mpc's
  ///        recovery cases); it happens once per new reference, within one MPC period.
  int cold_start_max_iterations = 200;
  double cold_start_max_time = 20e-3;
  /// @brief Inner iterations between multiplier updates in a cold start (overrides
  ///        solver.inner_iterations for it): without multipliers, updating after every few
  ///        steps only adds outer iterations (random recovery starts: a median of 13 iterations
  ///        against 17 with the warm starts' 4).
  int cold_start_inner_iterations = 10;
  /// @brief A call up to this many steps after the previous one is warm-started by shifting;
  ///        a longer gap, or a call earlier than the previous, starts cold.
  int max_shift_steps = 5;
  /// @brief Pass every plan through the FeasibilityFilter (feasibility_filter.hpp): the
  ///        returned v_k are the solver's, moved as little as possible onto the exact limits of
  ///        eq. (10). Off returns the solver's best iterate as it is.
  bool feasibility_filter = true;
  /// @brief Remaining solver settings (see default_mpc_solver_options()).
  solver::AlDdpOptions solver = default_mpc_solver_options();
};

/// @brief A state and virtual input of a plan at an arbitrary time.
struct PlanSample {
  Vector8d x = Vector8d::Zero();
  Eigen::Vector4d v = Eigen::Vector4d::Zero();
};

/// @brief The local plan over the horizon (what plan() returns).
struct LocalPlan {
  template <class T>
  using Trajectory = solver::detail::aligned_vector<T>;

  solver::Status status = solver::Status::invalid_input;  ///< solver outcome, or invalid_input
  double t0 = 0.0;        ///< time of states[0]
  double dt = 0.02;       ///< step
  int iterations = 0;     ///< DDP iterations (backward passes) of this solve
  int outer_iterations = 0;  ///< multiplier updates
  int polish_steps = 0;      ///< active-set polish steps (AlDdpOptions::polish) taken
  int rollouts = 0;          ///< the solver's trajectory evaluations (SolveInfo::rollouts)
  double solve_time = 0.0;   ///< wall-clock seconds of the whole plan() call
  double cost = 0.0;         ///< objective of eq. (14) (cost_scale included)
  bool warm_started = false; ///< started from the shifted previous solution
  int shifted_steps = 0;     ///< steps shifted for the warm start
  Trajectory<Vector8d> states;        ///< x_0..x_N (x_0 = the measured state)
  Trajectory<Eigen::Vector4d> v;      ///< v_0..v_{N-1} (virtual input, qddot_L)
  Trajectory<Eigen::Vector4d> u;      ///< u_k = FL(x_k, v_k): forces (N) and swing torque (N m)
  /// @brief Largest normalised violation per family, exact formulas of eq. (10), over
  ///        everything the plan decides: force and power at k = 0..N-1, strokes and flows at
  ///        k = 1..N.
  FamilyViolation violation;
  /// @brief Strokes and flows of the measured x_0, which no plan can change.
  FamilyViolation initial_violation;
  /// @brief The same measure of the solver's own plan, before the feasibility filter: what
  ///        the AL-DDP reached by itself (`violation` is what the filter made of it).
  FamilyViolation solver_violation;
  /// @brief Stages whose input the feasibility filter moved, and stages it found infeasible
  ///        (their least-violating input is kept).
  int filtered_stages = 0;
  int infeasible_stages = 0;
  /// @brief Largest move of the filter, max_k |v_k - v_k^solver|_inf (m/s², rad/s²).
  double filter_max_change = 0.0;

  /// @brief The solver met its own convergence test (constraints within tolerance, KKT).
  bool converged() const noexcept { return status == solver::Status::solved; }

  int horizon() const noexcept { return static_cast<int>(v.size()); }
  /// @brief max over the families of `violation`.
  double max_violation() const noexcept { return violation.max(); }
  /// @brief A plan computed from this call's inputs (solved or the best iterate of a budget).
  bool usable() const noexcept {
    return status != solver::Status::invalid_input && status != solver::Status::numerical_error;
  }
  /// @brief x(t), v(t) between the nodes: v piecewise constant, x the exact double integrator.
  ///        Before t0: x_0; after t0 + N dt: x_N at v = 0.
  PlanSample sample(double t) const noexcept {
    PlanSample s;
    const int n = horizon();
    if (n == 0) return s;
    const double r = (t - t0) / dt;
    if (!(r < static_cast<double>(n))) {  // also NaN
      s.x = states.back();
      return s;
    }
    // A time at a node (up to rounding) belongs to the interval it starts.
    const int k = std::min(n - 1, r > 0.0 ? static_cast<int>(r + 1e-9) : 0);
    const double tau = std::max(0.0, t - t0 - k * dt);
    const Vector8d& x = states[static_cast<std::size_t>(k)];
    s.v = v[static_cast<std::size_t>(k)];
    s.x.head<4>() = x.head<4>() + tau * x.tail<4>() + (0.5 * tau * tau) * s.v;
    s.x.tail<4>() = x.tail<4>() + tau * s.v;
    return s;
  }
};

/// @brief Feedback-linearised MPC (section IV): owns the problem of eq. (14) and its AlDdp.
///
/// Not copyable or movable (the solver keeps a pointer to the problem). All storage is
/// allocated by the constructor; plan() is noexcept and allocation-free.
class LocalPlanner {
 public:
  using Options = LocalPlannerOptions;
  using Solver = solver::AlDdp<FlMpcProblem>;

  /// @param model the machine (kept by reference: must outlive the planner)
  /// @param reference the trajectory to track (kept by reference: must outlive the planner or
  ///        be replaced with set_reference())
  /// @param options settings
  /// @throws excaplan::invalid_argument on out-of-range options.
  LocalPlanner(const Model& model, const Reference& reference, const Options& options = Options{})
      : model_(&model),
        reference_(&reference),
        options_(checked(options)),
        problem_(model.cylinder_dynamics(), model.limits(), options_.horizon, options_.dt, options_.weights,
                 options_.flow_smoothing, options_.model_margin),
        solver_(problem_, options_.horizon, solver_options(options_)),
        warm_options_(solver_options(options_)),
        cold_options_(cold_solver_options(options_)),
        filter_(problem_.constraints(), options_.dt) {
    const auto n = static_cast<std::size_t>(options_.horizon);
    plan_.dt = options_.dt;
    plan_.states.assign(n + 1, Vector8d::Zero());
    plan_.v.assign(n, Eigen::Vector4d::Zero());
    plan_.u.assign(n, Eigen::Vector4d::Zero());
    initial_inputs_.setZero(4, options_.horizon);
  }
  LocalPlanner(const LocalPlanner&) = delete;
  LocalPlanner& operator=(const LocalPlanner&) = delete;

  /// @brief Plans from the measured state at time t: samples x_r,k = x_r(t + k dt), warm-starts
  ///        from the previous solution shifted by round((t - t_prev)/dt) steps (cold start after
  ///        a gap > max_shift_steps, a step back in time or a numerical failure), solves eq. (14)
  ///        within the budgets and returns the best plan found.
  /// @param t time (s, the reference's clock)
  /// @param x_in measured x = [q_L; qdot_L]
  /// @param delta_in disturbance estimate in cylinder space (eq. 11), held over the horizon
  /// @param payload_mass soil mass in the bucket, kg (>= 0)
  /// @return the plan, valid until the next call. Non-finite inputs (or reference samples)
  ///         give status invalid_input and the previous plan unchanged (or, before any plan, a
  ///         hold plan at rest); nothing returned is ever NaN.
  const LocalPlan& plan(double t, const Vector8d& x_in, const Eigen::Vector4d& delta_in, double payload_mass = 0.0) noexcept;

  /// @brief Forgets the warm start: the next plan() starts cold.
  void reset() noexcept;
  /// @brief Replaces the reference (kept by reference). The warm start is kept.
  void set_reference(const Reference& reference) noexcept { reference_ = &reference; }

  const LocalPlan& last_plan() const noexcept { return plan_; }
  const Options& options() const noexcept { return options_; }
  const FlMpcProblem& problem() const noexcept { return problem_; }
  const Solver& solver() const noexcept { return solver_; }
  const Model& model() const noexcept { return *model_; }
  const Reference& reference() const noexcept { return *reference_; }

 private:
  using Clock = std::chrono::steady_clock;

  static double seconds_since(Clock::time_point t) noexcept {
    return std::chrono::duration<double>(Clock::now() - t).count();
  }

  static const Options& checked(const Options& o);
  static solver::AlDdpOptions cold_solver_options(const Options& o);
  static solver::AlDdpOptions solver_options(const Options& o);

  static bool plan_finite(const LocalPlan& p) noexcept;

  /// The solver's plan rolled out through the feasibility filter: v_k follows the solver's
  /// feedback around its trajectory, then moves onto the exact limits; the cost is that of the
  /// filtered plan.
  void filter(const Vector8d& x0, LocalPlan& p) const noexcept;

  /// Exact violations of eq. (10) of the plan (see LocalPlan::violation).
  /// The exact eq. (10) violations of the solver's own trajectory (before the filter).
  FamilyViolation solver_violation() const noexcept;
  void report(LocalPlan& p) const noexcept;

  /// Fills plan_ with a plan that holds position q at rest.
  void hold(const Eigen::Vector4d& q, const Eigen::Vector4d& delta, double payload_mass) noexcept;

  /// Non-finite inputs: the previous plan (or a hold plan) with status invalid_input.
  const LocalPlan& reject(Clock::time_point start, double t, const Vector8d& x, const Eigen::Vector4d& delta, double payload_mass) noexcept;

  const Model* model_;
  const Reference* reference_;
  Options options_;
  FlMpcProblem problem_;
  Solver solver_;
  solver::AlDdpOptions warm_options_, cold_options_;
  FeasibilityFilter filter_;
  LocalPlan plan_;
  Eigen::Matrix<double, 4, Eigen::Dynamic> initial_inputs_;
  bool has_solution_ = false;
  bool has_plan_ = false;
  double t_previous_ = 0.0;
};

}  // namespace excaplan::local

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/local/local_planner.hxx"
#endif
