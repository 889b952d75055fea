// Recovery when the limits bind: the machine starts off the reference under a
// constant estimated load, so that force and pump-flow limits bind in many steps. The loop's
// cost with the default planner is compared with the same loop solved to convergence at every
// step; the plans must never collapse to the hold.
#include <catch2/catch.hpp>

#include "local/local_fixtures.hpp"

#include "excaplan/local/constraints.hpp"
#include "excaplan/local/local_planner.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>

using excaplan::local::LocalPlan;
using excaplan::local::LocalPlanner;
using excaplan::local::LocalPlannerOptions;
using excaplan::local::MpcWeights;
using excaplan::local::Vector8d;
using excaplan::test::default_model;
using local_test::QuinticMove;

namespace {

struct Loop {
  double cost = 0.0;       ///< sum over the executed steps of the tracking cost of eq. (14)
  int binding = 0;         ///< steps whose first stage has a force or a flow within 1 % of its limit
  int solved = 0;
  int steps = 0;
  int holds = 0;           ///< plans whose first input is (close to) the hold while far off
  double worst = 0.0;      ///< largest violation of a returned plan (exact formulas)
  double final_error = 0.0;
};

/// The stage cost of eq. (14) with the default weights, computed here from the weights alone.
double stage_cost(const Vector8d& x, const Eigen::Vector4d& v, const excaplan::local::ReferencePoint& r) {
  const MpcWeights w;
  double c = 0.0;
  for (int j = 0; j < 4; ++j) {
    c += std::pow((x(j) - r.q(j)) / w.position_scale(j), 2) + std::pow((x(4 + j) - r.qdot(j)) / w.velocity_scale(j), 2) +
         std::pow((v(j) - r.qddot(j)) / w.acceleration_scale(j), 2);
  }
  return 0.5 * w.cost_scale * c;
}

Loop run(const LocalPlannerOptions& options, const QuinticMove& move, const Vector8d& x0, const Eigen::Vector4d& load,
         int steps) {
  const auto ref = excaplan::local::make_function_reference(move);
  LocalPlanner planner(default_model(), ref, options);
  const excaplan::Limits& lim = default_model().limits();
  const excaplan::local::PhysicalConstraints c(lim);
  Loop out;
  Vector8d x = x0;
  for (int i = 0; i < steps; ++i) {
    const double t = 0.02 * i;
    const LocalPlan& p = planner.plan(t, x, load);
    REQUIRE(local_test::plan_finite(p));
    ++out.steps;
    out.solved += p.converged() ? 1 : 0;
    out.worst = std::max(out.worst, local_test::recomputed_violation(lim, p));
    const excaplan::local::ReferencePoint r = move(t);
    out.cost += stage_cost(x, p.v[0], r);
    double force = 0.0;
    for (int j = 0; j < 4; ++j)
      force = std::max({force, p.u[0](j) / lim.force_max(j), p.u[0](j) / lim.force_min(j)});
    const double flow = c.flows(p.states[1].tail<4>()).cwiseQuotient(lim.pump_flow_max).maxCoeff();
    out.binding += (force > 0.99 || flow > 0.99) ? 1 : 0;
    // The hold: the first input does not accelerate toward the reference although the state is
    // far from it.
    const double far = (x.head<4>() - r.q).cwiseAbs().maxCoeff();
    if (far > 0.02 && p.v[0].cwiseAbs().maxCoeff() < 1e-6) ++out.holds;
    x = p.states[1];
  }
  out.final_error = (x.head<4>() - move(0.02 * steps).q).cwiseAbs().maxCoeff();
  return out;
}

}  // namespace

