// excaplan_sweep: the closed loop on many generated scenarios. Each scenario
// (sim/scenario_generator.hpp: terrain, region, target, soil, poses from a seed and an index)
// is written as a scenario file and run as excaplan_sim would run it (global plan, then the
// closed loop for --passes passes), in its own worker process, --jobs at a time.
//
//   excaplan_sweep --count N --out DIR [--seed S] [--jobs J] [--shard K/M] [--passes P]
//                  [--timeout SEC] [--backend ipopt|nlopt] [--mpc-budget-ms B]
//                  [--layer-force-fraction F] [--payload-feedback]
//   excaplan_sweep --merge DIR... --out DIR
//
// --payload-feedback runs the workers as excaplan_sim --payload-feedback (the controller's model
// carries the plant's payload).
// --shard K/M runs the indices i < N with i % M == K − 1 (K from 1, as Slurm array ids), so M
// array jobs cover 0 … N−1 once; --merge concatenates the shards' rows (same seed, no index
// twice), copies their failed scenarios and recomputes the summary (naming missing indices).
// A worker that crashes or runs past --timeout (default 900 s) becomes a row with status crash
// or timeout; the sweep goes on.
//
// Writes DIR/rows.csv (one row per scenario: what was drawn, status, reason, the global plan,
// the largest violation per family of the solver's own plans, of the returned (filtered) plans
// and of the applied input and measured state, tip RMS, MPC solve times, converged fraction,
// chatter, NaN), DIR/summary.json (pass rate, status and reason counts, worst violations, tip
// RMS and MPC timing distributions) and DIR/scenarios/<index>.json for every scenario that did
// not pass (replay: excaplan_sim --scenario DIR/scenarios/<index>.json --out OUT), with the
// worker's output in DIR/logs/<index>.txt.
//
// A scenario passes when its status is max_passes (its passes ran) or target_reached (every
// limit held to 1e-3: a run beyond a limit ends limits_exceeded), with no NaN and no chatter,
// i.e. no applied force that goes from one of its limits to the opposite one within 0.1 s. A
// row whose status is one of those two while a violation column exceeds 1e-3 is flagged
// "ok_beyond_limits" (a library bug).
// Exit status: 0 the sweep ran (whatever the scenarios did), 1 it could not write its results,
// 2 bad arguments.
#include "cli_support.hpp"
#include "excaplan/io/json.hpp"
#include "excaplan/io/scenario_json.hpp"
#include "excaplan/sim/excavation.hpp"
#include "excaplan/sim/scenario_generator.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace {

using namespace excaplan;
using Clock = std::chrono::steady_clock;

constexpr double kTolerance = ClosedLoop::kLimitTolerance;
constexpr double kChatterWindow = 0.1;  // s: five MPC periods
constexpr double kSmallVolume = 0.127;  // m³: a tenth of the shipped bucket, what `stalled` calls small
const char* const kFamilies[4] = {"force", "power", "stroke", "flow"};
const char* const kJointNames[4] = {"swing", "boom", "arm", "bucket"};

// ---- rows ----------------------------------------------------------------------------------

/// What the parent knows of a scenario before it runs (from the generator).
std::vector<std::string> parameter_columns() {
  return {"index", "seed", "surface", "placement", "x_min", "x_max", "surface_mid_z", "relief_m", "max_slope",
          "target", "depth_m", "depth_ratio", "soil", "hardness", "density", "cohesion_kpa", "friction_deg",
          "swing_dig"};
}

/// What a worker measures.
std::vector<std::string> result_columns() {
  std::vector<std::string> c = {"status",    "reason",      "message",        "plan_status",   "plan_time_s",
                                "volume_m3", "guard_stops", "passes_run",     "remaining_m3",  "gap_mean_m",
                                "gap_above_m", "gap_below_m"};
  for (const char* kind : {"solver", "plan", "applied"})
    for (const char* f : kFamilies) c.push_back(std::string(kind) + "_" + f);
  for (const char* n : {"tip_rms_m", "mpc_calls", "mpc_median_ms", "mpc_p99_ms", "mpc_max_ms", "converged_fraction",
                        "saturation_fraction", "chatter"})
    c.push_back(n);
  for (const char* j : kJointNames) c.push_back(std::string("chatter_") + j);
  for (const char* n : {"nan", "simulated_s", "wall_s"}) c.push_back(n);
  return c;
}

/// Columns the parent adds (last in the file): the worker's CPU time (against wall_s it shows
/// the share of a core the machine gave it: the planners' budgets are wall-clock), pass, flag.
std::vector<std::string> derived_columns() { return {"cpu_s", "pass", "flag"}; }

