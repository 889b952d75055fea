// Nonlinear dynamics: pendulum swing-up, unconstrained and torque-limited.
#include <catch2/catch.hpp>

#include "solver/problems.hpp"

#include <vector>

using namespace solver_test;
using excaplan::solver::AlDdp;
using excaplan::solver::Status;

TEST_CASE("AlDdp swings a pendulum up, decreasing the cost at every accepted step",
          "[solver][nonlinear]") {
  using P = Pendulum<false>;
  const P problem;
  const int n = 100;
  AlDdp<P>::Options options;
  options.max_iterations = 200;
  AlDdp<P> solver(problem, n, options);
  g_records.clear();
  solver.set_callback(&record_iteration);
  const auto info = solver.solve(P::Vx(0.0, 0.0));
  INFO("status " << info.status << " iterations " << info.iterations);
  REQUIRE(info.status == Status::solved);
  CHECK((solver.state(n) - problem.goal()).norm() < 0.05);

  // Without constraints the merit is the cost: Armijo makes it fall at every accepted step.
  double previous = std::numeric_limits<double>::infinity();
  int accepted = 0;
  for (const auto& r : g_records) {
    if (!r.accepted) continue;
    ++accepted;
    CHECK(r.cost < previous);
    previous = r.cost;
  }
  CHECK(accepted >= 3);
  CHECK(info.cost == Approx(previous));

  // The stored trajectory is a rollout of the stored inputs through the dynamics.
  P::Vx x = P::Vx(0.0, 0.0);
  for (int k = 0; k < n; ++k) {
    CHECK((solver.state(k) - x).norm() < 1e-12);
    P::Vx xn;
    problem.dynamics(k, x, solver.input(k), xn);
    x = xn;
  }
}

TEST_CASE("AlDdp swings a torque-limited pendulum up within its limits", "[solver][nonlinear]") {
  using P = Pendulum<true>;
  const P problem;
  const int n = 100;
  AlDdp<P>::Options options;
  options.max_iterations = 300;
  AlDdp<P> solver(problem, n, options);
  const auto info = solver.solve(P::Vx(0.0, 0.0));
  INFO("status " << info.status << " iterations " << info.iterations << " outer "
                 << info.outer_iterations << " violation " << info.max_violation);
  REQUIRE(info.status == Status::solved);
  CHECK(info.max_violation <= options.constraint_tolerance);
  double u_max = 0.0;
  for (const auto& u : solver.inputs()) u_max = std::max(u_max, std::abs(u(0)));
  CHECK(u_max <= problem.u_max * (1.0 + options.constraint_tolerance));
  CHECK(u_max >= 0.9 * problem.u_max);  // the limit matters
  CHECK((solver.state(n) - problem.goal()).norm() < 0.1);
}