TEST_CASE("Recovery under binding limits: the default planner's loop cost is the converged loop's",
          "[local][recovery]") {
  struct Case {
    const char* name;
    Eigen::Vector4d offset;  // start minus reference (rad, m, m, m)
    Eigen::Vector4d load;    // estimated Delta_hat_L
  };
  const Case cases[] = {
      {"8 cm / 0.1 rad, digging load", Eigen::Vector4d(0.1, -0.08, 0.08, 0.05), Eigen::Vector4d(0.0, -2e5, -2.5e5, -1e5)},
      {"5 cm, heavy boom load", Eigen::Vector4d(-0.05, 0.05, -0.05, 0.0), Eigen::Vector4d(0.0, -5e5, -1e5, 0.0)},
      {"10 cm, arm and bucket load", Eigen::Vector4d(0.0, -0.1, -0.1, 0.1), Eigen::Vector4d(0.0, 0.0, -3e5, -1.5e5)},
  };
  const QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.3, 3.1, 3.5, 2.4), 3.0, 0.2};
  for (const Case& cs : cases) {
    INFO(cs.name);
    Vector8d x0 = Vector8d::Zero();
    x0.head<4>() = move(0.0).q + cs.offset;
    LocalPlannerOptions defaults = local_test::deterministic_options(LocalPlannerOptions{}.max_iterations);
    LocalPlannerOptions converged = local_test::deterministic_options(3000);
    converged.cold_start_max_iterations = 3000;
    converged.solver.constraint_tolerance = 1e-7;
    converged.solver.cost_tolerance = 1e-12;
    const Loop a = run(defaults, move, x0, cs.load, 100);
    const Loop b = run(converged, move, x0, cs.load, 100);
    const double ratio = a.cost / b.cost;
    std::printf("recovery [%s]: cost ratio %.6f, binding %d/%d, converged %d/%d (reference loop %d/%d)\n", cs.name,
                ratio, a.binding, a.steps, a.solved, a.steps, b.solved, b.steps);
    INFO("cost " << a.cost << " vs converged " << b.cost << " (ratio " << ratio << "), binding " << a.binding << "/"
                 << a.steps << ", converged " << a.solved << "/" << a.steps);
    CHECK(a.binding >= 10);  // the limits do bind
    CHECK(a.holds == 0);
    CHECK(b.holds == 0);
    CHECK(a.worst <= 1e-3);
    // Measured 0.999984-1.000000 (the converged loop keeps its limits to 1e-7, the default loop
    // to 1e-6 before the filter, so either may be a hair lower); the bound is issue 10's 1.001.
    CHECK(ratio <= 1.001);
    CHECK(ratio >= 0.999);
    // Measured 100 of 100 solves meeting the solver's own test at its default tolerance of 1e-6
    // (with the active-set polish; 92-100 at 1e-4 without it).
    CHECK(a.solved >= 99);
    CHECK(a.final_error < b.final_error + 5e-3);
  }
}

TEST_CASE("Recovery cold starts from random offsets and loads: solved within the cold budget, and `solved` is the solver's own",
          "[local][recovery]") {
  // Offsets up to 0.12 rad / 0.15 m and loads up to 3e5 N on the four moves below; a small
  // linear congruential generator keeps the draws the same on every platform.
  std::uint64_t state = 12345;
  const auto uniform = [&state] {  // in [-1, 1)
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(state >> 11) * 0x1.0p-52 - 1.0;
  };
  const QuinticMove moves[] = {
      {Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.3, 3.1, 3.5, 2.4), 3.0, 0.2},
      {Eigen::Vector4d(0.0, 2.7, 3.2, 2.3), Eigen::Vector4d(0.5, 2.8, 3.2, 2.3), 1.6, 0.1},
      {Eigen::Vector4d(0.0, 3.1, 3.0, 2.0), Eigen::Vector4d(0.0, 2.85, 3.5, 2.4), 4.5, 0.0},
      {Eigen::Vector4d(0.0, 2.7, 3.0, 2.1), Eigen::Vector4d(0.0, 2.95, 3.25, 2.1), 3.0, 0.0},
  };
  const LocalPlannerOptions defaults = local_test::deterministic_options(LocalPlannerOptions{}.max_iterations);
  LocalPlannerOptions converged = local_test::deterministic_options(3000);
  converged.cold_start_max_iterations = 5000;
  converged.solver.constraint_tolerance = 1e-8;
  converged.solver.cost_tolerance = 1e-12;
  const double tol = defaults.solver.constraint_tolerance;
  int solved = 0, total_iterations = 0, cases = 0;
  double worst_gap = 0.0;
  for (int i = 0; i < 24; ++i) {
    const QuinticMove& move = moves[i % 4];
    const Eigen::Vector4d offset(0.12 * uniform(), 0.15 * uniform(), 0.15 * uniform(), 0.1 * uniform());
    const Eigen::Vector4d load(3e4 * uniform(), 3e5 * uniform(), 3e5 * uniform(), 1.5e5 * uniform());
    INFO("case " << i << ", offset " << offset.transpose() << ", load " << load.transpose());
    const auto ref = excaplan::local::make_function_reference(move);
    Vector8d x0 = Vector8d::Zero();
    x0.head<4>() = move(0.0).q + offset;
    LocalPlanner planner(default_model(), ref, defaults);
    const LocalPlan& p = planner.plan(0.0, x0, load);
    REQUIRE(local_test::plan_finite(p));
    ++cases;
    total_iterations += p.iterations;
    // A solve the feasibility filter had to repair is not reported as converged.
    if (p.converged()) CHECK(p.solver_violation.max() <= tol);
    if (!p.converged()) continue;
    ++solved;
    LocalPlanner reference(default_model(), ref, converged);
    const LocalPlan& r = reference.plan(0.0, x0, load);
    worst_gap = std::max(worst_gap, std::abs(p.cost - r.cost) / r.cost);
    REQUIRE(r.converged());
    CHECK(std::abs(p.cost - r.cost) <= 1e-4 * r.cost);  // measured 1.5e-5 at most
  }
  std::printf("recovery cold starts: %d of %d solved, %.1f iterations on average, cost within %.1e of the converged\n", solved, cases,
              total_iterations / static_cast<double>(cases), worst_gap);
  // Measured 24 of 24, 13.2 iterations on average; with the previous initial_penalty of 1000
  // and 4 inner iterations, 18 of 24 and 40.2.
  CHECK(solved >= 23);
  CHECK(total_iterations <= 25 * cases);
}
