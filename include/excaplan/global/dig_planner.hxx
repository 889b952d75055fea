#pragma once
/// @file dig_planner.hxx
/// @brief Definitions of dig_planner.hpp (included by it in header-only mode; compiled by
///        src/global/dig_planner.cpp into excaplan::compiled otherwise).

#include "excaplan/global/dig_planner.hpp"

#include "excaplan/global/dig_initial_guess.hpp"
#include "excaplan/global/dig_waypoint.hpp"
#include "excaplan/nlp/check.hpp"

#include <chrono>
#include <cstddef>
#include <vector>

namespace excaplan::global {

EXCAPLAN_INLINE DigPlan plan_dig(const Model& model, const Terrain& terrain, double swing,
                                 nlp::Backend backend, const DigOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  DigProblem problem(model, terrain, swing, options);  // the problem as asked
  const DigGuess guess = dig_initial_guess(problem);
  problem.set_initial_guess(guess.x);

  DigPlan plan;
  plan.guess_time = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const int n = options.segments;
  const bool screen = options.heel_screen > 0 && options.heel_screen < n &&
                      (options.heel_lines == 0 || options.heel_lines > options.heel_screen);
  nlp::Result result;
  bool done = false;
  if (screen) {
    // Relaxed solve with the nearby heel lines only; its optimum is a local optimum of the
    // full problem when it satisfies the lines left out (the feasible set only shrinks).
    DigOptions relaxed = options;
    relaxed.heel_lines = options.heel_screen;
    DigProblem screened(model, terrain, swing, relaxed);
    screened.set_initial_guess(guess.x);
    result = nlp::solve(screened, backend, options.solver);
    plan.solves = 1;
    plan.iterations = result.iterations;
    if (result.success() && result.x.size() == problem.num_variables()) {
      const auto v = problem.family_violations(result.x);
      // Otherwise start the full solve from the guess again: the screened optimum violates
      // heel rows, a poor start for an interior point (docs/design.md, Solver settings).
      done = v[size_t(DigConstraint::heel)] <= options.solver.constraint_tolerance;
    }
  }
  if (!done) {
    result = nlp::solve(problem, backend, options.solver);
    ++plan.solves;
    plan.iterations += result.iterations;
  }

  plan.status = result.status;
  plan.message = result.message;
  plan.backend = result.backend;
  plan.initial_violation = guess.violation;
  plan.x = result.x.size() == problem.num_variables() ? result.x : guess.x;
  std::vector<DigWaypoint> wps;
  if (problem.waypoints(plan.x, wps)) {
    for (int k = 0; k < problem.num_waypoints(); ++k) {
      plan.L.push_back(DigProblem::lengths(plan.x, k));
      plan.tip.push_back(wps[size_t(k)].tip_pose());
    }
  }
  plan.volume = plan.x(problem.volume_index());
  plan.swept_volume = problem.swept_volume(plan.x);
  plan.capacity = problem.capacity(plan.x);
  plan.travel = problem.travel(plan.x);
  plan.objective = problem.cost(plan.x);
  plan.violation = nlp::max_violation(problem, plan.x).max();
  plan.family_violation = problem.family_violations(plan.x);
  plan.solve_time = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return plan;
}

}  // namespace excaplan::global
