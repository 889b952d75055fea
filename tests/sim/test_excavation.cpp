// Closed-loop excavation end to end: one pass of each shipped scenario through
// simulate_excavation against the acceptance thresholds; the log is consistent with the definition
// of its disturbance; a buried rock and sensor noise during the dig break no limit of the local plans and
// produce no NaN; scenario files with a bad key or value fail with a message naming it.
//
// Nothing here depends on the wall clock: the local planner runs on its iteration budgets only
// (LocalPlannerOptions::max_time = 0, which also drops the cold-start time budget) and the
// global planner's NLPs have no time limit, so every result is the same on a loaded machine
// or under the sanitizers. Solve times and the realtime factor are benchmarks, not tests.
#include "sim/excavation_fixture.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/global/global_planner.hpp>
#include <excaplan/io/json.hpp>
#include <excaplan/io/scenario_json.hpp>
#include <excaplan/sim/closed_loop.hpp>
#include <excaplan/sim/excavation.hpp>
#include <excaplan/sim/scenario_generator.hpp>
#include <excaplan/local/global_reference.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <limits>
#include <string>
#include <vector>

using namespace excaplan;

namespace {

std::string scenario_file(const std::string& name) {
  return std::string(EXCAPLAN_SOURCE_DIR) + "/examples/scenarios/" + name + ".json";
}

bool finite(const ClosedLoopSample& s) {
  return std::isfinite(s.t) && s.q_theta.allFinite() && s.qdot_theta.allFinite() && s.q_L.allFinite() &&
         s.qdot_L.allFinite() && s.u.allFinite() && s.d.allFinite() && s.dh.allFinite() &&
         s.q_L_global.allFinite() && s.q_L_local.allFinite() && s.tip.allFinite() && s.tip_global.allFinite() &&
         std::isfinite(s.power) && s.flow.allFinite() && std::isfinite(s.payload_kg);
}

bool finite(const ClosedLoopStats& s) {
  return std::isfinite(s.max_violation.force) && std::isfinite(s.max_violation.power) &&
         std::isfinite(s.max_violation.stroke) && std::isfinite(s.max_violation.flow) &&
         std::isfinite(s.tip_rms_error()) && std::isfinite(s.observer_rel_rms_error()) &&
         std::isfinite(s.tip_square_error_sum) && std::isfinite(s.observer_error_square_sum) &&
         std::isfinite(s.disturbance_square_sum);
}

void check_violations(const local::FamilyViolation& v, double bound = 1e-3) {
  CHECK(v.force <= bound);
  CHECK(v.power <= bound);
  CHECK(v.stroke <= bound);
  CHECK(v.flow <= bound);
}

/// Residuals of eq. (2) along a log with one sample per plant step (see the test case).
struct DynamicsResidual {
  std::vector<double> with_d;     ///< |M_0 qddot_fd + h_0 − J^T u − d|_inf / scale per step
  std::vector<double> without_d;  ///< the same without d (how much d matters)
};

DynamicsResidual dynamics_residual(const Model& m, const std::vector<ClosedLoopSample>& log, double dt) {
  DynamicsResidual r;
  for (std::size_t k = 0; k + 1 < log.size(); ++k) {
    const ClosedLoopSample& a = log[k];
    const ClosedLoopSample& b = log[k + 1];
    const Eigen::Vector4d qdd = (b.qdot_theta - a.qdot_theta) / dt;
    const Eigen::Vector4d J = m.linkage().evaluate_angles(a.q_theta).dL_dtheta;
    const Eigen::Vector4d Jt_u = J.cwiseProduct(a.u);
    const Eigen::Vector4d lhs = m.joint_dynamics().inverse_dynamics(a.q_theta, a.qdot_theta, qdd, 0.0);
    const double scale = std::max(Jt_u.cwiseAbs().maxCoeff(), a.d.cwiseAbs().maxCoeff());
    r.with_d.push_back((lhs - Jt_u - a.d).cwiseAbs().maxCoeff() / scale);
    r.without_d.push_back((lhs - Jt_u).cwiseAbs().maxCoeff() / scale);
  }
  return r;
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[std::size_t(q * double(v.size() - 1))];
}

}  // namespace

