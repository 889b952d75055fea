// LocalPlanner (section IV): tracking of a reachable reference, constraint satisfaction against a
// reference that asks for more flow and power than the machine has, infeasible starts, invalid
// input, warm start and time handling. The plant here follows each plan exactly
// (x <- states[1]); test_closed_loop.cpp closes the loop through the plant simulator.
#include <catch2/catch.hpp>

#include "local/local_fixtures.hpp"

#include <cmath>
#include <limits>

using excaplan::Limits;
using excaplan::local::LocalPlan;
using excaplan::local::LocalPlanner;
using excaplan::local::LocalPlannerOptions;
using excaplan::local::make_function_reference;
using excaplan::solver::Status;
using excaplan::test::default_model;
using local_test::at_rest;
using local_test::QuinticMove;
using local_test::Vector8d;

namespace {

struct RunStats {
  double worst_violation = 0.0;    ///< recomputed from the raw formulas
  double worst_reported = 0.0;     ///< LocalPlan::max_violation()
  double max_power = 0.0;          ///< max p / p_max over the plans
  Eigen::Vector2d max_flow = Eigen::Vector2d::Zero();  ///< max f_i / f_max_i (exact)
  double max_tracking_error = 0.0; ///< max |q - q_r| of the executed states
  double final_error = 0.0;        ///< |q - q_r| at the end
  int unusable = 0;
  int solved = 0;
  int plans = 0;
  double mean_iterations = 0.0;
};

/// Runs `steps` MPC periods; the machine follows each plan exactly.
template <class Ref>
RunStats run(LocalPlanner& planner, const Ref& reference, Vector8d x, int steps,
             const Eigen::Vector4d& delta = Eigen::Vector4d::Zero()) {
  const Limits& lim = default_model().limits();
  const excaplan::local::PhysicalConstraints c(lim);
  RunStats s;
  for (int i = 0; i < steps; ++i) {
    const double t = 0.02 * i;
    const LocalPlan& p = planner.plan(t, x, delta);
    REQUIRE(local_test::plan_finite(p));
    ++s.plans;
    s.unusable += p.usable() ? 0 : 1;
    s.solved += p.status == Status::solved ? 1 : 0;
    s.mean_iterations += p.iterations;
    s.worst_violation = std::max(s.worst_violation, local_test::recomputed_violation(lim, p));
    s.worst_reported = std::max(s.worst_reported, p.max_violation());
    for (int k = 0; k < p.horizon(); ++k) {
      const auto kk = static_cast<std::size_t>(k);
      s.max_power = std::max(s.max_power, p.u[kk].dot(p.states[kk].tail<4>()) / lim.power_max);
      s.max_flow = s.max_flow.cwiseMax(c.flows(p.states[kk + 1].tail<4>()).cwiseQuotient(lim.pump_flow_max));
    }
    x = p.states[1];
    const double e = (x.head<4>() - reference(t + 0.02).q).cwiseAbs().maxCoeff();
    s.max_tracking_error = std::max(s.max_tracking_error, e);
    s.final_error = e;
  }
  s.mean_iterations /= steps;
  return s;
}

}  // namespace

TEST_CASE("A slow, reachable reference is tracked and every constraint holds", "[local][planner]") {
  // Peak speeds 0.03-0.08 m/s: 72 % of pump 2, 8 % of the power.
  const QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.2, 3.0, 3.3, 2.3), 6.0, 0.2};
  const auto ref = make_function_reference(move);
  LocalPlanner planner(default_model(), ref, local_test::deterministic_options());
  const RunStats s = run(planner, move, at_rest(move.qa), 330);
  CHECK(s.unusable == 0);
  CHECK(s.solved == s.plans);
  CHECK(s.worst_violation <= 1e-4);
  CHECK(s.max_tracking_error < 1e-3);  // exact tracking of a feasible reference (feed-forward)
  CHECK(s.final_error < 1e-4);
  CHECK(s.mean_iterations < 3.0);
}

