// Local planner (SPEC §6), two groups of benchmarks.
//
// BM_MpcSolve/{shallow,deep}/{default,previous}: one warm-started MPC solve per benchmark
// iteration (`previous`: tolerance 1e-4 without the active-set polish, the defaults before it),
// replaying the states and disturbance estimates recorded in a closed loop (plant with
// friction, FEE soil and payload at 1 ms, momentum observer, FL-PID, MPC every 20 ms) against
// synthetic references shaped like the two scenarios of SPEC §8:
//   shallow: swing from 1.2 rad to 0, a long cut at z = -0.4 m from x = 8.8 to 5 m, curl and
//            lift, swing to the dump pose;
//   deep:    a scoop down to z = -1.6 m with a strong curl, then the lift and the dump swing.
// The recording's MPC is solved to convergence (3000 iterations, tolerance 1e-7, no time
// budget), so the replayed states do not depend on the defaults being measured. A benchmark
// run replays the whole sequence once, in order, starting cold (as after a new global plan);
// every later solve is warm-started from the previous one. Counters:
//   violation     max normalised violation of eq. (10) over all returned plans (exact formulas)
//   iterations    mean DDP iterations per solve;   us_per_iteration  wall time / iterations
//   median_ms, p99_ms, max_ms   wall time per solve (plan() as a whole)
//   median_cpu_ms, p99_cpu_ms, us_per_iteration_cpu   the same from the thread's CPU clock
//                 (insensitive to other processes sharing the core)
//   budget_ratio  mean time per solve / 33.3 ms (the paper's slowest rate, 30 Hz)
//   solved        fraction of solves with status `solved`
//   infeasible, max_iterations, max_time   fractions of solves that ended with those statuses
//   no_feasible_input  fraction of solves whose plan has a stage the feasibility filter found
//                 no input within the limits for (a load beyond the cylinders: no solve of such
//                 a problem can converge);  solved_of_feasible  solved among the others
//
// BM_MpcRecovery/<case>/<variant>: constraint-active recovery (issue 10, item 4). The machine
// starts off a rest-to-rest reference move, at rest, under a constant estimated load
// Delta_hat_L, so that force and pump-flow limits bind in many steps. A closed loop of 100 MPC
// steps at 20 ms, the plan's x_1 becoming the next state (no plant); one benchmark iteration is
// one solve, a run is the whole loop (cold first solve, then warm starts). Cases (offset =
// start - reference, [rad, m, m, m]; load in N and N m):
//   dig8cm       test_recovery's move (boom, arm and bucket extend, 0.3 rad swing, 3 s), offset
//                (0.1, -0.08, 0.08, 0.05), digging load (0, -2e5, -2.5e5, -1e5)
//   boom5cm      the same move, offset (-0.05, 0.05, -0.05, 0), heavy boom load (0, -5e5, -1e5, 0)
//   armbucket10cm  the same move, offset (0, -0.1, -0.1, 0.1), load (0, 0, -3e5, -1.5e5)
//   dig20cm      the same move, a larger offset (0.2, -0.2, 0.2, 0.1), the digging load
//   fastswing    a 0.5 rad swing in 1.6 s (2.7x the test's swing rate) with a 0.1 m boom lift,
//                0.08 rad / 5 cm behind, boom load (0, -2e5, 0, 0): the swing torque binds
//   digdown      a dig-like move toward the ground over 4.5 s (boom down 0.25 m, arm out 0.5 m,
//                bucket curls 0.4 m), 8 cm off, soil reaction (0, 1.5e5, 2.9e5, 1.5e5)
//   flowbound    boom and arm extend together by 0.25 m in 3 s, faster than pump 2 can feed
//                (1.3x at the peak), 3 cm behind, a light load (0, -5e4, -3e4, 0): the flows
//                bind, not the forces
// Variants: `default` is LocalPlannerOptions{} (its wall-clock budgets, 15 warm / 200 cold
// iterations, tolerance 1e-6, the active-set polish); `tol1e-4` the same with
// solver.constraint_tolerance = 1e-4 (the default before the polish); `nopolish` the default
// without the polish (the augmented Lagrangian alone).
// The set-up (once per case, not timed) runs the same loop with a converged planner (3000
// iterations warm and cold, tolerance 1e-7, cost tolerance 1e-12, no time limit). Counters:
//   median_ms, p90_ms, p99_ms, max_ms               wall time per solve (plan() as a whole)
//   median_cpu_ms, p90_cpu_ms, p99_cpu_ms, max_cpu_ms   the thread's CPU time per solve
//   converged     fraction of solves with LocalPlan::converged()
//   tol1e6        fraction whose own plan (solver_violation, before the feasibility filter)
//                 keeps every limit to 1e-6 (normalised, exact formulas of eq. (10))
//   solver_violation  max of that over the loop;  violation  max over the returned plans,
//                 recomputed here from the raw limit formulas (after the filter)
//   iterations, max_iterations   mean and max DDP iterations per solve
//   polish        mean active-set polish steps per solve
//   binding       fraction of steps whose first stage has a force (u_0) or a pump flow (x_1)
//                 within 1 % of its limit; bind_force, bind_flow the two separately
//   holds         steps whose first input is the hold (|v_0| < 1e-6) while > 2 cm / rad off
//   cost_ratio    closed-loop cost (sum of eq. (14)'s stage cost, default MpcWeights, at the
//                 executed x_k, v_0) / the converged loop's;  ref_converged  fraction of the
//                 converged loop's solves that are `solved`
// Run on one core, e.g.
//   taskset -c 1 ./build-local/benchmarks/bench_mpc --benchmark_repetitions=5
//       --benchmark_report_aggregates_only=true          (one command line)
//   taskset -c 1 ./build-local/benchmarks/bench_mpc --benchmark_filter=Recovery
//       --benchmark_repetitions=3 --benchmark_report_aggregates_only=true
// The wall-clock budgets make the recovery loops depend on the load of the machine; the CPU
// counters and the converged planner do not.
#include "excaplan/control/motion_controller.hpp"
#include "excaplan/local/constraints.hpp"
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
#include <utility>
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
  // The recording's planner is solved to convergence, not the defaults under test: the states
  // replayed are then the same for every variant and every change of the defaults (with the
  // defaults recording, a change of the solver also changed the workload it was measured on).
  o.local.max_time = 0.0;
  o.local.cold_start_max_time = 0.0;
  o.local.max_iterations = 3000;
  o.local.cold_start_max_iterations = 3000;
  o.local.solver.constraint_tolerance = 1e-7;
  o.local.solver.cost_tolerance = 1e-12;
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
    in.u_applied = r.actuator_force();  // measured, as ClosedLoop feeds the observer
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