TEST_CASE("excavation: one pass of each shipped scenario meets the issue's thresholds", "[excavation]") {
  const std::string name = GENERATE(as<std::string>{}, "shallow", "deep");
  INFO(name);
  const io::Scenario sc = io::load_scenario(scenario_file(name));
  const Model model(sc.machine);
  const ExcavationOptions options = test::deterministic_one_pass(sc);
  const ExcavationResult run = simulate_excavation(model, sc.task, options);
  INFO(to_string(run.status) << ": " << run.message);
  // Neither pass breaks a limit with the pump-limited plant (a run beyond one would end
  // limits_exceeded and say so).
  REQUIRE(run.ok());
  REQUIRE(run.passes.size() == 1);
  const ClosedLoopStats& st = run.stats;
  const bool deep = name == "deep";
  // What the plant did (M3): its realised pump flows and power, every plant step, against the
  // machine's limits.
  const Limits& lim = model.limits();
  std::vector<double> flow_ratio, power_ratio;
  for (const ClosedLoopSample& s : run.log) {
    flow_ratio.push_back(std::max(s.flow(0) / lim.pump_flow_max(0), s.flow(1) / lim.pump_flow_max(1)));
    power_ratio.push_back(s.power / lim.power_max);
  }
  REQUIRE(!flow_ratio.empty());
  const double flow_max = *std::max_element(flow_ratio.begin(), flow_ratio.end());
  const double power_max = *std::max_element(power_ratio.begin(), power_ratio.end());
  INFO(std::setprecision(10) << "tip RMS " << st.tip_rms_error() << " m, observer " << st.observer_rel_rms_error()
                             << ", volume " << run.total_volume() << " m3, plan violation " << st.max_violation.max()
                             << ", applied " << st.max_applied_violation.max() << ", infeasible stages "
                             << st.infeasible_stages << "; plant flow / limit: max " << flow_max << ", p99 "
                             << quantile(flow_ratio, 0.99) << "; power / limit: max " << power_max << ", p99 "
                             << quantile(power_ratio, 0.99) << "; flow-limited " << st.flow_limited_time << " s");
  CHECK(st.plant_failures == 0);
  CHECK(st.mpc_calls > 0);
  CHECK(st.mpc_unusable == 0);
  // Thresholds at about 1.5x what this code measures (deterministic budgets, one pass over the
  // whole region; shallow / deep), measured at 2b56b85:
  // - returned plans and what the plant was given and did: measured 0 / 1.5e-16 and 0 / 6e-16
  //   (the feasibility filter's own test holds them to 1e-9): bound 1e-6, not 1e-3;
  check_violations(st.max_violation, 1e-6);
  check_violations(st.max_applied_violation, 1e-6);
  CHECK(run.ok() == (st.max_applied_violation.max() <= 1e-3 && st.max_violation.max() <= 1e-3));
  // - every stage the filter saw could be made feasible (the starts are feasible): measured 0;
  CHECK(st.infeasible_stages == 0);
  // - tip RMS measured 1.82 / 2.77 cm: bounds 2.7 / 4.2 cm (were 5 cm);
  CHECK(st.tip_rms_error() <= (deep ? 0.042 : 0.027));
  // - observer RMS(dh - d) / RMS(d) measured 0.028 / 0.048: bounds 0.042 / 0.072 (were 0.2);
  CHECK(st.observer_rel_rms_error() <= (deep ? 0.072 : 0.042));
  // - volume: measured 1.27 m3 = V_max on both (the bucket full): at least 95 % of it.
  const double v_max = model.parameters().bucket_capacity.volume_max;
  CHECK(run.total_volume() >= 0.95 * v_max);
  CHECK(run.total_volume() <= v_max + 1e-9);
  // - the plant's pumps (pump-limited, on by default) never deliver more than their flow:
  //   measured max 0.919 / 1.000 (p99 0.887 / 0.963), deep at the limit for 0.154 s; a small tolerance for the sample at the end of a step; and the
  //   run works them (at least 0.6 / 0.95 of the flow at its peak), so the bound is not vacuous;
  CHECK(flow_max <= 1.0 + 1e-6);
  CHECK(flow_max >= (deep ? 0.95 : 0.6));
  // - nor more power than the engine's: measured max 0.454 / 0.792 (p99 0.333 / 0.543).
  CHECK(power_max <= 1.0 + 1e-6);
  // The soil in the bucket came out of the terrain: the bucket width times the area the pass
  // cut is at least the payload (more when the bucket overflowed and the excess spilled).
  REQUIRE(run.surfaces.size() == 2);
  const HeightProfile& before = run.surfaces[0];
  const double cut = model.geometry().bucket_width * before.volume_between(run.surfaces[1], before.x_start(), before.x_end());
  CHECK(cut >= run.total_volume() - 1e-9);
  CHECK(run.passes[0].gap.max_above > 0.0);  // one pass reaches neither target
  CHECK(run.log.size() == std::size_t(st.plant_steps));
  bool all_finite = finite(st);
  for (const ClosedLoopSample& s : run.log) all_finite = all_finite && finite(s);
  CHECK(all_finite);
}

