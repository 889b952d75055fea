// Invalid input, infeasible problems, fixed stage-0 violations, time budget, numerical errors.
#include <catch2/catch.hpp>

#include "solver/problems.hpp"

#include <chrono>
#include <limits>
#include <vector>

using namespace solver_test;
using excaplan::solver::AlDdp;
using excaplan::solver::Status;

namespace {

/// The double integrator asked to end faster than its input bound allows: v_N >= 5 m/s
/// (the velocity bound is lifted).
struct Unreachable : DoubleIntegrator {
  Unreachable() { v_max = 100.0; }
  void terminal_constraints(const Vx& x, Vct& c) const noexcept { c(0) = 1.0 - x(1) / 5.0; }
  void terminal_constraint_jacobian(const Vx& x, Vct& c, Mctx& cx) const noexcept {
    terminal_constraints(x, c);
    cx << 0.0, -1.0 / 5.0;
  }
};

/// Derivatives turn NaN: the solver must report numerical_error and keep a finite iterate.
struct BrokenDerivatives : DoubleIntegrator {
  void stage_cost_derivatives(int k, const Vx& x, const Vu& u, Vx& lx, Vu& lu, Mxx& lxx, Muu& luu,
                              Mux& lux) const noexcept {
    DoubleIntegrator::stage_cost_derivatives(k, x, u, lx, lu, lxx, luu, lux);
    lu(0) = std::numeric_limits<double>::quiet_NaN();
  }
};

template <class Solver>
bool trajectory_finite(const Solver& s) {
  for (const auto& x : s.states())
    if (!x.allFinite()) return false;
  for (const auto& u : s.inputs())
    if (!u.allFinite()) return false;
  return true;
}

}  // namespace

TEST_CASE("AlDdp rejects a NaN initial state without touching anything", "[solver][robust]") {
  const DoubleIntegrator problem;
  AlDdp<DoubleIntegrator> solver(problem, 30);
  const auto first = solver.solve(Eigen::Vector2d(0.0, 0.0));
  REQUIRE(first.status == Status::solved);
  // The start's rollout and at least one line-search trial per iteration.
  CHECK(first.rollouts >= first.iterations + 1);
  const auto xs = solver.states();
  const auto us = solver.inputs();
  const auto lambda = solver.stage_multipliers();
  const auto info = solver.solve(Eigen::Vector2d(std::nan(""), 0.0));
  CHECK(info.status == Status::invalid_input);
  CHECK(info.iterations == 0);
  CHECK(info.rollouts == 0);  // not the previous solve's count
  CHECK(trajectory_finite(solver));
  CHECK(solver.states() == xs);
  CHECK(solver.inputs() == us);
  CHECK(solver.stage_multipliers() == lambda);
  CHECK(solver.solve(Eigen::Vector2d(0.0, std::numeric_limits<double>::infinity())).status ==
        Status::invalid_input);
  CHECK(solver.states() == xs);
}

TEST_CASE("AlDdp reports an infeasible problem with its least-violating iterate",
          "[solver][robust]") {
  const Unreachable problem;
  AlDdp<Unreachable>::Options options;
  options.max_iterations = 1000;
  AlDdp<Unreachable> solver(problem, 20, options);
  g_records.clear();
  solver.set_callback(&record_iteration);
  const auto info = solver.solve(Eigen::Vector2d(0.0, 0.0));
  INFO("status " << info.status << " iterations " << info.iterations << " outer "
                 << info.outer_iterations << " violation " << info.max_violation);
  CHECK(info.status == Status::infeasible);
  // It gives up by its own test, not by the iteration limit (no wall-clock bound: the count is
  // the machine-independent measure of "quickly").
  CHECK(info.iterations < options.max_iterations);
  CHECK(trajectory_finite(solver));
  CHECK(std::isfinite(info.cost));
  // Least violation among every accepted iterate (and the initial rollout, violation 1).
  double least = 1.0;
  for (const auto& r : g_records)
    if (r.accepted) least = std::min(least, r.violation);
  CHECK(info.max_violation <= least);
  // 0.6 is the violation of the best input-feasible plan; the AL may trade input violation for it.
  CHECK(info.max_violation <= 0.6 + 1e-9);
  CHECK(info.max_violation >= 0.42);  // no plan does better than 3/7
  for (const auto& l : solver.stage_multipliers()) CHECK((l.array() >= 0.0).all());
}

