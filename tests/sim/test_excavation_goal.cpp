// The achievable goal, the pass planner and multi-pass excavation: the goal against
// an independent inverse-kinematics check of the reach and the wall slope; the pass windows and
// layer floors; a shallow trench dug pass after pass to the end with the soil balance, the
// grade and every limit checked; stalled and max_passes forced.
//
// No wall clock: the global planner's NLPs have no time limit and the local planner runs on its
// iteration budgets only.
#include "sim/excavation_fixture.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/sim/excavation.hpp>
#include <excaplan/sim/excavation_goal.hpp>
#include <excaplan/sim/pass_planner.hpp>

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

HeightProfile flat_ground(double z = 0.0) { return HeightProfile(0.0, 0.02, Eigen::VectorXd::Constant(601, z)); }

Terrain flat_task(double depth, double x_min, double x_max) {
  return Terrain(Eigen::VectorXd::Zero(1), Eigen::VectorXd::Constant(1, -depth), x_min, x_max);
}

/// Whether some bucket angle puts the tip at [x, z] by inverse kinematics, in a digging pose
/// (heel behind the tip and above a level cut line by sin(clearance) of the bottom's length).
bool digging_pose_by_ik(const Model& m, double x, double z, double clearance) {
  for (double theta = -M_PI; theta <= M_PI; theta += 0.005) {
    const InverseKinematicsResult ik = m.inverse_kinematics(Eigen::Vector3d(x, z, theta), 0.0);
    if (!ik.ok()) continue;
    const ChainPose<double> p = chain_pose(m.geometry(), ik.q_theta);
    const Eigen::Vector2d bottom = p.heel - p.tip;
    if (bottom.x() > 0.0 && bottom.y() >= bottom.norm() * std::sin(clearance)) return true;
  }
  return false;
}

/// The settings of a deterministic multi-pass run.
ExcavationOptions deterministic(int passes) {
  ExcavationOptions o = test::deterministic_excavation(passes);
  o.keep_log = false;
  return o;
}

global::GlobalTask shallow_trench_task() {
  global::GlobalTask task;
  task.terrain = flat_task(0.3, 7.6, 9.0);
  task.start_q_theta << 1.2, -0.760963554, 2.096140432, -0.134390352;
  return task;
}

}  // namespace

TEST_CASE("goal: the target where a digging pose reaches it, walls at most the wall slope", "[excavation][goal]") {
  const Model& m = default_model();
  const HeightProfile ground = flat_ground();
  ExcavationGoalOptions o;
  const ExcavationGoal g = achievable_goal(m, flat_task(3.0, 4.5, 9.5), ground, 0.0, o);
  const double drop = std::tan(o.max_wall_slope) * g.goal.spacing();
  double steepest = 0.0;
  for (Eigen::Index i = 0; i + 1 < g.goal.size(); ++i)
    steepest = std::max(steepest, std::abs(g.goal.heights()(i + 1) - g.goal.heights()(i)));
  CHECK(steepest <= drop + 1e-9);
  for (Eigen::Index i = 0; i < g.goal.size(); ++i) {
    const double x = g.goal.x_at(i), z = g.goal.heights()(i);
    CHECK(z <= ground.height(x) + 1e-12);
    CHECK(z >= g.target.heights()(i) - 1e-12);
    // Independently of the stroke scan: where the reach raised the goal, inverse kinematics
    // finds a digging pose at the goal and none at the target.
    if (x > 4.5 && x < 9.5 && g.reach_floor(i) + o.reach_margin > g.target.heights()(i) + 0.05 &&
        z == Approx(g.reach_floor(i) + o.reach_margin).margin(1e-12)) {
      INFO("x = " << x);
      CHECK(digging_pose_by_ik(m, x, z - 0.5 * o.reach_margin, o.digging_clearance));
      CHECK_FALSE(digging_pose_by_ik(m, x, g.target.heights()(i), o.digging_clearance + 0.02));
    }
  }
  // At z = -3 the far part of the region is beyond a digging pose: the goal departs there and
  // at the near wall, and equals the target over most of the region.
  REQUIRE_FALSE(g.departures.empty());
  CHECK(g.unreachable_area > 0.05);
  CHECK(g.target_fraction >= 0.6);
  CHECK(g.height(7.0) == Approx(-3.0));
  CHECK(g.height(9.45) > -2.0);
}