TEST_CASE("excavation: log consistency, the logged d closes M_0 qddot + h_0 = J^T u + d along the run", "[excavation][dynamics]") {
  // A consistency test of the log, not of the physics: d is defined by this balance, so it
  // checks the bookkeeping (sign, convention, sampling) and the integration. The force laws
  // inside d are checked against their formulas in test_plant_physics.cpp.
  // Deep, one pass: soil, friction, end stops and a payload of up to ~2 t all in d.
  const io::Scenario sc = io::load_scenario(scenario_file("deep"));
  const Model model(sc.machine);
  ExcavationOptions options = test::deterministic_one_pass(sc);
  options.loop.log_every = 1;  // consecutive rows are consecutive plant steps
  const ExcavationResult run = simulate_excavation(model, sc.task, options);
  REQUIRE((run.ok() || run.status == ExcavationStatus::limits_exceeded));
  REQUIRE(run.log.size() > 1000);
  for (std::size_t k = 0; k + 1 < run.log.size(); ++k) REQUIRE(run.log[k + 1].t - run.log[k].t == Approx(sc.sim.dt_plant));

  // d is the disturbance w.r.t. the payload-free model at the start of each step (closed_loop.hpp:
  // d = M_0 qddot_k + h_0 − J^T u_k with qddot_k the plant's acceleration there, u_k the applied
  // force held over the step). The forward difference of the logged velocities over one RK4
  // step is the step's weighted mean acceleration, qddot_k + dt/2 · dddot q + O(dt²), so the
  // residual is M_0 · dt/2 · dddot q: dt times the bandwidth of the forces relative to them,
  // small while they change smoothly (measured median 2e-5 of the force scale), larger where
  // friction or soil contact switch, or the pump limit cuts a cylinder's flow, within a step
  // (measured p99 3.9e-4, max 0.061 with the pump-limited plant).
  const DynamicsResidual r = dynamics_residual(model, run.log, sc.sim.dt_plant);
  const double median = quantile(r.with_d, 0.5), p99 = quantile(r.with_d, 0.99);
  const double worst = *std::max_element(r.with_d.begin(), r.with_d.end());
  const double median_without = quantile(r.without_d, 0.5);
  INFO("dynamics residual / force scale: median " << median << ", p99 " << p99 << ", max " << worst
                                                  << "; without d: median " << median_without);
  CHECK(median <= 2e-4);
  CHECK(p99 <= 5e-3);
  CHECK(worst <= 0.1);
  // d is what closes the balance (sign and convention): without it the residual is the
  // disturbance itself (gravity of the payload, soil, friction), orders of magnitude larger.
  CHECK(median_without >= 30.0 * median);
}

