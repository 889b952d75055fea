#pragma once
/// @file al_ddp_options.hpp
/// @brief Settings, per-solve report and per-iteration record of the augmented-Lagrangian DDP
///        solver (solver/al_ddp.hpp).

#include "excaplan/common.hpp"
#include "excaplan/solver/solve_status.hpp"

#include <array>
#include <cmath>
#include <limits>

namespace excaplan::solver {

/// @brief Settings of AlDdp. An aggregate: set the fields you need, keep the defaults otherwise.
///
/// Tolerances are absolute on the constraint values c, so the problem should scale its
/// constraints to order one (divide a force bound by the force range, a stroke by its range...).
struct AlDdpOptions {
  // ---- budgets --------------------------------------------------------------------------------
  /// @brief Total inner DDP iterations (backward passes) over all multiplier updates.
  int max_iterations = 100;
  /// @brief Wall-clock budget of one solve() in seconds (std::chrono::steady_clock); 0 = none.
  double max_time = 0.0;
  /// @brief Inner iLQR iterations at most between two multiplier updates.
  int inner_iterations = 10;

  // ---- convergence ----------------------------------------------------------------------------
  /// @brief Feasible when every constraint value c <= constraint_tolerance (absolute, on c).
  double constraint_tolerance = 1e-4;
  /// @brief Inner loop stationary when the predicted merit decrease of a full step is below
  ///        cost_tolerance * |merit| (relative, so scaling the cost changes nothing).
  double cost_tolerance = 1e-9;
  /// @brief Looser relative tolerance of the same test used while the multipliers are not yet
  ///        converged (constraint residual above constraint_tolerance): multiplier updates
  ///        then come early instead of after a fully converged inner problem.
  double intermediate_cost_tolerance = 1e-5;
  /// @brief ... or when every feed-forward step satisfies max_k |d_k|_inf <= gradient_tolerance.
  double gradient_tolerance = 1e-7;

  // ---- augmented Lagrangian (PHR) -------------------------------------------------------------
  /// @brief Penalty mu of every constraint after construction or reset().
  double initial_penalty = 10.0;
  /// @brief Factor applied to the penalty of a constraint whose violation did not drop enough.
  double penalty_growth = 10.0;
  /// @brief Penalties never exceed this.
  double penalty_max = 1e8;
  /// @brief After a converged inner loop, the penalty of a violated constraint grows unless its
  ///        violation fell below this fraction of its violation at the previous such update.
  double violation_decrease = 0.25;
  /// @brief The Gauss-Newton model also carries the curvature mu g g' of constraints that are
  ///        inactive by less than this (in units of c) past their PHR kink c = -lambda/mu.
  double active_set_margin = 1e-4;
  /// @brief Multipliers are clamped to [0, multiplier_max] (guards an infeasible problem).
  double multiplier_max = 1e12;
  /// @brief Declare `infeasible` after this many consecutive multiplier updates in which every
  ///        violated constraint sat at penalty_max and the violation fell by less than 1 %.
  int infeasible_stall_updates = 2;

  // ---- Levenberg regularisation of Q_uu -------------------------------------------------------
  /// @brief Regularisation at the start of every solve().
  double regularization_initial = 0.0;
  /// @brief Smallest non-zero value; decreasing below it sets the regularisation to zero.
  double regularization_min = 1e-8;
  /// @brief Beyond this the backward pass (or the inner loop) gives up.
  double regularization_max = 1e8;
  /// @brief Factor of increase on failure and of decrease on an accepted step.
  double regularization_growth = 10.0;

  // ---- line search on the augmented-Lagrangian merit ------------------------------------------
  /// @brief Armijo constant: accept when decrease >= armijo * predicted decrease.
  double armijo = 1e-4;
  /// @brief Step shrink factor between trials.
  double backtracking = 0.5;
  /// @brief Smallest step tried before the step is declared failed.
  double min_step = 1e-4;
  /// @brief Minimise the merit exactly along the Newton direction (problems declaring
  ///        linear_time_invariant only; others always backtrack). The merit along the step is
  ///        modelled per term from its value and slope at 0 and its value at the full step:
  ///        piecewise quadratic, exact for a quadratic cost with linear or quadratic
  ///        constraints. The model's minimiser is checked by a rollout (Armijo) and
  ///        backtracked from when it fails. Stops at the first kink that matters instead of
  ///        halving the step until a large penalty stops biting.
  bool exact_line_search = true;
  /// @brief Longest step the exact line search may take along the Newton direction (>= 1):
  ///        a model that over-estimates curvature (a positive semidefinite majorant of an
  ///        indefinite constraint Hessian) makes full steps short.
  double max_step = 8.0;