TEST_CASE("goal: a shallow target is reached everywhere but at the walls", "[excavation][goal]") {
  const Model& m = default_model();
  ExcavationGoalOptions o;
  const ExcavationGoal g = achievable_goal(m, flat_task(0.4, 4.5, 9.5), flat_ground(), 0.0, o);
  CHECK(g.unreachable_area == Approx(0.0).margin(1e-12));
  CHECK(g.target_fraction >= 0.93);
  // Nothing outside the region is dug: each wall leaves the ground at the region's edge and
  // falls at the wall slope until it meets the target, a triangle inside the region.
  const auto check_walls = [&](const ExcavationGoal& goal, double slope) {
    const double h = goal.goal.spacing(), s = std::tan(slope);
    for (const double edge : {4.5, 9.5}) {
      const double inward = edge < 7.0 ? 1.0 : -1.0;
      CHECK(goal.height(edge - inward * 0.5 * h) == Approx(0.0).margin(1e-12));
      for (double u = 0.0; u <= 0.4 / s - h; u += 0.2 * h) {  // the last cell bends onto the floor
        INFO("edge " << edge << ", " << u << " m inside");
        CHECK(goal.height(edge + inward * u) == Approx(-s * u).margin(1e-9));
      }
    }
    const double run_inside = 0.4 / s;
    const double triangle = 0.5 * run_inside * run_inside * s;
    CHECK(goal.wall_area == Approx(2.0 * triangle).epsilon(0.15).margin(2e-3));
  };
  check_walls(g, o.max_wall_slope);
  // A region off the 5 cm grid gets a grid of its own: nodes on both edges, walls from there.
  const ExcavationGoal odd = achievable_goal(m, flat_task(0.4, 4.537, 9.481), flat_ground(), 0.0, o);
  CHECK(odd.goal.spacing() <= o.spacing + 1e-12);
  for (const double edge : {4.537, 9.481}) {
    const double inward = edge < 7.0 ? 1.0 : -1.0, s = std::tan(o.max_wall_slope);
    INFO("edge " << edge);
    CHECK(odd.height(edge) == Approx(0.0).margin(1e-9));
    CHECK(odd.height(edge - inward * 0.02) == Approx(0.0).margin(1e-12));
    CHECK(odd.height(edge + inward * 0.5 * odd.goal.spacing()) == Approx(-0.5 * s * odd.goal.spacing()).margin(1e-9));
    CHECK(odd.height(edge + inward * 0.3) == Approx(-0.4).margin(1e-9));
  }
  // Loose soil: a 35-degree wall takes more.
  o.max_wall_slope = 35.0 * M_PI / 180.0;
  const ExcavationGoal loose = achievable_goal(m, flat_task(0.4, 4.5, 9.5), flat_ground(), 0.0, o);
  check_walls(loose, o.max_wall_slope);
  CHECK(loose.wall_area > 5.0 * g.wall_area);
  CHECK(loose.target_fraction < g.target_fraction);
  // Bad options and a region off the ground are errors.
  o.max_wall_slope = 2.0;
  CHECK_THROWS_WITH(achievable_goal(m, flat_task(0.4, 4.5, 9.5), flat_ground(), 0.0, o), Catch::Contains("max_wall_slope"));
  CHECK_THROWS_WITH(achievable_goal(m, flat_task(0.4, 4.5, 19.5), flat_ground(), 0.0, {}), Catch::Contains("outside the ground"));
}