TEST_CASE("A reference beyond the pump flows: every plan satisfies eq. (10), tracking as it can",
          "[local][planner]") {
  // Boom and arm together, 0.55 m and 1.0 m in 2 s: the reference needs 2.5x pump 1 and 6x pump 2.
  const QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.0, 3.35, 4.0, 2.4), 2.0, 0.2};
  const excaplan::local::PhysicalConstraints c(default_model().limits());
  const Eigen::Vector2d demanded =
      c.flows(move(move.t_start + 0.5 * move.T).qdot).cwiseQuotient(default_model().limits().pump_flow_max);
  REQUIRE(demanded.minCoeff() > 2.0);
  const auto ref = make_function_reference(move);
  LocalPlanner planner(default_model(), ref, local_test::deterministic_options());
  // A digging-like load on the arm and bucket (the estimate the MPC sees).
  const RunStats s = run(planner, move, at_rest(move.qa), 350, Eigen::Vector4d(0.0, -5e4, -1.5e5, -5e4));
  INFO("worst violation " << s.worst_violation << ", max flow " << s.max_flow.transpose() << ", mean iterations "
                          << s.mean_iterations);
  CHECK(s.unusable == 0);
  CHECK(s.worst_violation <= 1e-3);
  CHECK(s.worst_reported == Approx(s.worst_violation).margin(1e-12));
  CHECK(s.max_flow.maxCoeff() > 0.99);     // it uses the flow it has ...
  CHECK(s.max_flow.maxCoeff() <= 1.0 + 1e-3);
  CHECK(s.max_tracking_error > 0.1);       // ... so it falls behind the reference ...
  CHECK(s.final_error < 5e-3);             // ... and catches up once it stops
}

TEST_CASE("A boom lift against a heavy load is power-limited: power, flow and force all hold",
          "[local][planner]") {
  // 0.7 m of boom in 1.5 s against 600 kN: at the flow-limited 0.28 m/s it would need > 200 kW.
  const QuinticMove move{Eigen::Vector4d(0.0, 2.6, 3.0, 2.2), Eigen::Vector4d(0.0, 3.3, 3.2, 2.3), 1.5, 0.2};
  const auto ref = make_function_reference(move);
  LocalPlanner planner(default_model(), ref, local_test::deterministic_options());
  const RunStats s = run(planner, move, at_rest(move.qa), 250, Eigen::Vector4d(0.0, -6e5, -1e5, 0.0));
  INFO("worst violation " << s.worst_violation << ", max power " << s.max_power << ", max flow "
                          << s.max_flow.transpose());
  CHECK(s.unusable == 0);
  CHECK(s.worst_violation <= 1e-3);
  CHECK(s.max_power > 0.99);  // the power limit binds
  CHECK(s.max_power <= 1.0 + 1e-3);
  CHECK(s.final_error < 5e-3);
}

TEST_CASE("An infeasible start gives a non-solved status and a finite, least-violating plan",
          "[local][planner]") {
  const Limits& lim = default_model().limits();
  const Eigen::Vector4d q(0.0, 3.0, 3.2, 2.2);
  const auto ref = make_function_reference(QuinticMove{q, q, 1.0, 0.0});
  LocalPlannerOptions o = local_test::deterministic_options(60);

  SECTION("state outside the boom stroke") {
    LocalPlanner planner(default_model(), ref, o);
    Vector8d x = at_rest(q);
    x(1) = lim.cylinder_length_max(0) + 0.03;  // 3 cm beyond full extension
    const LocalPlan& p = planner.plan(0.0, x, Eigen::Vector4d::Zero());
    CHECK(p.status != Status::solved);
    CHECK(p.usable());
    CHECK(local_test::plan_finite(p));
    const double range = lim.cylinder_length_max(0) - lim.cylinder_length_min(0);
    CHECK(p.initial_violation.stroke == Approx(0.03 / range));
    CHECK(p.violation.stroke > 0.0);                       // it cannot get back at once ...
    CHECK(p.violation.stroke < p.initial_violation.stroke);  // ... but it heads back in
    CHECK(p.states.back()(1) <= lim.cylinder_length_max(0) + 1e-4);
  }
  SECTION("a disturbance beyond the force limits") {
    LocalPlanner planner(default_model(), ref, o);
    const Eigen::Vector4d delta(0.0, 3e6, 0.0, 0.0);  // 3 MN pushing the boom out
    const LocalPlan& p = planner.plan(0.0, at_rest(q), delta);
    CHECK(p.status != Status::solved);
    CHECK(local_test::plan_finite(p));
    CHECK(p.violation.force > 0.1);
  }
}

