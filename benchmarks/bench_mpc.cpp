// Local planner (SPEC §6): one warm-started MPC solve per benchmark iteration, replaying the
// states and disturbance estimates recorded in a closed loop (plant with friction, FEE soil and
// payload at 1 ms, momentum observer, FL-PID, MPC every 20 ms) against synthetic references
// shaped like the two scenarios of SPEC §8:
//   shallow: swing from 1.2 rad to 0, a long cut at z = -0.4 m from x = 8.8 to 5 m, curl and
//            lift, swing to the dump pose;
//   deep:    a scoop down to z = -1.6 m with a strong curl, then the lift and the dump swing.
// A benchmark run replays the whole sequence once, in order, starting cold (as after a new
// global plan); every later solve is warm-started from the previous one. Counters:
//   violation     max normalised violation of eq. (10) over all returned plans (exact formulas)
//   iterations    mean DDP iterations per solve;   us_per_iteration  wall time / iterations
//   median_ms, p99_ms, max_ms   wall time per solve (plan() as a whole)
//   median_cpu_ms, p99_cpu_ms, us_per_iteration_cpu   the same from the thread's CPU clock
//                 (insensitive to other processes sharing the core)
//   budget_ratio  mean time per solve / 33.3 ms (the paper's slowest rate, 30 Hz)
//   solved        fraction of solves with status `solved`
// Run on one core, e.g.
//   taskset -c 1 ./build-local/benchmarks/bench_mpc --benchmark_repetitions=5
//       --benchmark_report_aggregates_only=true          (one command line)
#include "excaplan/control/motion_controller.hpp"
#include "excaplan/local/local_planner.hpp"
#include "excaplan/local/reference.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/sim/plant.hpp"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using excaplan::local::LocalPlan;
using excaplan::local::LocalPlanner;
using excaplan::local::SampledReference;

const excaplan::Model& model() {
  static const excaplan::Model m;
  return m;
}

/// A waypoint of a synthetic reference: the swing angle and the tip pose [x, z, theta] in F_C,
/// and how much slower than the velocity limits the segment that ends here is driven.
struct Waypoint {
  double swing, x, z, theta;
  double slowdown = 1.0;
};

/// Cubic Hermite through the waypoints' q_L (Catmull-Rom tangents, at rest at both ends), each
/// segment timed so that no coordinate's mean speed exceeds its velocity limit / slowdown x 0.6,
/// sampled every 10 ms. Like a global plan it respects the velocity limits but not the pump
/// flows, the power or the forces: that is the local planner's job.
SampledReference make_reference(const std::vector<Waypoint>& wps) {
  const excaplan::Limits& lim = model().limits();
  std::vector<Eigen::Vector4d> q;
  for (const Waypoint& w : wps) {
    const auto ik = model().inverse_kinematics(Eigen::Vector3d(w.x, w.z, w.theta), w.swing);
    if (!ik.ok()) throw std::runtime_error("bench_mpc: unreachable waypoint");
    q.push_back(ik.q_L);
  }
  std::vector<double> t{0.0};
  for (std::size_t i = 1; i < q.size(); ++i) {
    double T = 0.3;
    for (int j = 0; j < 4; ++j) {
      const double d = q[i](j) - q[i - 1](j);
      const double vmax = d > 0.0 ? lim.velocity_max(j) : -lim.velocity_min(j);
      T = std::max(T, wps[i].slowdown * std::abs(d) / (0.6 * vmax));
    }
    t.push_back(t.back() + T);
  }
  std::vector<Eigen::Vector4d> m(q.size(), Eigen::Vector4d::Zero());
  for (std::size_t i = 1; i + 1 < q.size(); ++i) m[i] = (q[i + 1] - q[i - 1]) / (t[i + 1] - t[i - 1]);
  const double dt = 0.01;
  const int n = static_cast<int>(std::ceil(t.back() / dt)) + 1;
  Eigen::MatrixXd Q(4, n), Qd(4, n), Qdd(4, n);
  std::size_t seg = 0;
  for (int k = 0; k < n; ++k) {
    const double tk = std::min(k * dt, t.back());
    while (seg + 2 < t.size() && tk > t[seg + 1]) ++seg;
    const double h = t[seg + 1] - t[seg], s = (tk - t[seg]) / h, s2 = s * s, s3 = s2 * s;
    const Eigen::Vector4d &p0 = q[seg], &p1 = q[seg + 1], &m0 = m[seg], &m1 = m[seg + 1];
    Q.col(k) = (2 * s3 - 3 * s2 + 1) * p0 + (-2 * s3 + 3 * s2) * p1 + h * ((s3 - 2 * s2 + s) * m0 + (s3 - s2) * m1);
    Qd.col(k) = (6 * s2 - 6 * s) / h * (p0 - p1) + (3 * s2 - 4 * s + 1) * m0 + (3 * s2 - 2 * s) * m1;
    Qdd.col(k) = (12 * s - 6) / (h * h) * (p0 - p1) + ((6 * s - 4) * m0 + (6 * s - 2) * m1) / h;
  }
  return SampledReference(0.0, dt, Q, Qd, Qdd);
}

SampledReference shallow_reference() {
  return make_reference({{1.2, 6.0, 2.0, 1.2},
                         {0.0, 9.0, 0.3, 1.0},
                         {0.0, 8.8, -0.4, 1.3, 1.5},
                         {0.0, 7.0, -0.4, 1.7, 2.0},
                         {0.0, 5.0, -0.4, 2.2, 2.0},
                         {0.0, 5.0, 0.5, 2.6, 1.5},
                         {M_PI / 2, 6.0, 3.0, 2.9}});
}

