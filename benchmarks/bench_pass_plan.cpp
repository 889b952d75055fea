// Global plans on the ground as cut (issue 11: the median pass plan ≤ 100 ms, none above 1.5 ×
// the first). The deep scenario's ground after passes 0 … 8 of one run
// (benchmarks/data/deep_pass_grounds.csv: the `terrain.csv` of `excaplan_sim --scenario
// examples/scenarios/deep.json --passes 8 --deterministic`). For each ground, plan_next_pass()
// picks the window and layer as simulate_excavation() does, and the pass's task is planned with
// pass_planner_options(). One benchmark iteration is one GlobalPlanner::plan(). Variants:
//   pass      ExcavationOptions{} (the pass dig's monotone barrier update)
//   adaptive  the same with the dig NLP's own adaptive barrier update (pass_dig_mu_strategy = "")
//   noscreen  `pass` without the dig's heel screening (pass_dig_heel_screen = 0)
// Counters: dig_iterations, dig_solves (2 when the screened dig was re-solved),
// transfer_iterations, success, volume (m³), time_dig and time_transfers (s). Run:
//   taskset -c 1 ./build/benchmarks/bench_pass_plan --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
#include "excaplan/global/global_planner.hpp"
#include "excaplan/io/scenario_json.hpp"
#include "excaplan/sim/excavation.hpp"

#include <benchmark/benchmark.h>

#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using namespace excaplan;

struct Corpus {
  io::Scenario scenario;
  std::unique_ptr<Model> model;
  std::vector<global::GlobalTask> tasks;  // one per ground with soil left above the goal
};

// The grounds of the file: pass -> heights on the file's x grid.
std::map<int, HeightProfile> read_grounds(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("bench_pass_plan: cannot open " + path);
  std::string line;
  std::getline(in, line);  // header
  std::map<int, std::vector<double>> xs, zs;
  while (std::getline(in, line)) {
    std::istringstream row(line);
    int pass = 0;
    double x = 0.0, z = 0.0;
    char comma = 0;
    if (!(row >> pass >> comma >> x >> comma >> z)) throw std::runtime_error("bench_pass_plan: bad row '" + line + "'");
    xs[pass].push_back(x);
    zs[pass].push_back(z);
  }
  std::map<int, HeightProfile> grounds;
  for (const auto& [pass, z] : zs) {
    const std::vector<double>& x = xs[pass];
    grounds.emplace(pass, HeightProfile(x.front(), x[1] - x[0], Eigen::Map<const Eigen::VectorXd>(z.data(), Eigen::Index(z.size()))));
  }
  return grounds;
}

const Corpus& corpus() {
  static const Corpus c = [] {
    Corpus k;
    const std::string root(EXCAPLAN_SOURCE_DIR);
    k.scenario = io::load_scenario(root + "/examples/scenarios/deep.json");
    k.model = std::make_unique<Model>(k.scenario.machine);
    const Model& m = *k.model;
    const ExcavationOptions o;
    const Terrain& region = k.scenario.task.terrain;
    const std::map<int, HeightProfile> grounds = read_grounds(root + "/benchmarks/data/deep_pass_grounds.csv");
    const ExcavationGoal goal = achievable_goal(m, region, grounds.at(0), k.scenario.task.swing_dig, o.goal);
    const SoilModel soil(k.scenario.plant_parameters.soil, m.parameters());
    const double width = m.geometry().bucket_width, v_max = m.parameters().bucket_capacity.volume_max;
    for (const auto& [pass, ground] : grounds) {
      const HeightProfile cap =
          force_limited_layer_depth(m, soil, ground, region.x_min, region.x_max, o.pass.layer_depth, o.layer_force);
      PassWindow w;
      Terrain t;
      if (!plan_next_pass(ground, goal, v_max / width, o.pass, w, t, {}, &cap)) continue;
      global::GlobalTask task = k.scenario.task;
      task.terrain = t;
      task.ground = pass_transfer_ground(ground, t, region);
      k.tasks.push_back(task);
    }
    return k;
  }();
  return c;
}

enum class Variant { pass, adaptive, noscreen };

void BM_PassPlan(benchmark::State& state, int pass, Variant variant) {
  const Corpus& c = corpus();
  if (pass >= int(c.tasks.size())) {
    state.SkipWithError("no such pass in the corpus");
    return;
  }
  ExcavationOptions o;
  if (variant == Variant::adaptive) o.pass_dig_mu_strategy.clear();
  if (variant == Variant::noscreen) o.pass_dig_heel_screen = 0;
  const global::GlobalPlanner planner(*c.model, pass_planner_options(o));
  const global::GlobalTask& task = c.tasks[size_t(pass)];
  global::GlobalPlan plan;
  for (auto _ : state) {
    plan = planner.plan(task, nlp::Backend::ipopt);
    const double& volume = plan.volume;
    benchmark::DoNotOptimize(volume);
  }
  state.counters["dig_iterations"] = plan.dig.iterations;
  state.counters["dig_solves"] = plan.dig.solves;
  state.counters["transfer_iterations"] = plan.approach.iterations + plan.carry.iterations;
  state.counters["success"] = plan.success() ? 1.0 : 0.0;
  state.counters["volume"] = plan.volume;
  state.counters["time_dig"] = plan.phase_times[1];
  state.counters["time_transfers"] = plan.phase_times[0] + plan.phase_times[2];
  if (!plan.success()) state.SetLabel(std::string(nlp::to_string(plan.status)) + ": " + plan.message.substr(0, 80));
}

void register_all() {
  for (int pass = 0; pass < 9; ++pass) {
    for (const auto& [variant, label] : {std::pair{Variant::pass, "pass"}, std::pair{Variant::adaptive, "adaptive"},
                                         std::pair{Variant::noscreen, "noscreen"}}) {
      const std::string name = "BM_PassPlan/deep/" + std::to_string(pass) + "/" + label;
      benchmark::RegisterBenchmark(name.c_str(), BM_PassPlan, pass, variant)->Unit(benchmark::kMillisecond);
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  register_all();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