TEST_CASE("excavation: a buried rock and sensor noise during the dig break no limit and produce no NaN",
          "[excavation][disturbance]") {
  const io::Scenario sc = io::load_scenario(scenario_file("shallow"));
  const Model model(sc.machine);
  const ExcavationOptions base = test::deterministic_one_pass(sc);
  const global::GlobalPlanner planner(model, base.planner);
  const global::GlobalPlan plan = planner.plan(sc.task, nlp::Backend::ipopt);
  REQUIRE(plan.success());
  REQUIRE(plan.has_trajectory);
  const GlobalReference reference(plan.trajectory, 0.0);

  // The rock: halfway through the dig (phase 2), the tip meets a fixed 80 kN force against its
  // planned velocity there, for 0.5 s, as a joint-space step J_E^T F at the planned pose
  // (PlantOptions::external; neither planner knows of it, the observer has to find it).
  // Measured: up to 120 kN every local plan holds every limit (tip RMS 8 cm); at 150 kN plans
  // leave the force and flow limits by 4-5 %.
  const double T1 = plan.durations[0], T2 = plan.durations[1];
  const double t_rock = T1 + 0.5 * T2, rock_duration = 0.5;
  const local::ReferencePoint g = reference.evaluate(t_rock);
  const Eigen::Vector4d q_rock = model.joint_angles(g.q);
  const Eigen::Vector4d qdot_rock = g.qdot.cwiseQuotient(model.linkage().evaluate_angles(q_rock).dL_dtheta);
  const Eigen::Matrix<double, 2, 4> J_xz = tip_jacobian(model.geometry(), q_rock).topRows<2>();
  const Eigen::Vector2d v_tip = J_xz * qdot_rock;
  REQUIRE(v_tip.norm() > 0.05);  // the bucket is moving through the soil there
  REQUIRE(model.tip_pose(q_rock)(1) < sc.task.terrain.surface_height(model.tip_pose(q_rock)(0)) - 0.1);
  const Eigen::Vector2d F_rock = -80e3 * v_tip.normalized();
  const Eigen::Vector4d step = J_xz.transpose() * F_rock;

  PlantOptions po = base.plant;
  po.external.step_value = step;
  po.external.step_time = t_rock;
  po.external.step_duration = rock_duration;
  po.noise.position_std = Eigen::Vector4d::Constant(1e-4);  // rad, an encoder's resolution
  po.noise.velocity_std = Eigen::Vector4d::Constant(2e-3);  // rad/s
  po.noise.seed = 11;
  const Terrain& region = sc.task.terrain;
  Plant plant(model, region.surface.to_profile(0.0, 12.0, base.terrain_spacing), po, sc.task.start_q_theta);
  ClosedLoop loop(model, plant, reference, base.loop);

  // Shortened: to 0.5 s past the end of the dig (the rock and the loaded curl out of the soil);
  // one local-plan period at a time, so that every plan is inspected.
  const double t_end = T1 + T2 + 0.5;
  const int periods = int(std::ceil(t_end / base.loop.dt_mpc));
  ClosedLoopStats stats;
  std::vector<ClosedLoopSample> log;
  local::FamilyViolation worst;
  int unusable = 0;
  for (int i = 1; i <= periods; ++i) {
    loop.run(i * base.loop.dt_mpc, stats, &log);
    const local::LocalPlan& p = loop.planner().last_plan();
    if (!p.usable()) ++unusable;
    worst.merge(p.violation);
  }
  CHECK(stats.mpc_calls == periods);
  CHECK(unusable == 0);
  CHECK(stats.mpc_unusable == unusable);  // the loop's own count agrees
  CHECK(stats.plant_failures == 0);
  check_violations(worst);
  check_violations(stats.max_violation);
  bool all_finite = finite(stats);
  for (const ClosedLoopSample& s : log) all_finite = all_finite && finite(s);
  CHECK(all_finite);
  CHECK(plant.payload_volume() > 0.0);  // it dug on through the rock

  // The observer reacts: along the rock's direction, its estimate moves by most of the step
  // (time constant 1/K_E = 20 ms), as the true d does.
  const Eigen::Vector4d dir = step.normalized();
  auto mean_along = [&](double t0, double t1, bool estimate) {
    double sum = 0.0;
    int n = 0;
    for (const ClosedLoopSample& s : log)
      if (s.t >= t0 && s.t < t1) {
        sum += dir.dot(estimate ? s.dh : s.d);
        ++n;
      }
    return n ? sum / n : std::numeric_limits<double>::quiet_NaN();
  };
  const double before_hat = mean_along(t_rock - 0.1, t_rock, true), after_hat = mean_along(t_rock + 0.1, t_rock + 0.3, true);
  const double before_true = mean_along(t_rock - 0.1, t_rock, false), after_true = mean_along(t_rock + 0.1, t_rock + 0.3, false);
  const double size = step.norm();
  INFO("rock |step| " << size << ": estimate moved " << after_hat - before_hat << ", truth " << after_true - before_true
                      << "; tip rms " << stats.tip_rms_error() << ", observer rel rms " << stats.observer_rel_rms_error());
  CHECK(after_hat - before_hat >= 0.5 * size);
  CHECK(std::abs((after_hat - before_hat) - (after_true - before_true)) <= 0.2 * size);
}