std::vector<std::string> all_columns() {
  std::vector<std::string> c = parameter_columns();
  for (const auto& v : {result_columns(), derived_columns()}) c.insert(c.end(), v.begin(), v.end());
  return c;
}

using Row = std::map<std::string, std::string>;

std::string number(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

double as_double(const Row& r, const std::string& key) {
  const auto it = r.find(key);
  if (it == r.end() || it->second.empty()) return std::nan("");
  return std::strtod(it->second.c_str(), nullptr);
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c == '\n' ? ' ' : c);
  return out + "\"";
}

std::string csv_line(const std::vector<std::string>& columns, const Row& r) {
  std::string line;
  for (std::size_t i = 0; i < columns.size(); ++i) {
    if (i) line += ',';
    const auto it = r.find(columns[i]);
    if (it != r.end()) line += csv_field(it->second);
  }
  return line;
}

/// One CSV record (quoted fields, "" for a quote).
std::vector<std::string> parse_csv_line(const std::string& line) {
  std::vector<std::string> out(1);
  bool quoted = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        out.back() += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        out.back() += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      out.emplace_back();
    } else if (c != '\r') {
      out.back() += c;
    }
  }
  return out;
}

// ---- one scenario --------------------------------------------------------------------------

Row parameter_row(const GeneratedScenario& g) {
  const Terrain& t = g.task.terrain;
  const Soil& s = g.plant_parameters.soil;
  const Polynomial surface(g.surface_coefficients);
  Row r;
  r["index"] = std::to_string(g.index);
  r["seed"] = std::to_string(g.seed);
  r["surface"] = to_string(g.surface_shape);
  r["placement"] = to_string(g.placement);
  r["x_min"] = number(t.x_min);
  r["x_max"] = number(t.x_max);
  r["surface_mid_z"] = number(surface.value(0.5 * (t.x_min + t.x_max)));
  r["relief_m"] = number(g.relief);
  r["max_slope"] = number(g.max_slope);
  r["target"] = to_string(g.target_shape);
  r["depth_m"] = number(g.depth);
  r["depth_ratio"] = number(g.depth_ratio);
  r["soil"] = g.soil_class;
  r["hardness"] = number(g.hardness);
  r["density"] = number(s.density);
  r["cohesion_kpa"] = number(1e-3 * s.cohesion);
  r["friction_deg"] = number(s.friction_angle * 180.0 / M_PI);
  r["swing_dig"] = number(g.task.swing_dig);
  return r;
}

/// The scenario file (docs/design.md, Scenario files) of a generated scenario; excaplan_sim --scenario replays it.
io::Json scenario_json(const GeneratedScenario& g, int passes) {
  const Soil& s = g.plant_parameters.soil;
  io::Json j;
  j["name"] = g.name;
  j["description"] = g.description;
  j["machine"] = "hx300l_class";
  j["terrain"] = {{"surface", io::to_json_array(g.surface_coefficients)},
                  {"target", io::to_json_array(g.target_coefficients)},
                  {"x_min", g.task.terrain.x_min},
                  {"x_max", g.task.terrain.x_max}};
  j["swing_dig"] = g.task.swing_dig;
  j["start_q_theta"] = io::to_json_array(g.task.start_q_theta);
  j["dump"] = {{"swing", g.task.dump_swing}, {"tip", io::to_json_array(g.task.dump_tip)}};
  j["soil"] = {{"density", s.density},
               {"cohesion", s.cohesion},
               {"friction_angle", s.friction_angle},
               {"tool_friction_angle", s.tool_friction_angle},
               {"adhesion", s.adhesion},
               {"surcharge_from_bucket_fill", s.surcharge_from_bucket_fill}};
  j["passes"] = passes;
  j["sim"] = {{"dt_plant", g.dt_plant}, {"dt_mpc", g.dt_mpc}, {"horizon", g.horizon}};
  return j;
}

/// Sign changes of each applied force between its two limits within kChatterWindow.
std::array<int, 4> chatter(const std::vector<ClosedLoopSample>& log, const Limits& lim) {
  std::array<int, 4> count{{0, 0, 0, 0}};
  for (int j = 0; j < 4; ++j) {
    int last_side = 0;
    double last_t = -1e300;
    const double hi = lim.force_max(j), lo = lim.force_min(j);
    for (const ClosedLoopSample& s : log) {
      const double u = s.u(j);
      const int side = u >= hi - 1e-6 * std::abs(hi) ? 1 : u <= lo + 1e-6 * std::abs(lo) ? -1 : 0;
      if (side == 0) continue;
      if (side == -last_side && s.t - last_t <= kChatterWindow) ++count[j];
      last_side = side;
      last_t = s.t;
    }
  }
  return count;
}