void BM_MpcSolve(benchmark::State& state, const Scenario* s, excaplan::local::LocalPlannerOptions options) {
  LocalPlanner planner(model(), *s->reference, options);  // budgets: 15 iterations, 5 ms
  const std::size_t n = s->samples.size();
  std::vector<double> wall, cpu;
  wall.reserve(n);
  cpu.reserve(n);
  double iterations = 0.0, violation = 0.0, solved = 0.0, infeasible = 0.0, out_of_iterations = 0.0, out_of_time = 0.0;
  double without_feasible_input = 0.0, solved_feasible = 0.0;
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
    infeasible += p.status == excaplan::solver::Status::infeasible ? 1.0 : 0.0;
    out_of_iterations += p.status == excaplan::solver::Status::max_iterations ? 1.0 : 0.0;
    out_of_time += p.status == excaplan::solver::Status::max_time ? 1.0 : 0.0;
    if (p.infeasible_stages > 0)
      without_feasible_input += 1.0;
    else if (p.status == excaplan::solver::Status::solved)
      solved_feasible += 1.0;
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
  state.counters["infeasible"] = infeasible / solves;
  state.counters["max_iterations"] = out_of_iterations / solves;
  state.counters["max_time"] = out_of_time / solves;
  state.counters["no_feasible_input"] = without_feasible_input / solves;
  state.counters["solved_of_feasible"] = solved_feasible / std::max(1.0, solves - without_feasible_input);
}


