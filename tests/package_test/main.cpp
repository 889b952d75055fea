// A downstream consumer of the installed package: the whole library (core, Ipopt, NLopt, JSON)
// in one translation unit. It plans a scenario with both back ends and runs one closed-loop
// pass; built header-only (package_consumer) and against excaplan::compiled
// (package_consumer_compiled).
#include <excaplan/excaplan.hpp>
#include <excaplan/ipopt.hpp>
#include <excaplan/json.hpp>
#include <excaplan/nlopt.hpp>

#include <iostream>

int main(int argc, char** argv) {
  using namespace excaplan;
  if (argc != 2) {
    std::cerr << "usage: package_consumer SCENARIO.json\n";
    return 2;
  }
  const Model model(io::load_machine(std::string(EXCAPLAN_DATA_DIR) + "/hx300l_class.json"));
  const Eigen::Vector4d q_theta(0.0, -0.5, 1.8, 0.6);
  const double round_trip = (model.joint_angles(model.cylinder_lengths(q_theta)) - q_theta).cwiseAbs().maxCoeff();

  const io::Scenario scenario = io::load_scenario(argv[1]);
  const Model machine(scenario.machine);
  const global::GlobalPlanner planner(machine);
  for (nlp::Backend backend : {nlp::Backend::ipopt, nlp::Backend::nlopt}) {
    const global::GlobalPlan plan = planner.plan(scenario.task, backend);
    std::cout << "package_consumer: " << backend << " plan " << nlp::to_string(plan.status) << ", V = " << plan.volume
              << " m3\n";
    if (!plan.success()) return 1;
  }

  ExcavationOptions options;
  options.keep_log = false;
  const ExcavationResult run = simulate_excavation(machine, scenario.task, options);
  std::cout << "package_consumer: round trip " << round_trip << ", closed loop " << to_string(run.status) << ", tip RMS "
            << run.stats.tip_rms_error() << " m\n";
  return round_trip < 1e-10 && run.ok() && run.stats.tip_rms_error() < 0.05 ? 0 : 1;
}
