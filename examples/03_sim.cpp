// excaplan_sim: the closed loop of the paper's Fig. 2 on a scenario file, for one or more dig
// passes: global plan -> local MPC every dt_mpc -> FL-PID at the plant rate -> plant with
// friction, FEE soil and payload, observer in the loop.
//
//   excaplan_sim --scenario FILE --out DIR [--passes N] [--backend ipopt|nlopt] [--log-every K]
//                [--mpc-budget-ms B] [--ideal-plant] [--no-observer]
//
// --mpc-budget-ms sets the local planner's wall-clock budget per solve (0: iterations only; the
// default is LocalPlannerOptions::max_time);
// --ideal-plant switches off friction, soil and payload (the nominal model is then exact);
// --no-observer feeds zero instead of the disturbance estimate to the MPC and the controller.
// After each pass the bucket is emptied at the dump pose, the surface the plant has cut is refit
// as a polynomial, and the next pass is planned on it from where the machine stands, until the
// target is reached (within 5 cm over the region) or the passes run out. One progress line per
// pass on stderr. Writes DIR/summary.json, DIR/log.csv (one row per plant step, or every K-th)
// and DIR/terrain.csv (the surface after each pass). Plots: examples/plot_sim.py DIR.
// Exit status: 0 done, 1 a plan or the loop failed (files still written), 2 bad arguments.
#include "cli_support.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/io/json.hpp"
#include "excaplan/io/scenario_json.hpp"
#include "excaplan/sim/excavation.hpp"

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
  bool ideal_plant = false, observer = true;
  double budget_ms = -1.0;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) cli::fail(arg + " needs a value");
      return argv[++i];
    };
    auto integer = [&](const std::string& text) {
      std::size_t used = 0;
      int n = 0;
      try {
        n = std::stoi(text, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != text.size() || n < 1) cli::fail(arg + " takes a positive integer");
      return n;
    };
    if (arg == "--scenario") {
      scenario_path = value();
    } else if (arg == "--out") {
      out_dir = value();
    } else if (arg == "--passes") {
      passes = integer(value());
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
    } else if (arg == "--log-every") {
      log_every = integer(value());
    } else if (arg == "--help" || arg == "-h") {
      std::cout << "usage: excaplan_sim --scenario FILE --out DIR [--passes N] [--backend ipopt|nlopt] "
                   "[--log-every K] [--mpc-budget-ms B] [--ideal-plant] [--no-observer]\n";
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
  // the plant knows friction, soil and payload.
  const Model model(scenario.machine);
  ExcavationOptions options;
  options.passes = passes;
  options.backend = backend;
  if (ideal_plant) options.plant.friction = options.plant.soil = options.plant.payload = false;
  options.loop.dt_plant = scenario.sim.dt_plant;
  options.loop.dt_mpc = scenario.sim.dt_mpc;
  options.loop.local.horizon = scenario.sim.horizon;
  options.loop.log_every = log_every;
  options.loop.use_observer = observer;
  if (budget_ms >= 0.0) options.loop.local.max_time = 1e-3 * budget_ms;
  const Terrain& region = scenario.task.terrain;

  ExcavationResult run;
  try {
    run = simulate_excavation(model, scenario.task, options, [&](const PassResult& p, int pass) {
      std::cerr << "excaplan_sim: pass " << pass << ": volume " << p.volume << " m3, remaining depth " << p.gap_after
                << " m, global plan " << p.plan.plan_time << " s\n";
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
    csv << "pass,x,z_surface,z_target\n";
    for (std::size_t p = 0; p < run.surfaces.size(); ++p) {
      const HeightProfile& s = run.surfaces[p];
      for (int i = 0; i < s.size(); ++i)
        csv << p << ',' << s.x_at(i) << ',' << s.heights()(i) << ',' << region.target.value(s.x_at(i)) << '\n';
    }
  }

  const ClosedLoopStats& stats = run.stats;
  std::vector<double> volume_per_pass, plan_time;
  for (const PassResult& p : run.passes) {
    volume_per_pass.push_back(p.volume);
    plan_time.push_back(p.plan.plan_time);
  }
  io::Json summary;
  summary["scenario"] = scenario_path;
  summary["status"] = run.status;
  summary["message"] = run.message;
  summary["backend"] = nlp::to_string(backend);
  summary["passes"] = int(run.passes.size());
  summary["volume_m3"] = run.total_volume();
  summary["volume_per_pass_m3"] = volume_per_pass;
  summary["global_plan_time_s"] = plan_time;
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
  summary["final_gap_to_target_m"] = run.surfaces.empty() ? 0.0 : gap_to_target(run.surfaces.back(), region);
  cli::open_out(dir + "summary.json") << summary.dump(2) << '\n';
  return run.ok() ? 0 : 1;
}