// ---------------------------------------------------------------------------------------------
// Recovery under binding limits.

using excaplan::local::LocalPlannerOptions;
using excaplan::local::ReferencePoint;
using excaplan::local::Vector8d;

/// Minimum-jerk rest-to-rest move of q_L from `from` to `to` over [start, start + duration]:
/// q = from + s(tau) (to - from), s = 10 tau^3 - 15 tau^4 + 6 tau^5, holding the end points
/// outside. noexcept and allocation-free, as the planner needs.
struct MinimumJerkMove {
  Eigen::Vector4d from, to;
  double duration;
  double start;

  ReferencePoint operator()(double t) const noexcept {
    const double tau = std::min(1.0, std::max(0.0, (t - start) / duration));
    const double w = 1.0 - tau;
    const Eigen::Vector4d span = to - from;
    ReferencePoint r;
    r.q = from + (tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))) * span;
    r.qdot = (30.0 * tau * tau * w * w / duration) * span;
    r.qddot = (60.0 * tau * w * (w - tau) / (duration * duration)) * span;
    return r;
  }
};

struct RecoveryCase {
  std::string name;
  MinimumJerkMove move;
  Eigen::Vector4d offset;  ///< x_0's position minus the reference's at t = 0 (rad, m, m, m)
  Eigen::Vector4d load;    ///< Delta_hat_L, held over the loop (N m, N, N, N)
};

constexpr int kRecoverySteps = 100;
constexpr double kRecoveryDt = 0.02;

/// eq. (14)'s stage cost at (x, v) against r, from the default MpcWeights (acceleration term
/// centred on the reference's, as LocalPlannerOptions::use_reference_acceleration).
double tracking_cost(const Vector8d& x, const Eigen::Vector4d& v, const ReferencePoint& r) {
  const excaplan::local::MpcWeights w;
  const Eigen::Vector4d eq = (x.head<4>() - r.q).cwiseQuotient(w.position_scale);
  const Eigen::Vector4d ev = (x.tail<4>() - r.qdot).cwiseQuotient(w.velocity_scale);
  const Eigen::Vector4d ea = (v - r.qddot).cwiseQuotient(w.acceleration_scale);
  return 0.5 * w.cost_scale * (eq.squaredNorm() + ev.squaredNorm() + ea.squaredNorm());
}

/// Normalised violation of eq. (10) of a returned plan, from the limits alone (not
/// PhysicalConstraints): forces and power at the inputs, strokes and exact pump flows at x_1..x_N.
double limit_violation(const excaplan::Limits& lim, const LocalPlan& p) {
  double worst = 0.0;
  for (std::size_t k = 0; k < p.u.size(); ++k) {
    const Eigen::Vector4d& u = p.u[k];
    const Eigen::Vector4d over = (u - lim.force_max).cwiseQuotient(lim.force_max.cwiseAbs());
    const Eigen::Vector4d under = (lim.force_min - u).cwiseQuotient(lim.force_min.cwiseAbs());
    worst = std::max({worst, over.maxCoeff(), under.maxCoeff(),
                      (u.dot(p.states[k].tail<4>()) - lim.power_max) / lim.power_max});
  }
  const Eigen::Vector3d range = lim.cylinder_length_max - lim.cylinder_length_min;
  for (std::size_t k = 1; k < p.states.size(); ++k) {
    const Eigen::Vector3d L = p.states[k].segment<3>(1);
    const Eigen::Vector4d qd = p.states[k].tail<4>();
    worst = std::max({worst, (L - lim.cylinder_length_max).cwiseQuotient(range).maxCoeff(),
                      (lim.cylinder_length_min - L).cwiseQuotient(range).maxCoeff()});
    const Eigen::Vector2d flow =
        lim.pump_area_extend * qd.cwiseMax(0.0) - lim.pump_area_retract * qd.cwiseMin(0.0);
    worst = std::max(worst, ((flow - lim.pump_flow_max).cwiseQuotient(lim.pump_flow_max)).maxCoeff());
  }
  return worst;
}