SampledReference deep_reference() {
  return make_reference({{1.2, 6.0, 2.0, 1.2},
                         {0.0, 8.5, 0.0, 1.2},
                         {0.0, 7.7, -1.0, 1.4, 2.0},
                         {0.0, 7.1, -1.6, 1.9, 2.5},
                         {0.0, 6.5, -1.0, 2.5, 2.5},
                         {0.0, 6.1, 0.5, 2.9, 1.5},
                         {M_PI / 2, 6.0, 3.0, 2.9}});
}

/// What the MPC saw at one call of the recorded closed loop.
struct Sample {
  double t;
  excaplan::local::Vector8d x;
  Eigen::Vector4d delta_hat;
};

struct Scenario {
  std::string name;
  std::unique_ptr<SampledReference> reference;
  std::vector<Sample> samples;
  double recorded_violation = 0.0;
};

/// Runs the closed loop once (plant + MotionController) and records the MPC's inputs. The
/// recording planner has no wall-clock budget, so the sequence does not depend on the load of
/// the machine.
void record(Scenario& s) {
  const excaplan::Model& m = model();
  const double t_end = s.reference->end_time() + 0.5;
  const Eigen::Vector4d q0 = m.joint_angles(s.reference->evaluate(0.0).q);
  excaplan::Plant plant(m, excaplan::PlantOptions{}, q0);
  excaplan::MotionControllerOptions o;
  o.dt = plant.options().dt;
  o.dt_mpc = 0.02;
  o.local.max_time = 0.0;
  excaplan::MotionController controller(m, o);
  controller.set_reference(*s.reference);
  const int steps = static_cast<int>(std::lround(t_end / o.dt));
  excaplan::ControllerInput in;
  excaplan::ControllerOutput out;
  for (int i = 0; i < steps; ++i) {
    const excaplan::Vector8d meas = plant.measured_state();
    in.t = plant.time();
    in.q_theta = meas.head<4>();
    in.qdot_theta = meas.tail<4>();
    if (i == 0) controller.reset(in);
    controller.update(in, out);
    if (out.replanned) {
      // What the MPC saw: x_L and Delta_hat_L = J_L^T Delta_hat.
      const auto ls = m.linkage().evaluate_angles(in.q_theta);
      s.samples.push_back({in.t, out.x_L, ls.dtheta_dL().cwiseProduct(out.disturbance_estimate)});
      s.recorded_violation = std::max(s.recorded_violation, out.plan->max_violation());
    }
    const excaplan::PlantStepResult r = plant.step(out.u);
    if (!r.ok()) throw std::runtime_error("bench_mpc: the recorded closed loop failed");
    in.u_applied = r.u_applied;
  }
}

double thread_seconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  const auto i = static_cast<std::size_t>(std::ceil(p * static_cast<double>(v.size()))) - 1;
  return v[std::min(i, v.size() - 1)];
}

void BM_MpcSolve(benchmark::State& state, const Scenario* s) {
  LocalPlanner planner(model(), *s->reference);  // default options: 15 iterations, 5 ms
  const std::size_t n = s->samples.size();
  std::vector<double> wall, cpu;
  wall.reserve(n);
  cpu.reserve(n);
  double iterations = 0.0, violation = 0.0, solved = 0.0;
  std::size_t i = 0;
  for (auto _ : state) {
    const Sample& smp = s->samples[i];
    const double c0 = thread_seconds();
    const LocalPlan& p = planner.plan(smp.t, smp.x, smp.delta_hat);
    cpu.push_back(thread_seconds() - c0);
    wall.push_back(p.solve_time);
    iterations += p.iterations;
    violation = std::max(violation, p.max_violation());
    solved += p.status == excaplan::solver::Status::solved ? 1.0 : 0.0;
    benchmark::DoNotOptimize(p.states.back());
    if (++i == n) i = 0;  // a new pass starts cold: t goes back
  }
  const double solves = static_cast<double>(wall.size());
  double total = 0.0, total_cpu = 0.0;
  for (double w : wall) total += w;
  for (double c : cpu) total_cpu += c;
  state.counters["violation"] = violation;
  state.counters["iterations"] = iterations / solves;
  state.counters["us_per_iteration"] = 1e6 * total / std::max(iterations, 1.0);
  state.counters["median_ms"] = 1e3 * percentile(wall, 0.5);
  state.counters["p99_ms"] = 1e3 * percentile(wall, 0.99);
  state.counters["max_ms"] = 1e3 * percentile(wall, 1.0);
  state.counters["median_cpu_ms"] = 1e3 * percentile(cpu, 0.5);
  state.counters["p99_cpu_ms"] = 1e3 * percentile(cpu, 0.99);
  state.counters["us_per_iteration_cpu"] = 1e6 * total_cpu / std::max(iterations, 1.0);
  state.counters["budget_ratio"] = total / solves / (1.0 / 30.0);
  state.counters["solved"] = solved / solves;
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  static Scenario scenarios[2];
  scenarios[0].name = "shallow";
  scenarios[0].reference = std::make_unique<SampledReference>(shallow_reference());
  scenarios[1].name = "deep";
  scenarios[1].reference = std::make_unique<SampledReference>(deep_reference());
  for (Scenario& s : scenarios) {
    record(s);
    std::fprintf(stderr, "bench_mpc: %s: %zu recorded MPC calls over %.1f s (recording violation %.2e)\n",
                 s.name.c_str(), s.samples.size(), s.reference->end_time() + 0.5, s.recorded_violation);
    benchmark::RegisterBenchmark(("BM_MpcSolve/" + s.name).c_str(), BM_MpcSolve, &s)
        ->Iterations(static_cast<benchmark::IterationCount>(s.samples.size()))
        ->Unit(benchmark::kMicrosecond);
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