TEST_CASE("pass planner: far-to-near windows of about one bucket, floors at the layer or the goal",
          "[excavation][pass]") {
  const Model& m = default_model();
  const HeightProfile ground = flat_ground();
  const ExcavationGoal g = achievable_goal(m, flat_task(1.5, 4.5, 9.5), ground, 0.0);
  PassPlannerOptions o;
  const double capacity_area = 1.27 / 1.4;
  PassWindow w;
  Terrain t;
  REQUIRE(plan_next_pass(ground, g, capacity_area, o, w, t));
  CHECK_NOTHROW(t.check());
  CHECK(w.x_hi == Approx(g.departures.back().second).margin(0.06));  // starts at the far wall
  CHECK_FALSE(w.grading);
  CHECK(w.x_hi - w.x_lo <= o.max_window + 1e-9);
  // The window holds about fill × V_max: a layer of layer_depth − floor_margin... as the floor says.
  CHECK(w.area == Approx(std::max(t.surface.integral(w.x_lo, w.x_hi) - t.target.integral(w.x_lo, w.x_hi), 0.0)));
  CHECK(w.area >= 0.8 * o.fill * capacity_area);
  // The floor: goal + floor_margin, kept wall_margin off the walls (the highest goal within
  // wall_margin, sampled finely here), and at most a layer deep.
  const auto highest_goal = [&](double x, double reach) {
    double z = g.height(x);
    for (int j = -40; j <= 40; ++j) z = std::max(z, g.height(x + reach * j / 40.0));
    return z;
  };
  // On the floor's knots: between them its spline cannot follow the top of a wall, which rises
  // 9 cm per knot there.
  const Eigen::VectorXd& knots = t.target.height_field().knots();
  for (Eigen::Index i = 0; i + 1 < knots.size(); ++i) {  // the last cell may be lowered (crossing)
    const double x = knots(i);
    const double expected =
        std::min(std::max(highest_goal(x, o.wall_margin) + o.floor_margin, -o.layer_depth), -1e-3);
    INFO("x = " << x << ", window [" << w.x_lo << ", " << w.x_hi << "]");
    CHECK(t.target.value(x) == Approx(expected).margin(0.02));
    // On the far wall that is wall_margin · tan(75°) ≈ 19 cm above the goal itself.
    if (x > g.departures.back().first + 0.1 && x < w.x_hi - 0.1)
      CHECK(t.target.value(x) > g.height(x) + o.floor_margin + 0.15);
  }
  // A wall wider than the overlap (3 m deep, 0.8 m at 75°): the window still reaches the
  // region's end, so that no band of soil is left on the wall's top.
  const ExcavationGoal deep = achievable_goal(m, flat_task(3.0, 4.5, 9.5), ground, 0.0);
  REQUIRE(deep.departures.back().second - deep.departures.back().first > o.overlap + 0.2);
  PassWindow wd;
  Terrain td;
  REQUIRE(plan_next_pass(ground, deep, capacity_area, o, wd, td));
  CHECK(wd.x_hi >= deep.x_max - 0.11);  // its last two nodes have no layer soil (wall_margin)
  PassPlannerOptions near = o;
  near.overlap = 0.1;  // then the rest of the wall lies beyond another overlap: left for later
  REQUIRE(plan_next_pass(ground, deep, capacity_area, near, wd, td));
  CHECK(wd.x_hi < deep.x_max - 0.1);
  // Nothing left above the goal: no pass.
  PassWindow none;
  Terrain unused;
  CHECK_FALSE(plan_next_pass(g.goal, g, capacity_area, o, none, unused));
  // A thin layer left: the grading pass, floor on the goal, window no longer than grading_window.
  Eigen::VectorXd thin = g.goal.heights();
  for (Eigen::Index i = 0; i < thin.size(); ++i) thin(i) = std::min(0.0, thin(i) + 0.15);
  const HeightProfile almost(g.goal.x_start(), g.goal.spacing(), thin);
  REQUIRE(plan_next_pass(almost, g, capacity_area, o, w, t));
  CHECK(w.grading);
  CHECK(w.x_hi - w.x_lo <= o.grading_window + o.overlap + 1e-9);
  CHECK(t.target.value(0.5 * (w.x_lo + w.x_hi)) == Approx(g.height(0.5 * (w.x_lo + w.x_hi))).margin(2e-3));
  // Its floor keeps grading_wall_margin off the walls: the highest goal within it, on the
  // floor's knots, where the layer allows.
  const Eigen::VectorXd& grading_knots = t.target.height_field().knots();
  int on_wall = 0;
  for (Eigen::Index i = 0; i + 1 < grading_knots.size(); ++i) {
    const double x = grading_knots(i);
    double highest = g.height(x);
    for (int j = 0; j <= 40; ++j)
      highest = std::max({highest, g.height(x + o.grading_wall_margin * j / 40.0),
                          g.height(x - o.grading_wall_margin * j / 40.0)});
    const double expected = std::min(std::max(highest, almost.height(x) - w.layer_depth), almost.height(x) - 1e-3);
    INFO("x = " << x);
    CHECK(t.target.value(x) == Approx(expected).margin(2e-3));
    on_wall += highest > g.height(x) + 0.02 ? 1 : 0;
  }
  CHECK(on_wall > 0);  // some knots are on the far wall
  o.layer_depth = -1.0;
  CHECK_THROWS_WITH(plan_next_pass(ground, g, capacity_area, o, w, t), Catch::Contains("layer_depth"));
}