/// Everything one closed-loop step contributes to the recovery counters.
struct StepRecord {
  double wall = 0.0, cpu = 0.0;
  int iterations = 0;
  int polish_steps = 0;
  int rollouts = 0;
  bool converged = false;
  double solver_violation = 0.0;  ///< the solver's own plan, before the filter
  double violation = 0.0;         ///< the returned plan, recomputed
  bool force_binds = false, flow_binds = false, hold = false;
  double cost = 0.0;
};

/// The closed loop of one case: plan at x_i, step to the plan's x_1.
class RecoveryLoop {
 public:
  RecoveryLoop(const RecoveryCase& c, const LocalPlannerOptions& o)
      : case_(c),
        reference_(excaplan::local::make_function_reference(c.move)),
        planner_(model(), reference_, o),
        constraints_(model().limits()) {
    restart();
  }
  void restart() {
    i_ = 0;
    x_ = Vector8d::Zero();
    x_.head<4>() = case_.move(0.0).q + case_.offset;
  }
  bool done() const { return i_ == kRecoverySteps; }
  double position_error() const { return (x_.head<4>() - case_.move(kRecoveryDt * i_).q).cwiseAbs().maxCoeff(); }

  StepRecord step() {
    const excaplan::Limits& lim = model().limits();
    const double t = kRecoveryDt * i_;
    StepRecord s;
    const double c0 = thread_seconds();
    const LocalPlan& p = planner_.plan(t, x_, case_.load);
    s.cpu = thread_seconds() - c0;
    s.wall = p.solve_time;
    if (!p.usable() || p.states.size() < 2) throw std::runtime_error("bench_mpc: unusable recovery plan");
    s.iterations = p.iterations;
    s.polish_steps = p.polish_steps;
    s.rollouts = p.rollouts;
    s.converged = p.converged();
    s.solver_violation = p.solver_violation.max();
    s.violation = limit_violation(lim, p);
    const Eigen::Vector4d& u0 = p.u[0];
    const double force = std::max(u0.cwiseQuotient(lim.force_max).maxCoeff(), u0.cwiseQuotient(lim.force_min).maxCoeff());
    const double flow = constraints_.flows(p.states[1].tail<4>()).cwiseQuotient(lim.pump_flow_max).maxCoeff();
    s.force_binds = force >= 0.99;
    s.flow_binds = flow >= 0.99;
    const ReferencePoint r = case_.move(t);
    s.hold = (x_.head<4>() - r.q).cwiseAbs().maxCoeff() > 0.02 && p.v[0].cwiseAbs().maxCoeff() < 1e-6;
    s.cost = tracking_cost(x_, p.v[0], r);
    x_ = p.states[1];
    ++i_;
    return s;
  }

 private:
  const RecoveryCase& case_;
  excaplan::local::FunctionReference<MinimumJerkMove> reference_;
  LocalPlanner planner_;
  excaplan::local::PhysicalConstraints constraints_;
  Vector8d x_;
  int i_ = 0;
};

struct RecoveryScenario {
  RecoveryCase c;
  // The converged loop (set-up).
  double converged_cost = 0.0;
  double converged_solved = 0.0;
  double converged_binding = 0.0;
  double converged_final_error = 0.0;
  int converged_holds = 0;
  double converged_max_iterations = 0.0;
  bool ready = false;
};

LocalPlannerOptions converged_options() {
  LocalPlannerOptions o;
  o.max_time = 0.0;
  o.cold_start_max_time = 0.0;
  o.max_iterations = 3000;
  o.cold_start_max_iterations = 3000;
  o.solver.constraint_tolerance = 1e-7;
  o.solver.cost_tolerance = 1e-12;
  return o;
}