TEST_CASE("Non-finite input gives invalid_input and the previous (or a hold) plan, never NaN",
          "[local][planner]") {
  const Eigen::Vector4d q(0.0, 3.0, 3.2, 2.2);
  const auto ref = make_function_reference(QuinticMove{q, q + Eigen::Vector4d(0.0, 0.1, 0.1, 0.0), 3.0, 0.0});
  LocalPlanner planner(default_model(), ref, local_test::deterministic_options());
  const double nan = std::numeric_limits<double>::quiet_NaN();

  // Before any plan: a hold plan at rest at the measured (or reference) position.
  Vector8d bad = at_rest(q);
  bad(6) = nan;
  const LocalPlan& hold = planner.plan(0.0, bad, Eigen::Vector4d::Zero());
  CHECK(hold.status == Status::invalid_input);
  CHECK(local_test::plan_finite(hold));
  CHECK_FALSE(hold.usable());
  CHECK(hold.states.front().head<4>() == q);

  const LocalPlan& good = planner.plan(0.0, at_rest(q), Eigen::Vector4d::Zero());
  REQUIRE(good.status == Status::solved);
  const auto states = good.states;
  const auto inputs = good.v;

  const auto same_as_before = [&](const LocalPlan& p) {
    CHECK(p.status == Status::invalid_input);
    CHECK(local_test::plan_finite(p));
    CHECK(p.states == states);
    CHECK(p.v == inputs);
  };
  same_as_before(planner.plan(0.02, bad, Eigen::Vector4d::Zero()));
  same_as_before(planner.plan(0.02, at_rest(q), Eigen::Vector4d(0.0, nan, 0.0, 0.0)));
  same_as_before(planner.plan(nan, at_rest(q), Eigen::Vector4d::Zero()));
  same_as_before(planner.plan(0.02, at_rest(q), Eigen::Vector4d::Zero(), -1.0));
  Vector8d inf = at_rest(q);
  inf(0) = std::numeric_limits<double>::infinity();
  same_as_before(planner.plan(0.02, inf, Eigen::Vector4d::Zero()));

  // A reference that returns NaN is rejected the same way.
  const auto nan_ref = make_function_reference([](double) {
    excaplan::local::ReferencePoint r;
    r.q.setConstant(std::numeric_limits<double>::quiet_NaN());
    return r;
  });
  planner.set_reference(nan_ref);
  same_as_before(planner.plan(0.02, at_rest(q), Eigen::Vector4d::Zero()));
  planner.set_reference(ref);
  // ... and the planner recovers with the next valid call.
  CHECK(planner.plan(0.02, states[1], Eigen::Vector4d::Zero()).status == Status::solved);
}

TEST_CASE("Warm start: shifted by the elapsed steps, fewer iterations than cold", "[local][planner]") {
  const QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.3, 3.35, 4.0, 2.4), 2.0, 0.1};
  const auto ref = make_function_reference(move);
  LocalPlanner warm(default_model(), ref, local_test::deterministic_options());
  Vector8d x = at_rest(move.qa);
  int warm_iterations = 0, cold_iterations = 0;
  for (int i = 0; i < 60; ++i) {
    const double t = 0.02 * i;
    const LocalPlan& p = warm.plan(t, x, Eigen::Vector4d::Zero());
    REQUIRE(p.usable());
    if (i > 0) {
      CHECK(p.warm_started);
      CHECK(p.shifted_steps == 1);
      // The cold reference solve gets the budget it needs to converge (up to a few hundred
      // iterations after an active-set change): the warm start must reach the same optimum.
      LocalPlanner cold(default_model(), ref, local_test::deterministic_options(600));
      const LocalPlan& c = cold.plan(t, x, Eigen::Vector4d::Zero());
      CHECK_FALSE(c.warm_started);
      CHECK(c.status == Status::solved);
      warm_iterations += p.iterations;
      cold_iterations += c.iterations;
      // Same problem, same answer, to the solver tolerances (0.23 % at worst here).
      CHECK(std::abs(c.cost - p.cost) <= 5e-3 * (1.0 + std::abs(c.cost)));
    }
    x = p.states[1];
  }
  INFO("warm " << warm_iterations << " vs cold " << cold_iterations << " iterations over 59 solves");
  CHECK(2 * warm_iterations < cold_iterations);
}