TEST_CASE("pass planner: soil left on a wall, where a layer's floor keeps off, gets the grading pass",
          "[excavation][pass]") {
  const Model& m = default_model();
  const ExcavationGoal g = achievable_goal(m, flat_task(1.5, 4.5, 9.5), flat_ground(), 0.0);
  // 5 cm over the floor (less than floor_margin), and a band 0.4 m thick (vertically) on the far
  // wall: thicker than a grading pass takes, but a layer's floor keeps wall_margin off the wall.
  Eigen::VectorXd z = g.goal.heights();
  for (Eigen::Index i = 0; i < z.size(); ++i) {
    const double x = g.goal.x_at(i);
    if (x > 4.5 && x < 9.5) z(i) = std::min(0.0, z(i) + (x > 8.9 ? 0.4 : 0.05));
  }
  const HeightProfile ground(g.goal.x_start(), g.goal.spacing(), z);
  const double capacity_area = 1.27 / 1.4;
  PassPlannerOptions o;
  PassWindow w;
  Terrain t;
  REQUIRE(plan_next_pass(ground, g, capacity_area, o, w, t));
  CHECK(w.grading);
  CHECK(w.x_hi == Approx(9.5));
  // Its floor is the goal kept grading_wall_margin off the wall: the band comes off but a few cm.
  const double wall_x = 9.3;  // on the wall, 0.75 m below the ground
  CHECK(t.target.value(wall_x) < g.height(wall_x + o.grading_wall_margin) + 0.02);
  CHECK(t.target.value(wall_x) < ground.height(wall_x) - 0.3);
  // Without the rule the layer pass comes, and its floor leaves almost all the band.
  o.min_layer_fill = 0.0;
  REQUIRE(plan_next_pass(ground, g, capacity_area, o, w, t));
  CHECK_FALSE(w.grading);
  CHECK(w.area < 0.15 * capacity_area);
}

TEST_CASE("pass planner: a window set aside is not dug, the soil elsewhere is", "[excavation][pass]") {
  const Model& m = default_model();
  const HeightProfile ground = flat_ground();
  const ExcavationGoal g = achievable_goal(m, flat_task(1.5, 4.5, 9.5), ground, 0.0);
  const PassPlannerOptions o;
  const double capacity_area = 1.27 / 1.4;
  PassWindow first, next;
  Terrain t;
  REQUIRE(plan_next_pass(ground, g, capacity_area, o, first, t));
  // Set aside, the far window gives way to the next one toward the cabin, which may reach back
  // over it only by the overlap and still holds about a bucket of its own.
  REQUIRE(plan_next_pass(ground, g, capacity_area, o, next, t, {first}));
  CHECK(next.x_hi <= first.x_lo + o.overlap + 0.06);
  CHECK(next.x_lo < first.x_lo - 0.5);
  CHECK(next.area >= 0.8 * o.fill * capacity_area);
  CHECK_NOTHROW(t.check());
  // Everything set aside: no pass, as when nothing is left.
  PassWindow all;
  all.x_lo = g.x_min - 1.0;
  all.x_hi = g.x_max + 1.0;
  PassWindow none;
  Terrain unused;
  CHECK_FALSE(plan_next_pass(ground, g, capacity_area, o, none, unused, {all}));
  // A depth cap thinner than the layer makes the floor follow it; a bad one is an error.
  const HeightProfile thin(0.0, 0.5, Eigen::VectorXd::Constant(25, 0.2));
  PassWindow capped;
  REQUIRE(plan_next_pass(ground, g, capacity_area, o, capped, t, {}, &thin));
  CHECK(capped.layer_depth == Approx(0.2));
  for (double x = capped.x_lo; x <= capped.x_hi; x += 0.05) CHECK(t.target.value(x) >= -0.2 - 0.02);
  const HeightProfile bad(0.0, 0.5, Eigen::VectorXd::Constant(25, -0.2));
  CHECK_THROWS_WITH(plan_next_pass(ground, g, capacity_area, o, capped, t, {}, &bad), Catch::Contains("depth_cap"));
}