TEST_CASE("AlDdp solves around a stage-0 constraint that x0 violates", "[solver][robust]") {
  // x0 is faster than v_max: the stage-0 velocity bound cannot be met by any input. The rest of
  // the problem must still be solved, quickly, and the status must say infeasible.
  const DoubleIntegrator problem;
  AlDdp<DoubleIntegrator>::Options options;
  AlDdp<DoubleIntegrator> solver(problem, 40, options);
  const Eigen::Vector2d x0(0.0, 0.7);
  const auto info = solver.solve(x0);
  INFO("status " << info.status << " iterations " << info.iterations << " outer "
                 << info.outer_iterations);
  CHECK(info.status == Status::infeasible);
  const double fixed = 0.7 / problem.v_max - 1.0;
  CHECK(info.fixed_violation == Approx(fixed));
  CHECK(info.max_violation == Approx(fixed));
  CHECK(info.iterations <= 40);
  CHECK(solver.stage_multipliers()[0](2) == 0.0);
  CHECK(solver.stage_penalties()[0](2) == options.initial_penalty);
  // Everything the inputs can change is feasible.
  double rest = 0.0;
  for (int k = 0; k < solver.horizon(); ++k) {
    const auto& c = solver.stage_constraint_values()[static_cast<std::size_t>(k)];
    for (int i = 0; i < 3; ++i)
      if (k > 0 || i < 2) rest = std::max(rest, c(i));
  }
  rest = std::max(rest, solver.terminal_constraint_values()(0));
  CHECK(rest <= options.constraint_tolerance);
}

TEST_CASE("AlDdp honours its time budget", "[solver][robust]") {
  const DoubleIntegrator problem;
  AlDdp<DoubleIntegrator>::Options options;
  options.max_time = 1e-7;
  AlDdp<DoubleIntegrator> solver(problem, 60, options);
  const auto t0 = std::chrono::steady_clock::now();
  const auto info = solver.solve(Eigen::Vector2d(0.0, 0.0));
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  CHECK(info.status == Status::max_time);
  // The budget is wall-clock by definition; a loaded machine only makes max_time likelier. The
  // elapsed bound is a hang detector (the budgets are 1e-7 and 2e-5 s), loose enough for a
  // preempted run.
  CHECK(elapsed < 1.0);
  CHECK(info.solve_time <= elapsed);
  CHECK(trajectory_finite(solver));

  // A budget that allows a few iterations only: still max_time, and the iterate is the best.
  options.max_time = 2e-5;
  options.constraint_tolerance = 1e-12;
  options.max_iterations = 100000;
  solver.set_options(options);
  solver.reset();
  const auto t1 = std::chrono::steady_clock::now();
  const auto info2 = solver.solve(Eigen::Vector2d(0.0, 0.0));
  const double elapsed2 = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  CHECK(info2.status == Status::max_time);
  CHECK(info2.iterations < options.max_iterations);  // stopped by the clock, long before the limit
  CHECK(elapsed2 < 1.0);                              // a hang detector, as above
  CHECK(trajectory_finite(solver));
}

TEST_CASE("AlDdp reports non-finite derivatives as numerical_error", "[solver][robust]") {
  const BrokenDerivatives problem;
  AlDdp<BrokenDerivatives> solver(problem, 20);
  const auto info = solver.solve(Eigen::Vector2d(0.0, 0.0));
  CHECK(info.status == Status::numerical_error);
  CHECK(trajectory_finite(solver));
  CHECK(std::isfinite(info.cost));
}

TEST_CASE("AlDdp prints its status", "[solver][robust]") {
  using excaplan::solver::to_string;
  CHECK(std::string(to_string(Status::max_iterations)) == "max_iterations");
  CHECK(std::string(to_string(Status::max_time)) == "max_time");
  CHECK(std::string(to_string(Status::infeasible)) == "infeasible");
  CHECK(std::string(to_string(Status::numerical_error)) == "numerical_error");
  CHECK(std::string(to_string(Status::invalid_input)) == "invalid_input");
}