TEST_CASE("excavation: scenario files with a bad key or value fail with a message naming it", "[excavation][scenario]") {
  using Catch::Contains;
  // The reader excaplan_sim uses (io::load_scenario), on files.
  const std::string bad_key = std::string(EXCAPLAN_SOURCE_DIR) + "/tests/data/bad_key_scenario.json";
  CHECK_THROWS_WITH(io::load_scenario(bad_key), Contains("unknown key 'terrain.x_maxx'") && Contains(bad_key));

  const std::string dir = std::string(EXCAPLAN_BINARY_DIR) + "/tests/";
  const io::Json shallow = io::read_json_file(scenario_file("shallow"));
  auto write = [&](const std::string& name, const std::string& text) {
    const std::string path = dir + name;
    std::ofstream(path) << text;
    return path;
  };
  auto error_of = [&](const std::string& path) -> std::string {
    try {
      io::load_scenario(path);
    } catch (const excaplan::invalid_argument& e) {
      return e.what();
    }
    return "";
  };

  // A machine file with a negative bucket width, named by the scenario.
  io::Json machine = io::read_json_file(std::string(EXCAPLAN_SOURCE_DIR) + "/data/hx300l_class.json");
  machine["geometry"]["bucket_width"] = -1.4;
  const std::string machine_path = write("excavation_bad_machine.json", machine.dump(2));
  io::Json j = shallow;
  j["machine"] = machine_path;
  const std::string bad_machine = write("excavation_bad_width_scenario.json", j.dump(2));
  CHECK_THAT(error_of(bad_machine), Contains("key 'machine'") && Contains("geometry.bucket_width") && Contains(bad_machine));

  // A number spelled as a string ("nan"), and a negative time step.
  j = shallow;
  j["swing_dig"] = "nan";
  CHECK_THAT(error_of(write("excavation_nan_string_scenario.json", j.dump(2))), Contains("'swing_dig' must be a number"));
  j = shallow;
  j["sim"]["dt_plant"] = -1e-3;
  CHECK_THAT(error_of(write("excavation_negative_dt_scenario.json", j.dump(2))), Contains("sim.dt_plant"));
  j = shallow;
  j["passes"] = -2;
  CHECK_THAT(error_of(write("excavation_negative_passes_scenario.json", j.dump(2))), Contains("'passes' must be a positive integer"));
  // A bare NaN is not JSON: the message names the file.
  std::string text = shallow.dump(2);
  const std::string key = "\"swing_dig\": 0.0";
  REQUIRE(text.find(key) != std::string::npos);
  text.replace(text.find(key), key.size(), "\"swing_dig\": NaN");
  const std::string nan_literal = write("excavation_nan_literal_scenario.json", text);
  CHECK_THAT(error_of(nan_literal), Contains(nan_literal) && Contains("not valid JSON"));
}

TEST_CASE("closed loop: a stop test ends run() after the step it first returns true", "[excavation][guard]") {
  const Model& model = test::default_model();
  const Eigen::Vector4d q0(0.0, -0.6, 1.9, -0.4);
  PlantOptions po;
  po.soil = false;
  Plant plant(model, po, q0);
  local::ReferencePoint hold;
  hold.q = model.cylinder_lengths(q0);
  const auto reference = local::make_function_reference([hold](double) noexcept { return hold; });
  ClosedLoop loop(model, plant, reference);
  ClosedLoopStats stats;
  std::vector<ClosedLoopSample> log;
  int calls = 0;
  double worst_probe_error = 0.0;
  const bool stopped = loop.run(1.0, stats, &log, [&](const ClosedLoopProbe& probe) {
    // The probe is the step's start: the logged (noise-free, so also measured) state and the
    // reference's angles.
    worst_probe_error = std::max(worst_probe_error, (probe.q_theta - log.back().q_theta).cwiseAbs().maxCoeff());
    worst_probe_error = std::max(worst_probe_error, (probe.tip - log.back().tip).norm());
    worst_probe_error =
        std::max(worst_probe_error, (probe.q_theta_reference - model.joint_angles(hold.q)).cwiseAbs().maxCoeff());
    ++calls;
    return probe.t >= 0.25 - 1e-9;
  });
  CHECK(stopped);
  CHECK(calls == 251);  // t = 0, 0.001, …, 0.25
  CHECK(stats.plant_steps == 251);
  CHECK(log.size() == 251u);
  CHECK(loop.time() == Approx(0.251).margin(1e-9));
  CHECK(worst_probe_error < 1e-12);
  // Without a test it runs to its end, and says so.
  CHECK_FALSE(loop.run(0.5, stats, &log));
  CHECK(loop.time() == Approx(0.5).margin(1e-9));
}