TEST_CASE("excavation: a shallow trench dug pass after pass to the end", "[excavation][multipass]") {
  const Model& m = default_model();
  const global::GlobalTask task = shallow_trench_task();
  ExcavationOptions options = deterministic(0);
  options.pass.fill = 0.3;  // a third of a bucket per window: two grading passes
  const ExcavationResult run = simulate_excavation(m, task, options);
  INFO(to_string(run.status) << ": " << run.message);
  REQUIRE(run.passes.size() >= 1);
  const double v_max = m.parameters().bucket_capacity.volume_max;
  // Every run states how it ended; this one reaches the goal or says what stopped it.
  CHECK((run.status == ExcavationStatus::target_reached || run.status == ExcavationStatus::stalled));
  // The soil is conserved: ground + bucket + dumped, to rounding.
  CHECK(std::abs(run.volume_balance) <= 1e-9);
  double removed = 0.0;
  for (const PassResult& p : run.passes) {
    removed += p.removed_volume;
    CHECK(p.stats.max_violation.max() <= 1e-3);
    CHECK(p.stats.max_applied_violation.max() <= 1e-3);
    CHECK(p.plan.success());
    // The plan time's split: the dig (its starting point within it) and the transfers, each
    // with its iterations, summed over the pass's plans.
    CHECK(p.dig_iterations >= p.plan.dig.iterations);
    CHECK(p.dig_iterations > 0);
    CHECK(p.transfer_iterations >= p.plan.approach.iterations + p.plan.carry.iterations);
    CHECK(p.dig_guess_time > 0.0);
    CHECK(p.dig_guess_time <= p.dig_time);
    CHECK(p.dig_time + p.transfer_time <= p.plan_time);
    CHECK(p.plan_time >= p.plan.plan_time);
    CHECK((p.replans == 0) == (p.replan_cause == ReplanCause::none));  // a pass that re-planned says why
    CHECK(p.window.x_lo >= task.terrain.x_min - 1e-9);
    CHECK(p.window.x_hi <= task.terrain.x_max + 1e-9);
  }
  CHECK(removed == Approx(run.total_volume()).margin(1e-9));  // what left the ground was dumped
  const GoalGap gap = goal_gap(run.surfaces.back(), run.goal);
  CHECK(gap.remaining_area * m.geometry().bucket_width <= 0.05 * v_max + 1e-9);
  INFO("gap mean |z - goal| " << gap.mean_abs << ", max above " << gap.max_above << ", max below " << gap.max_below
                               << ", passes " << run.passes.size());
  // target_reached promises grade_tolerance everywhere (measured 0.044 m above and 0.086 m
  // below at worst, a wall; 0.080 and 0.086 m with unbounded steps and the C² timing); the mean
  // is the finer measure (measured 7.3 mm).
  CHECK(gap.max_above <= options.grade_tolerance);
  CHECK(gap.max_below <= options.grade_tolerance);
  CHECK(gap.mean_abs <= 0.015);
  CHECK(run.passes.size() >= 2);
  CHECK(run.passes.size() <= 5);
}

TEST_CASE("excavation: max_passes and stalled are reported", "[excavation][multipass]") {
  const Model& m = default_model();
  global::GlobalTask task = shallow_trench_task();
  ExcavationOptions options = deterministic(1);
  options.pass.fill = 0.3;
  const ExcavationResult one = simulate_excavation(m, task, options);
  CHECK(one.status == ExcavationStatus::max_passes);
  CHECK(one.ok());
  REQUIRE(one.passes.size() == 1);
  CHECK(one.passes[0].remaining_volume > 0.05);
  // Every pass "removes too little" when a pass must remove 100 buckets: stalled after two.
  // Without the pass guard, whose first stop over a window does not count (its own test below).
  options = deterministic(5);
  options.pass.fill = 0.3;
  options.stall_fraction = 100.0;
  options.guard_depth = options.guard_outside_depth = std::numeric_limits<double>::infinity();
  global::GlobalTask deeper = task;
  deeper.terrain = flat_task(0.8, 7.0, 9.0);
  const ExcavationResult stalled = simulate_excavation(m, deeper, options);
  CHECK(stalled.status == ExcavationStatus::stalled);
  CHECK(stalled.passes.size() == 2);
  CHECK_THAT(stalled.message, Catch::Contains("passes 1 and 2"));
  CHECK_FALSE(stalled.ok());
  // A window whose pass removed too little is set aside: the second pass digs elsewhere (it may
  // reach back over the first by the overlap, as after a failed plan). A plant that neither cuts
  // nor fills its bucket leaves the ground as it was, so without that rule the second pass
  // would plan the very same window.
  options.stall_fraction = 0.1;
  options.plant.terrain_cut = options.plant.payload = false;
  const ExcavationResult idle = simulate_excavation(m, deeper, options);
  CHECK(idle.status == ExcavationStatus::stalled);
  REQUIRE(idle.passes.size() == 2);
  CHECK(idle.passes[0].removed_volume == 0.0);
  const PassWindow& w1 = idle.passes[0].window;
  const PassWindow& w2 = idle.passes[1].window;
  INFO("windows [" << w1.x_lo << ", " << w1.x_hi << "] and [" << w2.x_lo << ", " << w2.x_hi << "]");
  CHECK(w2.x_hi <= w1.x_lo + options.pass.overlap + 0.06);
  CHECK(w2.x_lo < w1.x_lo - 0.3);
  // Nothing to dig: reached before any pass.
  task.terrain = flat_task(0.0, 6.5, 9.0);
  const ExcavationResult nothing = simulate_excavation(m, task, deterministic(0));
  CHECK(nothing.status == ExcavationStatus::target_reached);
  CHECK(nothing.passes.empty());
  options.passes = -1;
  CHECK_THROWS_WITH(simulate_excavation(m, task, options), Catch::Contains("passes"));
  options.passes = 1;
  options.window_retries = -1;
  CHECK_THROWS_WITH(simulate_excavation(m, task, options), Catch::Contains("window_retries"));
  options.window_retries = 2;
  options.pass_dig_mu_strategy = "probing";  // an oracle, not a barrier update
  CHECK_THROWS_WITH(simulate_excavation(m, task, options), Catch::Contains("pass_dig_mu_strategy"));
}

