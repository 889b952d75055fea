// excaplan_sim: the closed loop of the paper's Fig. 2 on a scenario file, for one or more dig
// passes: global plan -> local MPC every dt_mpc -> FL-PID at the plant rate -> plant with
// friction, FEE soil and payload, observer in the loop.
//
//   excaplan_sim --scenario FILE --out DIR [--passes N|auto] [--backend ipopt|nlopt] [--log-every K]
//                [--mpc-budget-ms B] [--ideal-plant] [--no-observer] [--whole-region] [--deterministic]
//                [--flow-infeasible-reference] [--payload-feedback]
//
// --mpc-budget-ms sets the local planner's wall-clock budget per solve (0: iterations only; the
// default is LocalPlannerOptions::max_time);
// --ideal-plant switches off friction, soil and payload (the nominal model is then exact);
// --no-observer feeds zero instead of the disturbance estimate to the MPC and the controller;
// --payload-feedback gives the MPC, the PID and the observer the plant's payload mass, as an
// on-board weigher would, instead of leaving the soil's weight and inertia to the observer;
// --deterministic drops every wall-clock limit (the MPC runs on its iteration budgets, the
// global planner's NLPs without a time limit), so that a run is the same on a loaded machine;
// --whole-region plans every pass over the whole dig region down to the target, as the paper's
// single dig does, instead of a window and layer of the material left;
// --flow-infeasible-reference plans the transfers without their pump-flow rows, as the paper's
// global planner does (section V): the reference then asks for up to twice the pump flows, and
// the local plans must keep the limits while the machine lags behind it.
// Each pass digs a window and layer of the soil left above the achievable goal (the target
// clipped to the reach and to the steepest wall), is planned on the ground as the plant has cut
// it, and dumps outside the dig region. --passes auto runs until target_reached or stalled.
// One progress line per pass on stderr. Writes DIR/summary.json (with one entry per pass),
// DIR/log.csv (one row per plant step, or every K-th) and DIR/terrain.csv (the ground after each
// pass, the target and the goal). Plots: examples/plot_sim.py DIR.
// Exit status: 0 target_reached or the passes asked for ran (max_passes), 1 anything else
// (files still written), 2 bad arguments.
#include "cli_support.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/io/json.hpp"
#include "excaplan/io/scenario_json.hpp"
#include "excaplan/sim/excavation.hpp"

#include <algorithm>
#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace {

void write_log(std::ofstream& csv, const excaplan::ExcavationResult& r) {
  for (std::size_t i = 0; i < r.log.size(); ++i) {
    const excaplan::ClosedLoopSample& s = r.log[i];
    csv << s.t << ',' << r.log_pass[i];
    for (const auto* v : {&s.q_theta, &s.qdot_theta, &s.u, &s.d, &s.dh})
      for (int j = 0; j < 4; ++j) csv << ',' << (*v)(j);
    csv << ',' << s.payload_kg;
    for (const auto* v : {&s.q_L, &s.qdot_L, &s.q_L_global, &s.q_L_local})
      for (int j = 0; j < 4; ++j) csv << ',' << (*v)(j);
    for (int j = 0; j < 3; ++j) csv << ',' << s.tip(j);
    for (int j = 0; j < 3; ++j) csv << ',' << s.tip_global(j);
    csv << ',' << s.power << ',' << s.flow(0) << ',' << s.flow(1) << ',' << s.mpc_solve_ms << ',' << int(s.saturated)
        << '\n';
  }
}

}  // namespace