void run_converged(RecoveryScenario& s) {
  RecoveryLoop loop(s.c, converged_options());
  int solved = 0, binding = 0, iterations = 0;
  while (!loop.done()) {
    const StepRecord r = loop.step();
    s.converged_cost += r.cost;
    solved += r.converged ? 1 : 0;
    binding += (r.force_binds || r.flow_binds) ? 1 : 0;
    s.converged_holds += r.hold ? 1 : 0;
    iterations = std::max(iterations, r.iterations);
  }
  s.converged_solved = solved / static_cast<double>(kRecoverySteps);
  s.converged_binding = binding / static_cast<double>(kRecoverySteps);
  s.converged_final_error = loop.position_error();
  s.converged_max_iterations = iterations;
  s.ready = true;
  std::fprintf(stderr,
               "bench_mpc: recovery %s: converged loop cost %.6g, %.0f%% solved, binding %.0f%%, %d holds, "
               "max %g iterations, final error %.1f mm\n",
               s.c.name.c_str(), s.converged_cost, 100.0 * s.converged_solved, 100.0 * s.converged_binding,
               s.converged_holds, s.converged_max_iterations, 1e3 * s.converged_final_error);
}

void BM_MpcRecovery(benchmark::State& state, RecoveryScenario* s, LocalPlannerOptions o) {
  if (!s->ready) run_converged(*s);  // set-up, once per case (not timed)
  RecoveryLoop loop(s->c, o);  // the variant's options, with the default wall-clock budgets
  std::vector<StepRecord> steps;
  steps.reserve(kRecoverySteps);
  std::vector<double> pass_costs{0.0};
  for (auto _ : state) {
    if (loop.done()) {  // another pass: t goes back, the planner starts cold
      loop.restart();
      pass_costs.push_back(0.0);
    }
    steps.push_back(loop.step());
    pass_costs.back() += steps.back().cost;
  }
  std::vector<double> wall, cpu;
  double iterations = 0.0, max_iterations = 0.0, converged = 0.0, tol = 0.0, sv = 0.0, viol = 0.0;
  double force = 0.0, flow = 0.0, binding = 0.0, holds = 0.0, polish = 0.0, rollouts = 0.0;
  for (const StepRecord& r : steps) {
    wall.push_back(r.wall);
    cpu.push_back(r.cpu);
    iterations += r.iterations;
    max_iterations = std::max(max_iterations, static_cast<double>(r.iterations));
    converged += r.converged ? 1.0 : 0.0;
    tol += r.solver_violation <= 1e-6 ? 1.0 : 0.0;
    sv = std::max(sv, r.solver_violation);
    viol = std::max(viol, r.violation);
    force += r.force_binds ? 1.0 : 0.0;
    flow += r.flow_binds ? 1.0 : 0.0;
    binding += (r.force_binds || r.flow_binds) ? 1.0 : 0.0;
    holds += r.hold ? 1.0 : 0.0;
    polish += r.polish_steps;
    rollouts += r.rollouts;
  }
  const double n = static_cast<double>(steps.size());
  // Only complete passes count toward the cost.
  if (!loop.done()) pass_costs.pop_back();
  double cost = 0.0;
  for (double c : pass_costs) cost += c;
  cost /= std::max<double>(1.0, static_cast<double>(pass_costs.size()));
  state.counters["median_ms"] = 1e3 * percentile(wall, 0.5);
  state.counters["p90_ms"] = 1e3 * percentile(wall, 0.9);
  state.counters["p99_ms"] = 1e3 * percentile(wall, 0.99);
  state.counters["max_ms"] = 1e3 * percentile(wall, 1.0);
  state.counters["median_cpu_ms"] = 1e3 * percentile(cpu, 0.5);
  state.counters["p90_cpu_ms"] = 1e3 * percentile(cpu, 0.9);
  state.counters["p99_cpu_ms"] = 1e3 * percentile(cpu, 0.99);
  state.counters["max_cpu_ms"] = 1e3 * percentile(cpu, 1.0);
  state.counters["converged"] = converged / n;
  state.counters["tol1e6"] = tol / n;
  state.counters["solver_violation"] = sv;
  state.counters["violation"] = viol;
  state.counters["iterations"] = iterations / n;
  state.counters["max_iterations"] = max_iterations;
  state.counters["binding"] = binding / n;
  state.counters["bind_force"] = force / n;
  state.counters["bind_flow"] = flow / n;
  state.counters["holds"] = holds;
  state.counters["polish"] = polish / n;
  state.counters["rollouts"] = rollouts / n;
  state.counters["cost_ratio"] = pass_costs.empty() ? 0.0 : cost / s->converged_cost;
  state.counters["ref_converged"] = s->converged_solved;
}

