// excaplan_plan: the global plan of one dig cycle (paper section III) for a scenario file.
//
//   excaplan_plan --scenario FILE [--backend ipopt|nlopt] [--out DIR] [--join zero|continuous]
//                 [--deterministic]
//
// --deterministic drops the NLPs' wall-clock limits (the dig's default is 2 s), so that a run
// is the same on a loaded machine (plan_time_s still reports the wall time).
// Writes into DIR (default "."; created if missing):
//   summary.json          scenario, status, message, backend, volume_m3, swept_volume_m3,
//                         volume_ratio (V / V_max), plan_time_s (wall time of all three phases),
//                         phase_time_s [3], duration_s [3], objective, phase_objective [3]
//   phase2_waypoints.csv  k,psi,L_B,L_A,L_K,x,z,theta (the dig waypoints and their tip poses)
//   global_trajectory.csv every 10 ms: t, phase, q_L (psi, L_B, L_A, L_K), qdot_L, tip x, z, theta
// Exit status: 0 planned, 1 the plan failed (files still written, status in the summary),
// 2 bad arguments or scenario (one line on stderr).
#include "cli_support.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/io/json.hpp"
#include "excaplan/io/scenario_json.hpp"
#include "excaplan/global/backends.hpp"

#include <iostream>
#include <limits>
#include <memory>
#include <string>


int main(int argc, char** argv) {
  using namespace excaplan;
  using cli::fail;
  using cli::open_out;
  cli::program_name() = "excaplan_plan";
  std::string scenario_path, out_dir = ".", backend_name = "ipopt", join = "continuous";
  bool deterministic = false;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) fail(arg + " needs a value");
      return argv[++i];
    };
    if (arg == "--scenario") {
      scenario_path = value();
    } else if (arg == "--backend") {
      backend_name = value();
    } else if (arg == "--out") {
      out_dir = value();
    } else if (arg == "--join") {
      join = value();
    } else if (arg == "--deterministic") {
      deterministic = true;
    } else if (arg == "--help" || arg == "-h") {
      std::cout << "usage: excaplan_plan --scenario FILE [--backend ipopt|nlopt] [--out DIR] "
                   "[--join zero|continuous] [--deterministic]\n";
      return 0;
    } else {
      fail("unknown argument '" + arg + "'");
    }
  }
  if (scenario_path.empty()) fail("--scenario FILE is required");
  if (join != "zero" && join != "continuous") fail("--join takes 'zero' or 'continuous'");

  nlp::Backend backend;
  io::Scenario scenario;
  try {
    backend = nlp::parse_backend(backend_name);
    scenario = io::load_scenario(scenario_path);
  } catch (const std::exception& e) {
    fail(e.what());
  }
  if (!nlp::is_available(backend)) fail(std::string("back end '") + nlp::to_string(backend) + "' was not compiled in");

  const global::JoinVelocity join_velocity =
      join == "zero" ? global::JoinVelocity::zero : global::JoinVelocity::continuous;
  std::unique_ptr<Model> model;
  global::GlobalPlan plan;
  try {
    model = std::make_unique<Model>(scenario.machine);
    global::GlobalPlannerOptions options;
    options.join_velocity = join_velocity;
    if (deterministic) {
      const double no_limit = std::numeric_limits<double>::infinity();
      options.dig.solver.max_time = options.approach.solver.max_time = options.carry.solver.max_time = no_limit;
    }
    const global::GlobalPlanner planner(*model, options);
    plan = planner.plan(scenario.task, backend);
  } catch (const std::exception& e) {
    fail(e.what());
  }

  cli::make_directory(out_dir);
  const std::string dir = cli::as_prefix(out_dir);

  io::Json summary;
  summary["scenario"] = scenario_path;
  summary["status"] = nlp::to_string(plan.status);
  summary["message"] = plan.message;
  summary["backend"] = nlp::to_string(backend);
  summary["volume_m3"] = plan.volume;
  summary["swept_volume_m3"] = plan.swept_volume;
  summary["volume_ratio"] = plan.volume / plan.capacity;
  summary["plan_time_s"] = plan.plan_time;
  summary["phase_time_s"] = {plan.phase_times[0], plan.phase_times[1], plan.phase_times[2]};
  summary["duration_s"] = {plan.durations[0], plan.durations[1], plan.durations[2]};
  summary["objective"] = plan.objective;
  summary["phase_objective"] = {plan.approach.objective, plan.dig.objective, plan.carry.objective};
  summary["join_velocity"] = global::to_string(join_velocity);
  open_out(dir + "summary.json") << summary.dump(2) << '\n';

  {
    std::ofstream csv = open_out(dir + "phase2_waypoints.csv");
    csv << "k,psi,L_B,L_A,L_K,x,z,theta\n";
    for (std::size_t k = 0; k < plan.dig.L.size(); ++k) {
      const Eigen::Vector3d& L = plan.dig.L[k];
      const Eigen::Vector3d tip = k < plan.dig.tip.size() ? plan.dig.tip[k] : Eigen::Vector3d::Constant(NAN);
      csv << k << ',' << scenario.task.swing_dig << ',' << L(0) << ',' << L(1) << ',' << L(2) << ',' << tip(0) << ','
          << tip(1) << ',' << tip(2) << '\n';
    }
  }
  {
    std::ofstream csv = open_out(dir + "global_trajectory.csv");
    csv << "t,phase,psi,L_B,L_A,L_K,psi_dot,L_B_dot,L_A_dot,L_K_dot,x,z,theta\n";
    if (plan.has_trajectory) {
      const double T = plan.trajectory.duration();
      const long n = long(std::floor(T / 0.01 + 1e-9));
      for (long i = 0; i <= n + 1; ++i) {
        const double t = std::min(0.01 * double(i), T);
        const TrajectorySample s = plan.trajectory.sample(t);
        const Eigen::Vector3d E = model->tip_pose_from_lengths(s.q_L);
        csv << t << ',' << s.phase;
        for (int j = 0; j < 4; ++j) csv << ',' << s.q_L(j);
        for (int j = 0; j < 4; ++j) csv << ',' << s.qdot_L(j);
        csv << ',' << E(0) << ',' << E(1) << ',' << E(2) << '\n';
        if (t >= T) break;
      }
    }
  }
  std::cout << "excaplan_plan: " << scenario.name << " (" << nlp::to_string(backend) << "): "
            << nlp::to_string(plan.status) << ", V = " << plan.volume << " m3, T = " << plan.durations[0] << " + "
            << plan.durations[1] << " + " << plan.durations[2] << " s, planned in " << plan.plan_time << " s\n";
  if (!plan.success()) {
    std::cerr << "excaplan_plan: the plan failed: " << plan.message << '\n';
    return 1;
  }
  return 0;
}