bool finite_log(const std::vector<ClosedLoopSample>& log) {
  for (const ClosedLoopSample& s : log)
    if (!s.q_theta.allFinite() || !s.qdot_theta.allFinite() || !s.u.allFinite() || !s.tip.allFinite() ||
        !std::isfinite(s.power))
      return false;
  return true;
}

/// The reason column: a short, countable form of why a run did not pass.
std::string reason_of(const ExcavationResult& run) {
  if (run.status == ExcavationStatus::plan_failed)
    return run.passes.empty() ? "global plan" : std::string("global plan ") + nlp::to_string(run.passes.back().plan.status);
  if (run.status != ExcavationStatus::limits_exceeded)
    return run.status == ExcavationStatus::plant_failed ? "plant rejected a command" : "";
  std::string out;
  const auto add = [&](const char* kind, const local::FamilyViolation& v) {
    for (int f = 0; f < 4; ++f)
      if (v[static_cast<local::ConstraintFamily>(f)] > kTolerance) out += (out.empty() ? "" : ", ") + std::string(kind) + " " + kFamilies[f];
  };
  add("plan", run.stats.max_violation);
  add("applied", run.stats.max_applied_violation);
  if (run.stats.infeasible_stages > 0) out += "; stages without a feasible input";
  return out;
}

struct WorkerSettings {
  int passes = 1;
  std::string backend = "ipopt";
  double budget_ms = -1.0;
  double layer_force = -1.0;  // < 0: the default; 0: layers not limited by force
  bool payload_feedback = false;
};

/// The worker: loads the scenario file as excaplan_sim does, runs it with excaplan_sim's
/// option mapping, writes the result columns (one CSV line) to `result_path`.
int run_worker(const std::string& scenario_path, const std::string& result_path, const WorkerSettings& w) {
  Row r;
  const auto wall_start = Clock::now();
  try {
    const io::Scenario scenario = io::load_scenario(scenario_path);
    const Model model(scenario.machine);
    ExcavationOptions options;
    options.plant.parameters = scenario.plant_parameters;  // the drawn soil
    options.passes = w.passes;
    options.backend = nlp::parse_backend(w.backend);
    options.loop.dt_plant = scenario.sim.dt_plant;
    options.loop.dt_mpc = scenario.sim.dt_mpc;
    options.loop.local.horizon = scenario.sim.horizon;
    options.loop.log_every = 1;  // chatter is counted on every plant step
    if (w.budget_ms >= 0.0) options.loop.local.max_time = 1e-3 * w.budget_ms;
    if (w.layer_force == 0.0) options.force_limited_layers = false;
    if (w.layer_force > 0.0) options.layer_force.force_fraction = w.layer_force;
    options.loop.payload_feedback = w.payload_feedback;
    const ExcavationResult run = simulate_excavation(model, scenario.task, options);
    const ClosedLoopStats& st = run.stats;
    r["status"] = to_string(run.status);
    r["reason"] = reason_of(run);
    r["message"] = run.message;
    if (!run.passes.empty()) {
      r["plan_status"] = nlp::to_string(run.passes.front().plan.status);
      r["plan_time_s"] = number(run.passes.front().plan.plan_time);
    }
    r["volume_m3"] = number(run.total_volume());
    r["guard_stops"] = std::to_string(std::count_if(run.passes.begin(), run.passes.end(),
                                                    [](const PassResult& p) { return p.stop != PassStop::none; }));
    // How far the job got: the ground after the last pass against the achievable goal.
    r["passes_run"] = std::to_string(run.passes.size());
    if (!run.surfaces.empty()) {
      const GoalGap gap = goal_gap(run.surfaces.back(), run.goal);
      r["remaining_m3"] = number(gap.remaining_area * model.geometry().bucket_width);
      r["gap_mean_m"] = number(gap.mean_abs);
      r["gap_above_m"] = number(gap.max_above);
      r["gap_below_m"] = number(gap.max_below);
    }
    const std::pair<const char*, const local::FamilyViolation*> kinds[3] = {
        {"solver", &st.max_solver_violation}, {"plan", &st.max_violation}, {"applied", &st.max_applied_violation}};
    for (const auto& [kind, v] : kinds)
      for (int f = 0; f < 4; ++f) r[std::string(kind) + "_" + kFamilies[f]] = number((*v)[static_cast<local::ConstraintFamily>(f)]);
    r["tip_rms_m"] = number(st.tip_rms_error());
    r["mpc_calls"] = std::to_string(st.mpc_calls);
    if (st.mpc_calls > 0) {
      r["mpc_median_ms"] = number(st.solve_ms_quantile(0.5));
      r["mpc_p99_ms"] = number(st.solve_ms_quantile(0.99));
      r["mpc_max_ms"] = number(st.solve_ms_max());
      r["converged_fraction"] = number(st.converged_fraction());
    }
    r["saturation_fraction"] = number(st.saturation_fraction());
    const std::array<int, 4> ch = chatter(run.log, model.limits());
    r["chatter"] = std::to_string(ch[0] + ch[1] + ch[2] + ch[3]);
    for (int j = 0; j < 4; ++j) r[std::string("chatter_") + kJointNames[j]] = std::to_string(ch[j]);
    bool finite = finite_log(run.log) && std::isfinite(st.tip_rms_error());
    for (const auto& [kind, v] : kinds) finite = finite && std::isfinite(v->max());
    r["nan"] = finite ? "0" : "1";
    r["simulated_s"] = number(st.simulated_time);
  } catch (const std::exception& e) {
    r["status"] = "error";
    r["reason"] = "exception";
    r["message"] = e.what();
  }
  r["wall_s"] = number(std::chrono::duration<double>(Clock::now() - wall_start).count());
  {
    std::ofstream out(result_path + ".tmp");
    out << csv_line(result_columns(), r) << '\n';
    if (!out) return 1;
  }
  return std::rename((result_path + ".tmp").c_str(), result_path.c_str()) == 0 ? 0 : 1;
}

