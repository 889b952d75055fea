// Warm start: shift() then re-solve the next MPC step.
#include <catch2/catch.hpp>

#include "solver/problems.hpp"

using namespace solver_test;
using excaplan::solver::AlDdp;
using excaplan::solver::Status;

TEST_CASE("AlDdp re-solves a shifted problem in far fewer iterations than cold",
          "[solver][warm_start]") {
  const DoubleIntegrator problem;
  const int n = 60;
  AlDdp<DoubleIntegrator> solver(problem, n);
  const auto cold = solver.solve(Eigen::Vector2d(0.0, 0.0));
  REQUIRE(cold.status == Status::solved);

  // A few MPC steps: the plant follows the plan exactly, the solver shifts and re-solves.
  for (int step = 0; step < 5; ++step) {
    const Eigen::Vector2d x1 = solver.state(1);
    const auto u1 = solver.input(1);
    const auto lambda1 = solver.stage_multipliers()[1];
    const auto mu1 = solver.stage_penalties()[1];
    solver.shift();
    CHECK(solver.state(0) == x1);
    CHECK(solver.input(0) == u1);
    CHECK(solver.stage_multipliers()[0] == lambda1);
    CHECK(solver.stage_penalties()[0] == mu1);
    CHECK(solver.input(n - 1) == solver.input(n - 2));  // the last stage is repeated

    const auto warm = solver.solve(x1);
    AlDdp<DoubleIntegrator> fresh(problem, n);
    const auto reference = fresh.solve(x1);
    INFO("step " << step << ": warm " << warm.iterations << " iterations, cold "
                 << reference.iterations);
    REQUIRE(warm.status == Status::solved);
    REQUIRE(reference.status == Status::solved);
    CHECK(warm.iterations * 4 <= reference.iterations);
    CHECK(warm.iterations <= 4);
    CHECK(warm.cost == Approx(reference.cost).epsilon(1e-4));
    double du = 0.0;
    for (int k = 0; k < n; ++k) du = std::max(du, std::abs(solver.input(k)(0) - fresh.input(k)(0)));
    CHECK(du < 1e-2);
  }
}

TEST_CASE("AlDdp reset() forgets the warm start", "[solver][warm_start]") {
  const DoubleIntegrator problem;
  AlDdp<DoubleIntegrator> solver(problem, 40);
  const auto first = solver.solve(Eigen::Vector2d(0.0, 0.0));
  solver.reset();
  for (const auto& u : solver.inputs()) CHECK(u.isZero());
  for (const auto& l : solver.stage_multipliers()) CHECK(l.isZero());
  for (const auto& m : solver.stage_penalties())
    CHECK(m.isApproxToConstant(solver.options().initial_penalty));
  const auto second = solver.solve(Eigen::Vector2d(0.0, 0.0));
  CHECK(second.iterations == first.iterations);
  CHECK(second.cost == first.cost);
}

TEST_CASE("AlDdp drops the multipliers of constraints its start satisfies by a margin",
          "[solver][warm_start]") {
  // A solve with the acceleration bound active leaves multipliers on it, well above the
  // penalty (as reset_penalties() leaves them after a solve that stopped early). Then the bound
  // grows fivefold and the target comes near: the warm start's inputs sit 80 % below the new
  // bound, which the new optimum does not reach either, and the old multipliers only push the
  // solve away from a limit it no longer touches.
  const auto run = [](double margin, int& iterations, double& cost) {
    DoubleIntegrator problem;
    AlDdp<DoubleIntegrator> solver(problem, 60);
    auto o = solver.options();
    o.initial_penalty = 0.1;  // multipliers well beyond the penalty, as after reset_penalties()
    o.stale_multiplier_margin = margin;
    solver.set_options(o);
    REQUIRE(solver.solve(Eigen::Vector2d(0.0, 0.0)).status == Status::solved);
    double lambda = 0.0;
    for (const auto& l : solver.stage_multipliers()) lambda = std::max(lambda, l(0));
    REQUIRE(lambda > 0.0);  // the bound was active
    problem.a_max = 5.0;
    problem.p_ref = 0.3;  // a short move: no bound binds
    problem.v_max = 100.0;  // nothing else binds after the change
    const auto warm = solver.solve(Eigen::Vector2d(0.0, 0.0));
    REQUIRE(warm.status == Status::solved);
    iterations = warm.iterations;
    double u_max = 0.0;
    for (const auto& u : solver.inputs()) u_max = std::max(u_max, std::abs(u(0)));
    INFO("lambda " << lambda << " u_max " << u_max);
    CHECK(u_max < 0.9 * problem.a_max);  // the new bound is inactive at the optimum
    cost = warm.cost;
    AlDdp<DoubleIntegrator> fresh(problem, 60);
    const auto reference = fresh.solve(Eigen::Vector2d(0.0, 0.0));
    REQUIRE(reference.status == Status::solved);
    CHECK(warm.cost == Approx(reference.cost).epsilon(1e-6));
  };
  int kept = 0, pruned = 0;
  double cost_kept = 0.0, cost_pruned = 0.0;
  run(0.0, kept, cost_kept);
  run(0.05, pruned, cost_pruned);
  INFO("iterations: multipliers kept " << kept << ", pruned " << pruned);
  CHECK(pruned < kept);
  CHECK(cost_pruned == Approx(cost_kept).epsilon(1e-6));

  DoubleIntegrator problem;
  AlDdp<DoubleIntegrator> solver(problem, 10);
  auto o = solver.options();
  o.stale_multiplier_margin = -1.0;
  CHECK_THROWS_AS(solver.set_options(o), excaplan::invalid_argument);
}