TEST_CASE("excavation: a window whose plans fail gives way to others before plan_failed", "[excavation][multipass]") {
  const Model& m = default_model();
  global::GlobalTask task = shallow_trench_task();
  task.terrain = flat_task(0.8, 6.0, 9.0);  // room for several windows
  ExcavationOptions options = deterministic(3);
  options.pass.fill = 0.3;
  options.planner.dig.solver.max_iterations = 2;  // every dig NLP stops short
  const ExcavationResult run = simulate_excavation(m, task, options);
  CHECK(run.status == ExcavationStatus::plan_failed);
  REQUIRE(run.passes.size() == 1);
  const PassResult& p = run.passes.front();
  // Coarser field, longer budget, then window_retries other windows, each a new plan.
  CHECK(p.replans == 2 + options.window_retries);
  CHECK(p.replan_cause == ReplanCause::failed);
  // Every plan counts: each dig NLP is solved twice (the heel screening fails short of its
  // optimum) within its budget, 2 iterations, or 4 × 2 with the longer budget.
  CHECK(p.dig_iterations == 2 * 2 * (2 + options.window_retries) + 2 * 8);
  CHECK_THAT(run.message, Catch::Contains("pass 1: max_iterations"));
  CHECK_THAT(run.message, Catch::Contains("2 windows tried before it failed too"));
  CHECK(std::abs(run.volume_balance) <= 1e-12);  // nothing was dug
  options.window_retries = 0;
  const ExcavationResult at_once = simulate_excavation(m, task, options);
  CHECK(at_once.status == ExcavationStatus::plan_failed);
  REQUIRE(at_once.passes.size() == 1);
  CHECK(at_once.passes.front().replans == 2);
  CHECK_THAT(at_once.message, !Catch::Contains("windows tried"));
  // The layer is sized by the soil the job is told: a surveyed hard clay thins it.
  CHECK(at_once.passes.front().window.layer_depth == Approx(options.pass.layer_depth));
  Soil clay{};
  clay.cohesion = 100000.0;
  options.planning_soil = clay;
  const ExcavationResult told = simulate_excavation(m, task, options);
  REQUIRE(told.passes.size() == 1);
  CHECK(told.passes.front().window.layer_depth < 0.8 * options.pass.layer_depth);
  CHECK(told.passes.front().window.layer_depth >= options.layer_force.min_depth);
}