TEST_CASE("Elapsed time decides the shift; a jump or a step back starts cold", "[local][planner]") {
  const Eigen::Vector4d q(0.0, 3.0, 3.2, 2.2);
  const auto ref = make_function_reference(QuinticMove{q, q + Eigen::Vector4d(0.1, 0.1, 0.1, 0.1), 3.0, 0.0});
  LocalPlanner planner(default_model(), ref, local_test::deterministic_options());
  const LocalPlan* p = &planner.plan(1.0, at_rest(q), Eigen::Vector4d::Zero());
  CHECK_FALSE(p->warm_started);
  p = &planner.plan(1.0 + 3 * 0.02, p->states[3], Eigen::Vector4d::Zero());
  CHECK(p->warm_started);
  CHECK(p->shifted_steps == 3);
  p = &planner.plan(1.06 + 0.021, p->states[1], Eigen::Vector4d::Zero());  // a late call rounds
  CHECK(p->shifted_steps == 1);
  p = &planner.plan(1.081, p->states[0], Eigen::Vector4d::Zero());  // same time: re-solve
  CHECK(p->warm_started);
  CHECK(p->shifted_steps == 0);
  p = &planner.plan(0.5, p->states[0], Eigen::Vector4d::Zero());  // back in time
  CHECK_FALSE(p->warm_started);
  p = &planner.plan(0.5 + 0.02 * (planner.options().max_shift_steps + 1), p->states[0], Eigen::Vector4d::Zero());
  CHECK_FALSE(p->warm_started);
  CHECK(p->t0 == Approx(0.5 + 0.02 * (planner.options().max_shift_steps + 1)));
  planner.reset();
  CHECK_FALSE(planner.plan(p->t0 + 0.02, p->states[1], Eigen::Vector4d::Zero()).warm_started);
}

TEST_CASE("LocalPlan::sample is the exact double integrator between the nodes", "[local][planner]") {
  const QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.2, 3.1, 3.4, 2.3), 2.0, 0.0};
  const auto ref = make_function_reference(move);
  LocalPlanner planner(default_model(), ref, local_test::deterministic_options());
  const LocalPlan& p = planner.plan(0.3, at_rest(move(0.3).q), Eigen::Vector4d::Zero());
  for (int k = 0; k < p.horizon(); ++k) {
    const auto kk = static_cast<std::size_t>(k);
    const auto s = p.sample(p.t0 + k * p.dt);
    CHECK((s.x - p.states[kk]).norm() < 1e-12);
    CHECK(s.v == p.v[kk]);
    const auto end = p.sample(p.t0 + (k + 1) * p.dt - 1e-12);
    CHECK((end.x - p.states[kk + 1]).norm() < 1e-9);
  }
  CHECK(p.sample(p.t0 + 5.0).x == p.states.back());
  CHECK(p.sample(p.t0 - 1.0).x == p.states.front());
}

TEST_CASE("Budgets: the iteration cap returns the best iterate with its status", "[local][planner]") {
  const QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.0, 3.35, 4.0, 2.4), 1.0, 0.0};
  const auto ref = make_function_reference(move);
  LocalPlannerOptions o = local_test::deterministic_options(1);
  o.cold_start_max_iterations = 3;
  LocalPlanner planner(default_model(), ref, o);
  const LocalPlan& p = planner.plan(0.2, at_rest(move.qa), Eigen::Vector4d::Zero());
  CHECK(p.status == Status::max_iterations);
  CHECK(p.iterations == 3);  // a cold start has its own budget
  CHECK(local_test::plan_finite(p));
  CHECK(p.usable());
  const LocalPlan& q = planner.plan(0.22, p.states[1], Eigen::Vector4d::Zero());
  CHECK(q.warm_started);
  CHECK(q.iterations == 1);
  CHECK(local_test::plan_finite(q));

  LocalPlannerOptions bad;
  bad.horizon = 0;
  CHECK_THROWS_AS(LocalPlanner(default_model(), ref, bad), excaplan::invalid_argument);
  bad = LocalPlannerOptions{};
  bad.dt = -0.02;
  CHECK_THROWS_AS(LocalPlanner(default_model(), ref, bad), excaplan::invalid_argument);
  bad = LocalPlannerOptions{};
  bad.max_time = -1.0;
  CHECK_THROWS_AS(LocalPlanner(default_model(), ref, bad), excaplan::invalid_argument);
  bad = LocalPlannerOptions{};
  bad.cold_start_max_iterations = 0;
  CHECK_THROWS_AS(LocalPlanner(default_model(), ref, bad), excaplan::invalid_argument);
  bad = LocalPlannerOptions{};
  bad.cold_start_inner_iterations = 0;
  CHECK_THROWS_AS(LocalPlanner(default_model(), ref, bad), excaplan::invalid_argument);
  bad = LocalPlannerOptions{};
  bad.solver.armijo = 2.0;  // solver settings are checked at construction too
  CHECK_THROWS_AS(LocalPlanner(default_model(), ref, bad), excaplan::invalid_argument);
}