/// pass and flag from the other columns.
void derive(Row& r) {
  const std::string& status = r["status"];
  std::string flag;
  const bool ok = status == "max_passes" || status == "target_reached";
  if (ok) {
    double worst = 0.0;
    for (const char* kind : {"plan", "applied"})
      for (const char* f : kFamilies) worst = std::max(worst, as_double(r, std::string(kind) + "_" + f));
    if (worst > kTolerance) flag = "ok_beyond_limits";
  }
  if (r["nan"] == "1") flag += flag.empty() ? "nan" : ";nan";
  if (as_double(r, "chatter") > 0) flag += flag.empty() ? "chatter" : ";chatter";
  r["flag"] = flag;
  r["pass"] = ok && flag.empty() ? "1" : "0";
}

// ---- summary -------------------------------------------------------------------------------

io::Json distribution(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return io::Json{{"n", 0}};
  std::sort(v.begin(), v.end());
  const auto q = [&](double p) { return v[std::size_t(std::floor(p * double(v.size() - 1) + 0.5))]; };
  return {{"n", v.size()}, {"min", v.front()}, {"median", q(0.5)}, {"p90", q(0.9)}, {"p99", q(0.99)}, {"max", v.back()}};
}

io::Json summarize(const std::vector<Row>& rows, io::Json head) {
  io::Json s = std::move(head);
  std::map<std::string, int> status_counts, reason_counts, flag_counts;
  int passed = 0, chatter_scenarios = 0, nan_scenarios = 0, guarded = 0, passed_small = 0;
  long chatter_total = 0;
  std::vector<long> failed;
  std::map<std::string, std::vector<double>> dist;
  io::Json worst = io::Json::object();
  for (const Row& r : rows) {
    const std::string status = r.at("status");
    ++status_counts[status];
    const std::string reason = r.count("reason") ? r.at("reason") : "";
    if (r.at("pass") != "1") {
      failed.push_back(std::stol(r.at("index")));
      ++reason_counts[status + (reason.empty() ? "" : ": " + reason)];
    } else {
      ++passed;
      // A pass the guard stopped holds every limit, but may have dug next to nothing.
      if (as_double(r, "volume_m3") < kSmallVolume) ++passed_small;
    }
    if (as_double(r, "guard_stops") > 0) ++guarded;
    if (!r.at("flag").empty()) ++flag_counts[r.at("flag")];
    const double ch = as_double(r, "chatter");
    if (ch > 0) {
      ++chatter_scenarios;
      chatter_total += long(ch);
    }
    if (r.count("nan") && r.at("nan") == "1") ++nan_scenarios;
    for (const char* kind : {"solver", "plan", "applied"})
      for (const char* f : kFamilies) {
        const double v = as_double(r, std::string(kind) + "_" + f);
        if (!std::isfinite(v)) continue;
        io::Json& w = worst[kind][f];
        if (w.is_null() || v > w["value"].get<double>()) w = {{"value", v}, {"index", std::stol(r.at("index"))}};
      }
    if (as_double(r, "mpc_calls") > 0)
      for (const char* k : {"tip_rms_m", "mpc_median_ms", "mpc_p99_ms", "mpc_max_ms", "converged_fraction",
                            "saturation_fraction"})
        dist[k].push_back(as_double(r, k));
    dist["plan_time_s"].push_back(as_double(r, "plan_time_s"));
    dist["wall_s"].push_back(as_double(r, "wall_s"));
    dist["cpu_share"].push_back(as_double(r, "cpu_s") / as_double(r, "wall_s"));
  }
  s["scenarios"] = rows.size();
  s["passed"] = passed;
  s["pass_rate"] = rows.empty() ? 0.0 : double(passed) / double(rows.size());
  s["status_counts"] = status_counts;
  s["failure_reasons"] = reason_counts;
  s["flags"] = flag_counts;
  s["crashes"] = status_counts.count("crash") ? status_counts["crash"] : 0;
  s["timeouts"] = status_counts.count("timeout") ? status_counts["timeout"] : 0;
  s["nan_scenarios"] = nan_scenarios;
  s["chatter"] = {{"scenarios", chatter_scenarios}, {"sign_changes", chatter_total}, {"window_s", kChatterWindow}};
  s["guard_stopped"] = {{"scenarios", guarded}, {"passed_below_m3", passed_small}, {"m3", kSmallVolume}};
  s["worst_violation"] = worst;
  for (auto& [k, v] : dist) s[k] = distribution(v);
  s["not_passed"] = failed;
  return s;
}