  // ---- warm start and real-time iterations ----------------------------------------------------
  /// @brief Update the multipliers right after a full step along which no constraint entered or
  ///        left the active set: the Newton step then reached the minimum of the inner problem
  ///        (exactly so for quadratic problems), and waiting for one more backward pass to confirm
  ///        it would cost an iteration per multiplier update.
  bool early_multiplier_update = true;
  /// @brief At the start of every solve() each penalty mu becomes max(initial_penalty,
  ///        penalty_decay * mu): warm starts keep the multipliers, but penalties raised during a
  ///        transient relax, or they keep the problem ill-conditioned and the steps short.
  ///        1 keeps them.
  double penalty_decay = 0.5;
  /// @brief At the start of every solve() the multiplier of a constraint that the starting
  ///        trajectory satisfies by more than this (c < -margin, in units of c) is set to zero
  ///        (its penalty is kept). A multiplier belongs to a constraint at its
  ///        limit; one left on a constraint far inside it (by a solve that stopped early, or
  ///        a load that let go) pushes every later solve away from the limit and, through the
  ///        violation weight 2 ||lambda||_1, makes a costly feasible start the best iterate.
  ///        0 (default) keeps every multiplier.
  double stale_multiplier_margin = 0.0;
  /// @brief Opt-in "inexact Jacobian" mode, for problems whose constraint Jacobians are the
  ///        expensive part: at a stage whose x and u moved by at most this much (max norm,
  ///        problem units) since its constraint Jacobian was last evaluated, the stored Jacobian
  ///        (and the optional constraint Hessian at the stored point) is used again; shift()
  ///        moves the stored Jacobians with the trajectory. 0 (default) evaluates them at every
  ///        backward pass.
  ///
  ///        Trade-off: constraint values stay exact, so a solve still ends feasible to
  ///        constraint_tolerance, but stationarity is only that of the stale linearisation: the
  ///        returned point is off the true optimum by about (Jacobian error) x (multiplier), and
  ///        convergence may take more iterations when the tolerance is large. Assumes that the
  ///        stage constraints depend on k only through (x, u) (shift() reuses stage k+1's
  ///        Jacobian at stage k); call invalidate_jacobians() when the problem's data change
  ///        the constraints (reset() also does).
  double jacobian_reuse_tolerance = 0.0;