TEST_CASE("excavation: the pass guard stops a bucket pulled down through the goal and lifts it out",
          "[excavation][multipass][guard]") {
  const Model& m = default_model();
  const global::GlobalTask task = shallow_trench_task();  // goal 0.3 m down over [7.6, 9.0]
  // A soft layer from 0.15 to 0.42 m deep gives way under a bucket that presses down into it:
  // 150 kN pull the tip down while it moves down there (more than the boom holds), none at
  // rest, rising, or below the layer.
  const auto soft = [&m](double, const Eigen::Vector4d& q, const Eigen::Vector4d& qdot) -> Eigen::Vector4d {
    const Matrix34<double> J = tip_jacobian(m.geometry(), q);
    const double z = tip_pose(m.geometry(), q)(1);
    if (!(z < -0.15 && z > -0.42 && J.row(1).dot(qdot) < -0.02)) return Eigen::Vector4d::Zero();
    return J.topRows<2>().transpose() * Eigen::Vector2d(0.0, -1.5e5);
  };
  // The cross-section dug below the goal, m².
  const auto over_dug = [](const ExcavationResult& r) {
    const HeightProfile& g = r.surfaces.back();
    double area = 0.0;
    for (double x = r.goal.x_min; x <= r.goal.x_max; x += 0.01) area += 0.01 * std::max(0.0, r.goal.height(x) - g.height(x));
    return area;
  };
  const auto deepest_at = [](const ExcavationResult& r) {
    const HeightProfile& g = r.surfaces.back();
    double worst = -1.0, at = 0.0;
    for (double x = r.goal.x_min; x <= r.goal.x_max; x += 0.01)
      if (r.goal.height(x) - g.height(x) > worst) worst = r.goal.height(x) - g.height(x), at = x;
    return at;
  };
  ExcavationOptions options = deterministic(1);
  options.keep_log = true;
  options.plant.external.callback = soft;
  const ExcavationResult guarded = simulate_excavation(m, task, options);
  REQUIRE(guarded.passes.size() == 1);
  const PassResult& p = guarded.passes.front();
  INFO(to_string(guarded.status) << ": " << guarded.message << "; gap below " << p.gap.max_below << " at x = "
                                 << deepest_at(guarded) << ", over-dug " << over_dug(guarded) << " m2");
  CHECK(p.stop == PassStop::below_goal);
  CHECK(p.stop_time > p.start_time);
  CHECK(p.stop_time < p.end_time);
  CHECK(p.retreat.success());
  CHECK(guarded.status != ExcavationStatus::plan_failed);
  CHECK(std::abs(guarded.volume_balance) < 1e-6);
  REQUIRE(!guarded.log.empty());
  // Stopped when the tip was guard_depth (0.08) below the goal. The dive down the far wall meets
  // the layer fast, and the layer keeps pulling the falling bucket down through the hold, at
  // most to its bottom, 0.12 m below the goal (measured 0.13 m at the end).
  const auto at_stop = std::find_if(guarded.log.begin(), guarded.log.end(),
                                    [&](const ClosedLoopSample& s) { return s.t >= p.stop_time - 1e-9; });
  REQUIRE(at_stop != guarded.log.end());
  const Eigen::Vector3d tip_at_stop = m.tip_pose(at_stop->q_theta);
  CHECK(guarded.goal.height(tip_at_stop(0)) - tip_at_stop(1) <= options.guard_depth + 0.01);
  CHECK(p.gap.max_below <= 0.42 - 0.3 + 0.03);
  CHECK(guarded.log.back().tip(2) > 1.0);  // out of the soil, at the dump pose

  // Without the guard the reference drags the bucket through the layer all along the pass.
  ExcavationOptions off = options;
  off.guard_depth = off.guard_outside_depth = std::numeric_limits<double>::infinity();
  const ExcavationResult unguarded = simulate_excavation(m, task, off);
  REQUIRE(unguarded.passes.size() == 1);
  INFO("unguarded: over-dug " << over_dug(unguarded) << " m2");
  CHECK(unguarded.passes.front().stop == PassStop::none);
  CHECK(over_dug(guarded) < 0.5 * over_dug(unguarded));  // measured 0.002 against 0.030 m²

  // The next pass over that window plans carefully: into the soil from rest.
  options.passes = 2;
  options.keep_log = false;
  const ExcavationResult again = simulate_excavation(m, task, options);
  REQUIRE(again.passes.size() == 2);
  CHECK(again.passes[0].stop == PassStop::below_goal);
  CHECK(again.passes[0].plan.join_velocity_dig_start.norm() > 1e-3);
  CHECK(again.passes[1].plan.join_velocity_dig_start.norm() == 0.0);

  options.guard_offset = -1.0;
  CHECK_THROWS_WITH(simulate_excavation(m, task, options), Catch::Contains("guard"));
}