void write_rows(const std::string& dir, std::vector<Row>& rows) {
  std::sort(rows.begin(), rows.end(),
            [](const Row& a, const Row& b) { return std::stol(a.at("index")) < std::stol(b.at("index")); });
  const std::vector<std::string> columns = all_columns();
  std::ofstream csv = cli::open_out(dir + "rows.csv");
  for (std::size_t i = 0; i < columns.size(); ++i) csv << (i ? "," : "") << columns[i];
  csv << '\n';
  for (const Row& r : rows) csv << csv_line(columns, r) << '\n';
  if (!csv) {
    std::cerr << cli::program_name() << ": cannot write " << dir << "rows.csv\n";
    std::exit(1);
  }
}

void write_summary(const std::string& dir, const io::Json& summary) {
  std::ofstream out = cli::open_out(dir + "summary.json");
  out << summary.dump(2) << '\n';
  if (!out) {
    std::cerr << cli::program_name() << ": cannot write " << dir << "summary.json\n";
    std::exit(1);
  }
}

bool file_exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

bool copy_file(const std::string& from, const std::string& to) {
  std::ifstream in(from, std::ios::binary);
  std::ofstream out(to, std::ios::binary);
  out << in.rdbuf();
  return bool(in) && bool(out);
}

// ---- arguments -----------------------------------------------------------------------------

long positive(const std::string& option, const std::string& text, long max = 1000000000L) {
  std::size_t used = 0;
  long n = 0;
  try {
    n = std::stol(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || text.empty() || n < 1 || n > max)
    cli::fail(option + " takes a positive integer" + (max < 1000000000L ? " up to " + std::to_string(max) : "") +
              ", not '" + text + "'");
  return n;
}

double non_negative_number(const std::string& option, const std::string& text, bool positive_only) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(v) || v < 0.0 || (positive_only && v == 0.0))
    cli::fail(option + " takes a number " + (positive_only ? "> 0" : ">= 0") + ", not '" + text + "'");
  return v;
}

std::uint64_t parse_seed(const std::string& text) {
  if (text.empty() || text.size() > 20 || text.find_first_not_of("0123456789") != std::string::npos)
    cli::fail("--seed takes a non-negative integer below 2^64, not '" + text + "'");
  errno = 0;
  const unsigned long long v = std::strtoull(text.c_str(), nullptr, 10);
  if (errno == ERANGE) cli::fail("--seed takes a non-negative integer below 2^64, not '" + text + "'");
  return std::uint64_t(v);
}

void usage(std::ostream& os) {
  os << "usage: excaplan_sweep --count N --out DIR [--seed S] [--jobs J] [--shard K/M] [--passes P]\n"
        "                      [--timeout SEC] [--backend ipopt|nlopt] [--mpc-budget-ms B]\n"
        "                      [--layer-force-fraction F] [--payload-feedback]\n"
        "       excaplan_sweep --merge DIR... --out DIR\n";
}

// ---- the parent ----------------------------------------------------------------------------

struct Running {
  long index;
  Clock::time_point start;
  bool killed = false;
};

std::string signal_text(int sig) {
  const char* name = ::strsignal(sig);
  return "signal " + std::to_string(sig) + (name ? std::string(" (") + name + ")" : std::string());
}