  // ---- active-set polish ----------------------------------------------------------------------
  /// @brief Newton steps on the KKT system of the active set (docs/design.md, Active-set
  ///        polish): when a multiplier update is due and the violation is within
  ///        polish_violation, the equality-constrained LQ problem of the constraints the
  ///        merit has active is solved by a Riccati recursion, and its primal step and
  ///        multipliers are taken together when they do not raise the violation. The
  ///        augmented Lagrangian alone converges linearly in the multipliers, slowly where
  ///        neighbouring stages' state constraints are nearly dependent.
  bool polish = true;
  /// @brief Largest violation (max of c, in units of c) at which a polish is tried.
  double polish_violation = 1e-2;
  /// @brief Penalty 1/delta of the regularised KKT solve; the multipliers are refined by
  ///        proximal iterations on the same factorisation, so it only sets their rate.
  double polish_penalty = 1e8;
  /// @brief Re-factorisations for constraints entering (linearised violation) or leaving
  ///        (negative multiplier) the active set within one polish.
  int polish_active_set_changes = 6;
  /// @brief Failed polishes after which a solve stops trying.
  int polish_failures = 2;
};

namespace detail {

/// @brief Throws excaplan::invalid_argument when a setting is out of range (set-up time only).
inline void validate(const AlDdpOptions& o) {
  const auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (o.max_iterations < 1) excaplan::detail::raise("AlDdpOptions::max_iterations must be >= 1");
  if (!(std::isfinite(o.max_time) && o.max_time >= 0.0)) excaplan::detail::raise("AlDdpOptions::max_time must be >= 0");
  if (o.inner_iterations < 1) excaplan::detail::raise("AlDdpOptions::inner_iterations must be >= 1");
  if (!positive(o.constraint_tolerance)) excaplan::detail::raise("AlDdpOptions::constraint_tolerance must be > 0");
  if (!positive(o.cost_tolerance)) excaplan::detail::raise("AlDdpOptions::cost_tolerance must be > 0");
  if (!positive(o.intermediate_cost_tolerance))
    excaplan::detail::raise("AlDdpOptions::intermediate_cost_tolerance must be > 0");
  if (!(std::isfinite(o.gradient_tolerance) && o.gradient_tolerance >= 0.0))
    excaplan::detail::raise("AlDdpOptions::gradient_tolerance must be >= 0");
  if (!positive(o.initial_penalty)) excaplan::detail::raise("AlDdpOptions::initial_penalty must be > 0");
  if (!(std::isfinite(o.penalty_growth) && o.penalty_growth > 1.0))
    excaplan::detail::raise("AlDdpOptions::penalty_growth must be > 1");
  if (!(std::isfinite(o.penalty_max) && o.penalty_max >= o.initial_penalty))
    excaplan::detail::raise("AlDdpOptions::penalty_max must be >= initial_penalty");
  if (!(o.violation_decrease > 0.0 && o.violation_decrease < 1.0))
    excaplan::detail::raise("AlDdpOptions::violation_decrease must be in (0, 1)");
  if (!(std::isfinite(o.active_set_margin) && o.active_set_margin >= 0.0))
    excaplan::detail::raise("AlDdpOptions::active_set_margin must be >= 0");
  if (!positive(o.multiplier_max)) excaplan::detail::raise("AlDdpOptions::multiplier_max must be > 0");
  if (o.infeasible_stall_updates < 1) excaplan::detail::raise("AlDdpOptions::infeasible_stall_updates must be >= 1");
  if (!(std::isfinite(o.regularization_initial) && o.regularization_initial >= 0.0))
    excaplan::detail::raise("AlDdpOptions::regularization_initial must be >= 0");
  if (!positive(o.regularization_min)) excaplan::detail::raise("AlDdpOptions::regularization_min must be > 0");
  if (!(std::isfinite(o.regularization_max) && o.regularization_max >= o.regularization_min &&
        o.regularization_max >= o.regularization_initial))
    excaplan::detail::raise("AlDdpOptions::regularization_max must be >= regularization_min and _initial");
  if (!(std::isfinite(o.regularization_growth) && o.regularization_growth > 1.0))
    excaplan::detail::raise("AlDdpOptions::regularization_growth must be > 1");
  if (!(o.armijo > 0.0 && o.armijo < 1.0)) excaplan::detail::raise("AlDdpOptions::armijo must be in (0, 1)");
  if (!(o.backtracking > 0.0 && o.backtracking < 1.0))
    excaplan::detail::raise("AlDdpOptions::backtracking must be in (0, 1)");
  if (!(o.min_step > 0.0 && o.min_step <= 1.0)) excaplan::detail::raise("AlDdpOptions::min_step must be in (0, 1]");
  if (!(std::isfinite(o.max_step) && o.max_step >= 1.0))
    excaplan::detail::raise("AlDdpOptions::max_step must be >= 1");
  if (!(o.penalty_decay > 0.0 && o.penalty_decay <= 1.0))
    excaplan::detail::raise("AlDdpOptions::penalty_decay must be in (0, 1]");
  if (!(std::isfinite(o.stale_multiplier_margin) && o.stale_multiplier_margin >= 0.0))
    excaplan::detail::raise("AlDdpOptions::stale_multiplier_margin must be >= 0");
  if (!(std::isfinite(o.jacobian_reuse_tolerance) && o.jacobian_reuse_tolerance >= 0.0))
    excaplan::detail::raise("AlDdpOptions::jacobian_reuse_tolerance must be >= 0");
  if (!(std::isfinite(o.polish_violation) && o.polish_violation >= 0.0))
    excaplan::detail::raise("AlDdpOptions::polish_violation must be >= 0");
  if (!(std::isfinite(o.polish_penalty) && o.polish_penalty > 0.0))
    excaplan::detail::raise("AlDdpOptions::polish_penalty must be > 0");
  if (o.polish_active_set_changes < 0)
    excaplan::detail::raise("AlDdpOptions::polish_active_set_changes must be >= 0");
  if (o.polish_failures < 0) excaplan::detail::raise("AlDdpOptions::polish_failures must be >= 0");
}

}  // namespace detail

/// @brief Report of one AlDdp::solve(), describing the returned (best) iterate.
template <int NFamilies>
struct SolveInfo {
  Status status = Status::max_iterations;
  int iterations = 0;        ///< inner DDP iterations (backward passes), all outer updates
  int outer_iterations = 0;  ///< multiplier updates (augmented-Lagrangian iterations)
  int polish_steps = 0;      ///< active-set polish steps taken (AlDdpOptions::polish)
  int polish_attempts = 0;   ///< ... and tried
  int rollouts = 0;  ///< trajectory evaluations (each evaluates the model at every stage)
  double cost = std::numeric_limits<double>::quiet_NaN();  ///< objective, without AL terms
  double max_violation = 0.0;  ///< max over all constraints of max(0, c)
  /// @brief max(0, c) maximised over the constraints of each family (Problem::stage_family).
  std::array<double, static_cast<std::size_t>(NFamilies)> family_violation{};
  /// @brief Part of max_violation that no input can change: stage-0 constraints whose
  ///        Jacobian with respect to u_0 is zero (fixed by x0). When it alone exceeds the
  ///        tolerance the status is `infeasible` but the rest of the problem was solved.
  double fixed_violation = 0.0;
  double solve_time = 0.0;  ///< wall-clock seconds spent in solve()
};

/// @brief What the optional iteration callback of AlDdp receives after every line search.
struct IterationRecord {
  int iteration = 0;        ///< 1-based inner iteration count within the solve
  int outer = 0;            ///< number of multiplier updates so far
  bool accepted = false;    ///< did the line search accept a step
  double step = 0.0;        ///< accepted step length (or the last one tried)
  double merit = 0.0;       ///< merit of the current iterate after this iteration
  double cost = 0.0;        ///< objective of the current iterate after this iteration
  double violation = 0.0;   ///< max(0, c) of the current iterate, fixed stage-0 ones excluded
  double expected_decrease = 0.0;  ///< predicted merit decrease of a full step (>= 0)
  double regularization = 0.0;     ///< Levenberg term used by the backward pass
};

}  // namespace excaplan::solver