int main(int argc, char** argv) {
  using namespace excaplan;
  cli::program_name() = "excaplan_sim";
  std::string scenario_path, out_dir, backend_name = "ipopt";
  int passes = -1, log_every = 1;
  bool ideal_plant = false, observer = true, whole_region = false, deterministic = false, flow_infeasible = false,
       payload_feedback = false;
  double budget_ms = -1.0;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) cli::fail(arg + " needs a value");
      return argv[++i];
    };
    auto integer = [&](const std::string& text, const std::string& or_else = "") {
      std::size_t used = 0;
      int n = 0;
      try {
        n = std::stoi(text, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != text.size() || n < 1) cli::fail(arg + " takes a positive integer" + or_else);
      return n;
    };
    if (arg == "--scenario") {
      scenario_path = value();
    } else if (arg == "--out") {
      out_dir = value();
    } else if (arg == "--passes") {
      const std::string text = value();
      passes = text == "auto" ? 0 : integer(text, " or auto");
    } else if (arg == "--backend") {
      backend_name = value();
    } else if (arg == "--mpc-budget-ms") {
      const std::string text = value();
      char* end = nullptr;
      budget_ms = std::strtod(text.c_str(), &end);
      if (end == text.c_str() || *end != '\0' || !(budget_ms >= 0.0)) cli::fail("--mpc-budget-ms takes a number >= 0");
    } else if (arg == "--ideal-plant") {
      ideal_plant = true;
    } else if (arg == "--no-observer") {
      observer = false;
    } else if (arg == "--whole-region") {
      whole_region = true;
    } else if (arg == "--deterministic") {
      deterministic = true;
    } else if (arg == "--flow-infeasible-reference") {
      flow_infeasible = true;
    } else if (arg == "--payload-feedback") {
      payload_feedback = true;
    } else if (arg == "--log-every") {
      log_every = integer(value());
    } else if (arg == "--help" || arg == "-h") {
      std::cout << "usage: excaplan_sim --scenario FILE --out DIR [--passes N|auto] [--backend ipopt|nlopt] "
                   "[--log-every K] [--mpc-budget-ms B] [--ideal-plant] [--no-observer] [--whole-region] [--deterministic] "
                   "[--flow-infeasible-reference] [--payload-feedback]\n";
      return 0;
    } else {
      cli::fail("unknown argument '" + arg + "'");
    }
  }
  if (scenario_path.empty()) cli::fail("--scenario FILE is required");
  if (out_dir.empty()) cli::fail("--out DIR is required");

  io::Scenario scenario;
  nlp::Backend backend = nlp::Backend::ipopt;
  try {
    backend = nlp::parse_backend(backend_name);
    scenario = io::load_scenario(scenario_path);
  } catch (const std::exception& e) {
    cli::fail(e.what());
  }
  if (!nlp::is_available(backend)) cli::fail(std::string("back end '") + nlp::to_string(backend) + "' was not compiled in");
  if (passes < 0) passes = scenario.passes;

  // The planners' nominal model and the plant share the machine's geometry and inertia; only
  // the plant knows friction, soil and payload: the Model is built from the machine alone, the
  // friction and soil go to the plant's options.
  std::unique_ptr<Model> model_storage;
  try {
    model_storage = std::make_unique<Model>(scenario.machine);
  } catch (const std::exception& e) {
    cli::fail(e.what());
  }
  const Model& model = *model_storage;
  ExcavationOptions options;
  options.plant.parameters = scenario.plant_parameters;
  options.passes = passes;
  options.backend = backend;
  if (ideal_plant) options.plant.friction = options.plant.soil = options.plant.payload = false;
  options.loop.dt_plant = scenario.sim.dt_plant;
  options.loop.dt_mpc = scenario.sim.dt_mpc;
  options.loop.local.horizon = scenario.sim.horizon;
  options.loop.log_every = log_every;
  options.loop.use_observer = observer;
  options.loop.payload_feedback = payload_feedback;
  options.pass_planning = !whole_region;
  if (scenario.max_wall_slope) options.goal.max_wall_slope = *scenario.max_wall_slope;
  if (deterministic) {
    options.loop.local.max_time = 0.0;
    const double no_limit = std::numeric_limits<double>::infinity();
    options.planner.dig.solver.max_time = no_limit;
    options.planner.approach.solver.max_time = no_limit;
    options.planner.carry.solver.max_time = no_limit;
  }
  if (budget_ms >= 0.0) options.loop.local.max_time = 1e-3 * budget_ms;
  if (flow_infeasible) options.planner.approach.flow_limits = options.planner.carry.flow_limits = false;

  ExcavationResult run;
  try {
    run = simulate_excavation(model, scenario.task, options, [&](const PassResult& p, int pass) {
      std::cerr << "excaplan_sim: pass " << pass << ": volume " << p.volume << " m3, remaining " << p.remaining_volume
                << " m3, largest gap " << p.gap.max_abs << " m, global plan " << p.plan_time << " s, t = " << p.end_time
                << " s";
      if (p.stop != PassStop::none)
        std::cerr << " (guard: " << to_string(p.stop) << " at t = " << p.stop_time << " s)";
      std::cerr << '\n';
    });
  } catch (const std::exception& e) {
    cli::fail(e.what());
  }

  cli::make_directory(out_dir);
  const std::string dir = cli::as_prefix(out_dir);
  {
    std::ofstream csv = cli::open_out(dir + "log.csv");
    csv << "t,pass,psi,th_B,th_A,th_K,dpsi,dth_B,dth_A,dth_K,u_U,u_B,u_A,u_K,d_U,d_B,d_A,d_K,dh_U,dh_B,dh_A,dh_K,"
           "payload_kg,psi_L,L_B,L_A,L_K,dpsi_L,dL_B,dL_A,dL_K,ref_psi,ref_L_B,ref_L_A,ref_L_K,loc_psi,loc_L_B,"
           "loc_L_A,loc_L_K,tip_x,tip_y,tip_z,ref_tip_x,ref_tip_y,ref_tip_z,power,flow_1,flow_2,mpc_solve_ms,"
           "saturated\n";
    write_log(csv, run);
  }
  {
    std::ofstream csv = cli::open_out(dir + "terrain.csv");
    csv << "pass,x,z_surface,z_target,z_goal\n";
    for (std::size_t p = 0; p < run.surfaces.size(); ++p) {
      const HeightProfile& s = run.surfaces[p];
      for (int i = 0; i < s.size(); ++i)
        csv << p << ',' << s.x_at(i) << ',' << s.heights()(i) << ',' << run.goal.target.height(s.x_at(i)) << ','
            << run.goal.height(s.x_at(i)) << '\n';
    }
  }

  const ClosedLoopStats& stats = run.stats;
  io::Json summary;
  summary["scenario"] = scenario_path;
  summary["status"] = to_string(run.status);
  summary["message"] = run.message;
  summary["backend"] = nlp::to_string(backend);
  summary["flow_infeasible_reference"] = flow_infeasible;
  summary["passes"] = int(run.passes.size());
  summary["volume_m3"] = run.total_volume();
  summary["volume_balance_m3"] = run.volume_balance;
  summary["mpc_solve_ms"] = {{"mean", stats.solve_ms_mean()},
                             {"median", stats.solve_ms_quantile(0.5)},
                             {"p99", stats.solve_ms_quantile(0.99)},
                             {"max", stats.solve_ms_max()}};
  summary["mpc_calls"] = stats.mpc_calls;
  summary["mpc_not_solved"] = stats.mpc_not_solved;
  summary["mpc_unusable"] = stats.mpc_unusable;
  const auto families = [](const local::FamilyViolation& v) {
    return io::Json{{"force", v.force}, {"power", v.power}, {"stroke", v.stroke}, {"flow", v.flow}};
  };
  // The returned plans (after the feasibility filter), the solver's own plans before it, and
  // what the plant was given and did.
  summary["max_violation"] = families(stats.max_violation);
  summary["max_solver_violation"] = families(stats.max_solver_violation);
  summary["max_applied_violation"] = families(stats.max_applied_violation);
  summary["mpc_converged_fraction"] = stats.converged_fraction();
  summary["mpc_iterations"] = {{"median", stats.iterations_quantile(0.5)},
                               {"p90", stats.iterations_quantile(0.9)},
                               {"p99", stats.iterations_quantile(0.99)},
                               {"max", stats.iterations_quantile(1.0)}};
  summary["feasibility_filter"] = {{"plans_moved", stats.filtered_plans},
                                   {"stages_moved", stats.filtered_stages},
                                   {"stages_infeasible", stats.infeasible_stages},
                                   {"max_change", stats.max_filter_change}};
  summary["applied_saturation_fraction"] = stats.saturation_fraction();
  summary["tip_rms_error_m"] = stats.tip_rms_error();
  summary["observer_rel_rms_error"] = stats.observer_rel_rms_error();
  summary["realtime_factor"] = stats.realtime_factor();
  summary["simulated_time_s"] = stats.simulated_time;
  summary["flow_limited_time_s"] = stats.flow_limited_time;
  summary["final_gap_to_target_m"] = run.surfaces.empty() ? 0.0 : gap_to_target(run.surfaces.back(), scenario.task.terrain);
  const ExcavationGoal& goal = run.goal;
  io::Json departures = io::Json::array();
  for (const auto& d : goal.departures) departures.push_back({d.first, d.second});
  summary["goal"] = {{"target_fraction", goal.target_fraction},
                     {"unreachable_area_m2", goal.unreachable_area},
                     {"wall_area_m2", goal.wall_area},
                     {"departures_m", departures},
                     {"max_wall_slope_deg", options.goal.max_wall_slope * 180.0 / M_PI}};
  const GoalGap final_gap = run.surfaces.empty() ? GoalGap{} : goal_gap(run.surfaces.back(), goal);
  summary["final_gap_to_goal_m"] = {{"mean_abs", final_gap.mean_abs}, {"max_abs", final_gap.max_abs},
                                    {"max_above", final_gap.max_above}, {"max_below", final_gap.max_below}};
  summary["remaining_volume_m3"] = final_gap.remaining_area * model.geometry().bucket_width;
  io::Json per_pass = io::Json::array();
  for (const PassResult& p : run.passes) {
    per_pass.push_back({{"volume_m3", p.volume},
                        {"removed_m3", p.removed_volume},
                        {"remaining_m3", p.remaining_volume},
                        {"planned_m3", p.planned_volume},
                        {"predicted_m3", p.predicted_volume},
                        {"force_usage", p.force_usage},
                        {"window_m", {p.window.x_lo, p.window.x_hi}},
                        {"layer_depth_m", p.window.layer_depth},
                        {"grading", p.window.grading},
                        {"replans", p.replans},
                        {"replan_cause", to_string(p.replan_cause)},
                        {"plan_time_s", p.plan_time},
                        {"dig_time_s", p.dig_time},
                        {"dig_guess_time_s", p.dig_guess_time},
                        {"transfer_time_s", p.transfer_time},
                        {"dig_iterations", p.dig_iterations},
                        {"transfer_iterations", p.transfer_iterations},
                        {"reference_max_flow_ratio", std::max(p.plan.approach.max_flow_ratio, p.plan.carry.max_flow_ratio)},
                        {"plan_status", nlp::to_string(p.plan.status)},
                        {"guard_stop", to_string(p.stop)},
                        {"guard_stop_time_s", p.stop == PassStop::none ? io::Json() : io::Json(p.stop_time)},
                        {"gap_m", {{"mean_abs", p.gap.mean_abs}, {"max_abs", p.gap.max_abs},
                                   {"max_above", p.gap.max_above}, {"max_below", p.gap.max_below}}},
                        {"max_violation", families(p.stats.max_violation)},
                        {"max_solver_violation", families(p.stats.max_solver_violation)},
                        {"max_applied_violation", families(p.stats.max_applied_violation)},
                        {"tip_rms_error_m", p.stats.tip_rms_error()},
                        {"flow_limited_time_s", p.stats.flow_limited_time},
                        {"start_time_s", p.start_time},
                        {"end_time_s", p.end_time}});
  }
  summary["per_pass"] = per_pass;
  cli::open_out(dir + "summary.json") << summary.dump(2) << '\n';
  if (!run.ok()) {
    std::cerr << "excaplan_sim: " << to_string(run.status) << (run.message.empty() ? "" : ": ") << run.message << '\n';
    return 1;
  }
  return 0;
}