std::vector<RecoveryCase> recovery_cases() {
  using V = Eigen::Vector4d;
  // test_recovery's move: boom, arm and bucket extend with a 0.3 rad swing over 3 s.
  const MinimumJerkMove lift{V(0.0, 2.8, 3.0, 2.2), V(0.3, 3.1, 3.5, 2.4), 3.0, 0.2};
  const MinimumJerkMove swing{V(0.0, 2.7, 3.2, 2.3), V(0.5, 2.8, 3.2, 2.3), 1.6, 0.1};
  const MinimumJerkMove dig{V(0.0, 3.1, 3.0, 2.0), V(0.0, 2.85, 3.5, 2.4), 4.5, 0.0};
  const MinimumJerkMove feed{V(0.0, 2.7, 3.0, 2.1), V(0.0, 2.95, 3.25, 2.1), 3.0, 0.0};
  return {
      {"dig8cm", lift, V(0.1, -0.08, 0.08, 0.05), V(0.0, -2e5, -2.5e5, -1e5)},
      {"boom5cm", lift, V(-0.05, 0.05, -0.05, 0.0), V(0.0, -5e5, -1e5, 0.0)},
      {"armbucket10cm", lift, V(0.0, -0.1, -0.1, 0.1), V(0.0, 0.0, -3e5, -1.5e5)},
      {"dig20cm", lift, V(0.2, -0.2, 0.2, 0.1), V(0.0, -2e5, -2.5e5, -1e5)},
      {"fastswing", swing, V(-0.08, -0.05, 0.0, 0.0), V(0.0, -2e5, 0.0, 0.0)},
      {"digdown", dig, V(0.0, 0.08, -0.08, -0.05), V(0.0, 1.5e5, 2.9e5, 1.5e5)},
      {"flowbound", feed, V(0.0, -0.03, -0.03, 0.0), V(0.0, -5e4, -3e4, 0.0)},
  };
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
    // `previous`: the defaults before the active-set polish (tolerance 1e-4, no polish), on the
    // same recording.
    excaplan::local::LocalPlannerOptions previous;
    previous.solver.constraint_tolerance = 1e-4;
    previous.solver.polish = false;
    for (const auto& [variant, options] : {std::pair<const char*, excaplan::local::LocalPlannerOptions>{"default", {}},
                                           std::pair<const char*, excaplan::local::LocalPlannerOptions>{"previous", previous}})
      benchmark::RegisterBenchmark(("BM_MpcSolve/" + s.name + "/" + variant).c_str(), BM_MpcSolve, &s, options)
          ->Iterations(static_cast<benchmark::IterationCount>(s.samples.size()))
          ->Unit(benchmark::kMicrosecond);
  }
  static std::vector<RecoveryScenario> recovery;
  for (RecoveryCase& c : recovery_cases()) recovery.push_back({std::move(c)});
  for (RecoveryScenario& s : recovery) {
    const LocalPlannerOptions defaults;
    LocalPlannerOptions loose = defaults, no_polish = defaults;
    loose.solver.constraint_tolerance = 1e-4;
    no_polish.solver.polish = false;
    for (const auto& [variant, options] : {std::pair<const char*, LocalPlannerOptions>{"default", defaults},
                                           std::pair<const char*, LocalPlannerOptions>{"tol1e-4", loose},
                                           std::pair<const char*, LocalPlannerOptions>{"nopolish", no_polish}}) {
      benchmark::RegisterBenchmark(("BM_MpcRecovery/" + s.c.name + "/" + variant).c_str(), BM_MpcRecovery, &s, options)
          ->Iterations(kRecoverySteps)
          ->Unit(benchmark::kMicrosecond);
    }
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