int sweep(long count, std::uint64_t seed, int jobs, long shard_k, long shard_m, double timeout_s,
          const WorkerSettings& w, const std::string& out_dir) {
  const std::string dir = cli::as_prefix(out_dir);
  for (const char* sub : {"", "scenarios", "logs", "work"}) cli::make_directory(dir + sub);
  ScenarioGenerator generator(seed);
  std::vector<long> indices;
  for (long i = 0; i < count; ++i)
    if (i % shard_m == shard_k - 1) indices.push_back(i);

  std::map<long, Row> params;
  std::map<pid_t, Running> running;
  std::vector<Row> rows;
  std::size_t next = 0;
  const auto work = [&](long i, const char* ext) { return dir + "work/" + std::to_string(i) + ext; };
  const auto log_path = [&](long i) { return dir + "logs/" + std::to_string(i) + ".txt"; };
  const auto start = [&](long i) {
    GeneratedScenario g = generator.generate(i);
    params[i] = parameter_row(g);
    cli::open_out(work(i, ".json")) << scenario_json(g, w.passes).dump(2) << '\n';
    std::vector<std::string> args = {"/proc/self/exe", "--worker-scenario", work(i, ".json"), "--worker-result",
                                     work(i, ".row"), "--passes", std::to_string(w.passes), "--backend", w.backend};
    if (w.budget_ms >= 0.0) args.insert(args.end(), {"--mpc-budget-ms", number(w.budget_ms)});
    if (w.layer_force >= 0.0) args.insert(args.end(), {"--layer-force-fraction", number(w.layer_force)});
    if (w.payload_feedback) args.push_back("--payload-feedback");
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::cout.flush();
    std::cerr.flush();
    const pid_t pid = ::fork();
    if (pid < 0) cli::fail(std::string("fork failed: ") + std::strerror(errno));
    if (pid == 0) {
      const int fd = ::open(log_path(i).c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd >= 0) {
        ::dup2(fd, 1);
        ::dup2(fd, 2);
        ::close(fd);
      }
      ::execv(argv[0], argv.data());
      std::_Exit(127);
    }
    running[pid] = Running{i, Clock::now()};
  };
  const auto finish = [&](const Running& run, int wait_status, const struct rusage& usage) {
    Row r = params[run.index];
    r["cpu_s"] = number(double(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
                        1e-6 * double(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec));
    const std::string row_file = work(run.index, ".row");
    const double wall = std::chrono::duration<double>(Clock::now() - run.start).count();
    std::ifstream in(row_file);
    std::string line;
    if (!run.killed && in && std::getline(in, line) && WIFEXITED(wait_status) && WEXITSTATUS(wait_status) == 0) {
      const std::vector<std::string> values = parse_csv_line(line), columns = result_columns();
      for (std::size_t c = 0; c < columns.size() && c < values.size(); ++c) r[columns[c]] = values[c];
    } else if (run.killed) {
      r["status"] = "timeout";
      r["reason"] = "no result within " + number(timeout_s) + " s";
      r["wall_s"] = number(wall);
    } else {
      r["status"] = "crash";
      r["reason"] = WIFSIGNALED(wait_status) ? signal_text(WTERMSIG(wait_status))
                                             : "exit status " + std::to_string(WEXITSTATUS(wait_status)) + " without a result";
      r["message"] = "see logs/" + std::to_string(run.index) + ".txt";
      r["wall_s"] = number(wall);
    }
    derive(r);
    const std::string scenario_file = dir + "scenarios/" + std::to_string(run.index) + ".json";
    if (r["pass"] == "1") {
      std::remove(log_path(run.index).c_str());
      std::remove(work(run.index, ".json").c_str());
    } else if (std::rename(work(run.index, ".json").c_str(), scenario_file.c_str()) != 0) {
      std::cerr << cli::program_name() << ": cannot write " << scenario_file << '\n';
    }
    std::remove(row_file.c_str());
    rows.push_back(r);
    std::cerr << "excaplan_sweep: [" << rows.size() << "/" << indices.size() << "] scenario " << run.index << ": "
              << r["status"] << (r["flag"].empty() ? "" : " (" + r["flag"] + ")")
              << (r["reason"].empty() ? "" : ", " + r["reason"]) << ", " << number(as_double(r, "wall_s")) << " s\n";
  };

  while (next < indices.size() || !running.empty()) {
    while (next < indices.size() && int(running.size()) < jobs) start(indices[next++]);
    int wait_status = 0;
    struct rusage usage {};
    const pid_t pid = ::wait4(-1, &wait_status, WNOHANG, &usage);
    if (pid > 0) {
      const auto it = running.find(pid);
      if (it != running.end()) {
        const Running run = it->second;
        running.erase(it);
        finish(run, wait_status, usage);
      }
      continue;
    }
    for (auto& [p, run] : running)
      if (!run.killed && std::chrono::duration<double>(Clock::now() - run.start).count() > timeout_s) {
        ::kill(p, SIGKILL);
        run.killed = true;
      }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ::rmdir((dir + "work").c_str());

  write_rows(dir, rows);
  io::Json head;
  head["seed"] = seed;
  head["count"] = count;
  head["shard"] = shard_m > 1 ? std::to_string(shard_k) + "/" + std::to_string(shard_m) : std::string("1/1");
  head["passes"] = w.passes;
  head["backend"] = w.backend;
  head["pass_rule"] = "status max_passes or target_reached, no NaN, no chatter";
  write_summary(dir, summarize(rows, head));
  std::cerr << "excaplan_sweep: " << rows.size() << " scenarios, results in " << dir << "summary.json\n";
  return 0;
}

int merge(const std::vector<std::string>& inputs, const std::string& out_dir) {
  const std::string dir = cli::as_prefix(out_dir);
  std::vector<Row> rows;
  std::set<long> seen;
  io::Json seed, count, passes;
  io::Json shards = io::Json::array();
  std::vector<std::string> columns = all_columns();
  for (const std::string& input : inputs) {
    const std::string in = cli::as_prefix(input);
    if (!file_exists(in + "rows.csv")) cli::fail("--merge: '" + in + "rows.csv' does not exist");
    if (!file_exists(in + "summary.json")) cli::fail("--merge: '" + in + "summary.json' does not exist");
    io::Json summary;
    try {
      summary = io::read_json_file(in + "summary.json");
      if (!summary.contains("seed") || !summary.contains("count")) cli::fail("--merge: '" + in + "summary.json' is not a sweep summary");
      if (summary.contains("merged_from")) cli::fail("--merge: '" + in + "' is already a merge; merge its shards");
    } catch (const std::exception& e) {
      cli::fail(std::string("--merge: ") + e.what());
    }
    if (seed.is_null()) {
      seed = summary["seed"];
      count = summary["count"];
      passes = summary["passes"];
    } else if (summary["seed"] != seed || summary["count"] != count || summary["passes"] != passes) {
      cli::fail("--merge: '" + in + "' is a sweep of another seed, count or passes (" + summary["seed"].dump() + ", " +
                summary["count"].dump() + ", " + summary["passes"].dump() + " against " + seed.dump() + ", " +
                count.dump() + ", " + passes.dump() + ")");
    }
    shards.push_back(summary["shard"]);
    std::ifstream csv(in + "rows.csv");
    std::string line;
    std::getline(csv, line);
    if (parse_csv_line(line) != columns) cli::fail("--merge: '" + in + "rows.csv' has other columns than this program writes");
    while (std::getline(csv, line)) {
      if (line.empty()) continue;
      const std::vector<std::string> values = parse_csv_line(line);
      if (values.size() != columns.size()) cli::fail("--merge: a row of '" + in + "rows.csv' has the wrong number of fields");
      Row r;
      for (std::size_t c = 0; c < columns.size(); ++c) r[columns[c]] = values[c];
      const long index = std::stol(r["index"]);
      if (!seen.insert(index).second)
        cli::fail("--merge: scenario " + std::to_string(index) + " appears twice (the same shard given twice?)");
      if (r["pass"] != "1") {
        const std::string from = in + "scenarios/" + r["index"] + ".json";
        cli::make_directory(dir + "scenarios");
        if (file_exists(from) && !copy_file(from, dir + "scenarios/" + r["index"] + ".json"))
          cli::fail("--merge: cannot copy " + from);
        const std::string log = in + "logs/" + r["index"] + ".txt";
        cli::make_directory(dir + "logs");
        if (file_exists(log)) copy_file(log, dir + "logs/" + r["index"] + ".txt");
      }
      rows.push_back(std::move(r));
    }
  }
  cli::make_directory(out_dir);
  std::vector<long> missing;
  for (long i = 0; i < count.get<long>(); ++i)
    if (!seen.count(i)) missing.push_back(i);
  write_rows(dir, rows);
  io::Json head;
  head["seed"] = seed;
  head["count"] = count;
  head["passes"] = passes;
  head["merged_from"] = inputs;
  head["shards"] = shards;
  head["missing_indices"] = missing;
  head["pass_rule"] = "status max_passes or target_reached, no NaN, no chatter";
  write_summary(dir, summarize(rows, head));
  std::cerr << "excaplan_sweep: merged " << rows.size() << " scenarios from " << inputs.size() << " directories"
            << (missing.empty() ? "" : "; " + std::to_string(missing.size()) + " of the sweep's indices are missing")
            << '\n';
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  cli::program_name() = "excaplan_sweep";
  long count = 0, shard_k = 1, shard_m = 1, jobs = 1, passes = 1;
  std::uint64_t seed = 1;
  double timeout_s = 900.0, budget_ms = -1.0, layer_force = -1.0;
  std::string out_dir, backend = "ipopt", worker_scenario, worker_result;
  std::vector<std::string> merge_dirs;
  bool merging = false, have_count = false, payload_feedback = false;
  std::set<std::string> given;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc || std::string(argv[i + 1]).rfind("--", 0) == 0) cli::fail(arg + " needs a value");
      return argv[++i];
    };
    if (arg.rfind("--", 0) == 0 && arg != "--merge" && !given.insert(arg).second) cli::fail(arg + " is given twice");
    if (arg == "--count") {
      count = positive(arg, value(), 100000000L);
      have_count = true;
    } else if (arg == "--seed") {
      seed = parse_seed(value());
    } else if (arg == "--jobs") {
      jobs = positive(arg, value(), 256);
    } else if (arg == "--out") {
      out_dir = value();
    } else if (arg == "--passes") {
      passes = positive(arg, value(), 100);
    } else if (arg == "--timeout") {
      timeout_s = non_negative_number(arg, value(), true);
    } else if (arg == "--backend") {
      backend = value();
    } else if (arg == "--mpc-budget-ms") {
      budget_ms = non_negative_number(arg, value(), false);
    } else if (arg == "--layer-force-fraction") {  // 0: layers not limited by the soil's force
      layer_force = non_negative_number(arg, value(), false);
      if (layer_force > 1.0) cli::fail("--layer-force-fraction takes a fraction in [0, 1] (0: off), not " + number(layer_force));
    } else if (arg == "--payload-feedback") {
      payload_feedback = true;
    } else if (arg == "--shard") {
      const std::string text = value();
      const std::size_t slash = text.find('/');
      if (slash == std::string::npos) cli::fail("--shard takes K/M with 1 <= K <= M, not '" + text + "'");
      shard_k = positive("--shard K", text.substr(0, slash));
      shard_m = positive("--shard M", text.substr(slash + 1));
      if (shard_k > shard_m) cli::fail("--shard takes K/M with 1 <= K <= M, not '" + text + "'");
    } else if (arg == "--merge") {
      if (merging) cli::fail("--merge is given twice");
      merging = true;
      while (i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0) merge_dirs.push_back(argv[++i]);
      if (merge_dirs.empty()) cli::fail("--merge needs at least one sweep directory");
    } else if (arg == "--worker-scenario") {  // hidden: one scenario in a worker process
      worker_scenario = value();
    } else if (arg == "--worker-result") {
      worker_result = value();
    } else if (arg == "--help" || arg == "-h") {
      usage(std::cout);
      return 0;
    } else {
      usage(std::cerr);
      cli::fail("unknown argument '" + arg + "'");
    }
  }
  try {
    (void)nlp::parse_backend(backend);
  } catch (const std::exception& e) {
    cli::fail(e.what());
  }
  if (!nlp::is_available(nlp::parse_backend(backend))) cli::fail("back end '" + backend + "' was not compiled in");
  WorkerSettings w;
  w.passes = int(passes);
  w.backend = backend;
  w.budget_ms = budget_ms;
  w.layer_force = layer_force;
  w.payload_feedback = payload_feedback;
  if (!worker_scenario.empty() || !worker_result.empty()) {
    if (worker_scenario.empty() || worker_result.empty()) cli::fail("--worker-scenario and --worker-result go together");
    return run_worker(worker_scenario, worker_result, w);
  }
  if (out_dir.empty()) cli::fail("--out DIR is required");
  if (merging) {
    for (const char* o : {"--count", "--seed", "--jobs", "--shard", "--passes", "--timeout", "--backend", "--mpc-budget-ms",
                          "--layer-force-fraction", "--payload-feedback"})
      if (given.count(o)) cli::fail(std::string("--merge takes only --out, not ") + o);
    for (const std::string& d : merge_dirs)
      if (cli::as_prefix(d) == cli::as_prefix(out_dir)) cli::fail("--merge: the output directory is one of the inputs");
    return merge(merge_dirs, out_dir);
  }
  if (!have_count) cli::fail("--count N is required (or --merge DIR...)");
  return sweep(count, seed, int(jobs), shard_k, shard_m, timeout_s, w, out_dir);
}