TEST_CASE("excavation: a dig the soil would stall re-plans on a thinner layer and holds every limit",
          "[excavation][layer]") {
  // The sweep's scenario 105 of seed 1: loam, a target 3.2 m deep at the far edge of the reach.
  // The layer cap, at its one rake, lets the pass dig 0.6 m deep; as the bucket curls there the
  // soil pushes it down harder than the boom can hold, and the local plans find no input within
  // the limits.
  const ScenarioGenerator generator(1);
  const GeneratedScenario g = generator.generate(105);
  REQUIRE(g.soil_class == "loam");
  const Model model(g.machine);
  ExcavationOptions o = test::deterministic_excavation(1);
  o.plant.parameters = g.plant_parameters;
  const ExcavationResult checked = simulate_excavation(model, g.task, o);
  REQUIRE(checked.passes.size() == 1);
  const PassResult& p = checked.passes.front();
  CHECK(p.replan_cause == ReplanCause::force);
  CHECK(p.force_usage <= o.force_check_fraction);
  CHECK(p.stop == PassStop::none);
  CHECK(checked.status == ExcavationStatus::max_passes);  // no limit beyond 1e-3
  CHECK(p.removed_volume > 0.9 * model.parameters().bucket_capacity.volume_max);

  o.force_replans = 0;
  const ExcavationResult unchecked = simulate_excavation(model, g.task, o);
  REQUIRE(unchecked.passes.size() == 1);
  CHECK(unchecked.passes.front().force_usage > o.force_check_fraction);
  CHECK(unchecked.passes.front().window.layer_depth > p.window.layer_depth);
  CHECK(unchecked.status == ExcavationStatus::limits_exceeded);
}

TEST_CASE("excavation: a start outside the strokes is bad input, a measured state at an end stop is planned from within them",
          "[excavation][input]") {
  const io::Scenario sc = io::load_scenario(scenario_file("shallow"));
  const Model model(sc.machine);
  const Limits& lim = model.limits();
  Eigen::Vector4d q_L = model.cylinder_lengths(sc.task.start_q_theta);
  q_L(1) = lim.cylinder_length_max(0) + 0.005;  // the boom 5 mm past its stroke
  global::GlobalTask task = sc.task;
  task.start_q_theta = model.joint_angles(q_L);
  CHECK_THROWS_WITH(simulate_excavation(model, task, test::deterministic_one_pass(sc)),
                    Catch::Contains("start_q_theta lies outside the strokes"));

  // Between passes the plant's cylinders can stand a little past their strokes (the end stops
  // give): the next plan starts at the nearest lengths within them, the rest unchanged.
  const Eigen::Vector4d clamped = model.linkage().clamped_lengths(q_L);
  CHECK(clamped(1) == lim.cylinder_length_max(0));
  CHECK(clamped(0) == q_L(0));
  CHECK(clamped.tail<2>() == q_L.tail<2>());
  CHECK(model.linkage().check_lengths(clamped, 0.0) == LinkageStatus::ok);
  const Eigen::Vector4d inside = model.cylinder_lengths(sc.task.start_q_theta);
  CHECK(model.linkage().clamped_lengths(inside) == inside);
  Eigen::Vector4d below = inside;
  below(0) = lim.swing_angle_min - 0.1;
  CHECK(model.linkage().clamped_lengths(below)(0) == lim.swing_angle_min);
}
