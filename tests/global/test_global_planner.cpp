// GlobalPlanner and the stitched trajectory: a scripted dig (inverse kinematics, independent
// of the phase-2 NLP) for joins, derivatives and the local-planner adapter; the shipped
// scenario files planned end to end with both back ends.
#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/io/scenario_json.hpp"
#include "excaplan/local/global_reference.hpp"
#include "support/model_fixtures.hpp"

#include "excaplan/env/height_field.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <string>

using namespace excaplan;

namespace {

// The planner's options without the dig's 2 s wall-clock limit (the transfers have none), so
// that the scenario plans end on iteration budgets and tolerances, the same on a loaded machine.
global::GlobalPlannerOptions untimed_options() {
  global::GlobalPlannerOptions o;
  o.dig.solver.max_time = std::numeric_limits<double>::infinity();
  return o;
}

global::GlobalTask shallow_task() {
  global::GlobalTask t;
  t.terrain = Terrain(Eigen::VectorXd::Constant(1, 0.0), Eigen::VectorXd::Constant(1, -0.4), 4.5, 9.5);
  t.start_q_theta << 1.2, -0.760963554, 2.096140432, -0.134390352;
  return t;
}

// A dig by inverse kinematics: in at x = 9, along z = −0.3, out at x ≈ 6.9, θ from 1.6 to 2.9.
global::DigPlan scripted_dig(const Model& m) {
  global::DigPlan d;
  const int n = 20;
  Eigen::VectorXd x(n + 1), z(n + 1);
  for (int k = 0; k <= n; ++k) {
    const double s = double(k) / n;
    x(k) = 9.0 - 2.1 * s;
    z(k) = -0.3 * std::sin(M_PI * s);
    const Eigen::Vector3d E(x(k), z(k), 1.6 + 1.3 * s);
    const InverseKinematicsResult ik = m.inverse_kinematics(E, 0.0);
    REQUIRE(ik.ok());
    d.L.push_back(ik.q_L.tail<3>());
    d.tip.push_back(E);
  }
  d.status = nlp::Status::solved;
  d.swept_volume = swept_volume(Polynomial{0.0}, x, z, m.geometry().bucket_width);
  d.volume = std::min(d.swept_volume, m.parameters().bucket_capacity.volume_max);
  d.objective = 0.0;
  return d;
}

void check_continuity(const GlobalTrajectory& traj) {
  // Position and velocity continuous at the joins: differences over ±ε shrink like ε.
  for (int p = 1; p <= 2; ++p) {
    const double tj = traj.phase_end(p);
    for (double eps : {1e-4, 1e-6}) {
      const TrajectorySample a = traj.sample(tj - eps), b = traj.sample(tj + eps);
      CHECK(a.phase == p);
      CHECK(b.phase == p + 1);
      CHECK((a.q_L - b.q_L).cwiseAbs().maxCoeff() < 2.0 * eps);
      CHECK((a.qdot_L - b.qdot_L).cwiseAbs().maxCoeff() < 100.0 * eps);
    }
  }
  // q̇_L is the derivative of q_L (and q̈_L of q̇_L) away from the joins.
  const double T = traj.duration();
  for (int j = 1; j < 40; ++j) {
    const double t = T * (j + 0.37) / 41.0, h = 1e-6;
    if (std::abs(t - traj.phase_end(1)) < 1e-3 || std::abs(t - traj.phase_end(2)) < 1e-3) continue;
    const TrajectorySample s = traj.sample(t), sp = traj.sample(t + h), sm = traj.sample(t - h);
    if (sp.phase != sm.phase) continue;
    CHECK(((sp.q_L - sm.q_L) / (2 * h) - s.qdot_L).cwiseAbs().maxCoeff() < 1e-6);
    CHECK(((sp.qdot_L - sm.qdot_L) / (2 * h) - s.qddot_L).cwiseAbs().maxCoeff() < 1e-4);
  }
  // Clamped outside, at rest at both ends.
  CHECK(traj.sample(-1.0).q_L == traj.sample(0.0).q_L);
  CHECK(traj.sample(T + 5.0).q_L == traj.sample(T).q_L);
  CHECK(traj.sample(0.0).qdot_L.cwiseAbs().maxCoeff() < 1e-12);
  CHECK(traj.sample(T).qdot_L.cwiseAbs().maxCoeff() < 1e-12);
}

}  // namespace

TEST_CASE("global: transfers around a scripted dig join continuously", "[global][joins]") {
  const Model& m = test::default_model();
  const global::DigPlan dig = scripted_dig(m);
  for (global::JoinVelocity jv : {global::JoinVelocity::continuous, global::JoinVelocity::zero}) {
    global::GlobalPlannerOptions o;
    o.join_velocity = jv;
    const global::GlobalPlanner planner(m, o);
    const global::GlobalPlan plan = planner.plan_transfers(shallow_task(), dig, nlp::Backend::nlopt);
    INFO(global::to_string(jv) << ": " << plan.message);
    REQUIRE(plan.success());
    REQUIRE(plan.has_trajectory);
    const GlobalTrajectory& traj = plan.trajectory;
    CHECK(traj.duration() == Approx(plan.durations[0] + plan.durations[1] + plan.durations[2]));
    CHECK((traj.sample(0.0).q_L - plan.q_start).cwiseAbs().maxCoeff() < 1e-12);
    CHECK((traj.sample(traj.duration()).q_L - plan.q_dump).cwiseAbs().maxCoeff() < 1e-12);
    CHECK(traj.sample(traj.phase_end(1)).q_L.tail<3>().isApprox(dig.L.front(), 1e-12));
    CHECK(traj.sample(traj.phase_start(3)).q_L.tail<3>().isApprox(dig.L.back(), 1e-12));
    if (jv == global::JoinVelocity::continuous) {
      CHECK(plan.join_velocity_dig_start.norm() > 1e-3);  // really moving through the join
    } else {
      CHECK(plan.join_velocity_dig_start.norm() == 0.0);
    }
    check_continuity(traj);
    // The dig keeps the swing fixed.
    for (int j = 0; j <= 20; ++j)
      CHECK(traj.sample(traj.phase_start(2) + traj.phase_duration(2) * j / 20.0).q_L(0) == Approx(0.0).margin(1e-12));
    // Velocity limits hold along the whole trajectory (phase 2 at the digging speed factor).
    const Limits& lim = m.limits();
    double over = 0.0;
    for (int j = 0; j <= 4000; ++j) {
      const Eigen::Vector4d v = traj.sample(traj.duration() * j / 4000.0).qdot_L;
      over = std::max({over, (v - lim.velocity_max).maxCoeff(), (lim.velocity_min - v).maxCoeff()});
    }
    CHECK(over <= 1e-6);
  }
}

TEST_CASE("global: the trajectory is the local planner's reference", "[global][reference]") {
  const Model& m = test::default_model();
  const global::GlobalPlan plan =
      global::GlobalPlanner(m).plan_transfers(shallow_task(), scripted_dig(m), nlp::Backend::nlopt);
  REQUIRE(plan.has_trajectory);
  const GlobalReference ref(plan.trajectory, 10.0);
  const local::Reference& r = ref;
  CHECK(r.has_acceleration());
  for (double t : {0.0, 1.25, 7.75, 12.0}) {  // 10 + t − 10 == t exactly
    const local::ReferencePoint p = r.evaluate(10.0 + t);
    const TrajectorySample s = plan.trajectory.sample(t);
    CHECK(p.q == s.q_L);
    CHECK(p.qdot == s.qdot_L);
    CHECK(p.qddot == s.qddot_L);
    CHECK(p.state() == s.state());
  }
}

TEST_CASE("global: the transfers keep clear of the task's wider ground beyond the dig region",
          "[global][ground]") {
  // A pass's window of a cut site: the ground is cut to -0.6 m over [6.5, 8.6] and stands
  // intact at 0 beyond it. The dig sees the window only; the approach must see the face too.
  const Model& m = test::default_model();
  const HeightField cut = HeightField::from_points({{6.4, -0.6}, {8.7, -0.6}});
  const HeightField floor = HeightField::from_points({{6.4, -0.9}, {8.7, -0.9}});
  const HeightField real = HeightField::from_points(
      {{3.5, 0.0}, {6.45, 0.0}, {6.5, -0.6}, {8.6, -0.6}, {8.65, 0.0}, {11.5, 0.0}});
  global::GlobalTask task = shallow_task();
  task.terrain = Terrain(cut, floor, 6.5, 8.6);
  task.ground = real;
  const global::GlobalPlanner planner(m, untimed_options());
  const global::GlobalPlan plan = planner.plan(task, nlp::Backend::ipopt);
  INFO(plan.message);
  REQUIRE(plan.success());
  REQUIRE(plan.has_trajectory);
  // Tip and heel over the approach, against the real ground at their radius (the ground is a
  // surface of revolution about the swing axis, TransferGround).
  const auto lowest_over = [&](const global::GlobalPlan& g) {
    double lowest = std::numeric_limits<double>::infinity();
    for (int j = 0; j <= 2000; ++j) {
      const double t = g.trajectory.phase_end(1) * j / 2000.0;
      const ChainPose<double> p = chain_pose(m.geometry(), m.joint_angles(g.trajectory.sample(t).q_L));
      for (const Eigen::Vector2d& point : {p.tip, p.heel}) lowest = std::min(lowest, point(1) - real.value(point(0)));
    }
    return lowest;
  };
  // Without the wider ground the approach sees the window's edge held level beyond it and
  // comes down through the intact soil (0.48 m deep, measured). With it, what is left is the
  // dip between the 16 clearance samples where the curve passes the face's top (7 cm).
  global::GlobalTask blind = task;
  blind.ground.reset();
  const global::GlobalPlan b = planner.plan(blind, nlp::Backend::ipopt);
  REQUIRE(b.success());
  const double seen = lowest_over(plan), unseen = lowest_over(b);
  INFO("lowest clearance over the approach: " << seen << " m with the ground, " << unseen << " m without");
  CHECK(seen >= -0.1);
  CHECK(unseen < -0.3);
}

TEST_CASE("global: bad tasks throw clear errors at set-up", "[global][errors]") {
  const Model& m = test::default_model();
  const global::GlobalPlanner planner(m);
  global::GlobalTask t = shallow_task();
  t.dump_tip << 12.0, 3.0, 2.9;
  CHECK_THROWS_WITH(planner.plan(t, nlp::Backend::ipopt), Catch::Contains("dump pose") && Catch::Contains("unreachable"));
  t = shallow_task();
  t.dump_tip(2) = 3.3;
  CHECK_THROWS_WITH(planner.plan(t, nlp::Backend::ipopt), Catch::Contains("theta > pi"));
  t = shallow_task();
  t.start_q_theta(2) = 3.0;
  CHECK_THROWS_WITH(planner.plan(t, nlp::Backend::ipopt), Catch::Contains("start_q_theta"));
  t = shallow_task();
  t.swing_dig = 4.0;
  CHECK_THROWS_WITH(planner.plan(t, nlp::Backend::ipopt), Catch::Contains("swing_dig"));
  global::GlobalPlannerOptions o;
  o.join_room_duration = 0.0;
  CHECK_THROWS_WITH(global::GlobalPlanner(m, o), Catch::Contains("join_room_duration"));
  // A failed dig is reported, not thrown, and the transfers are not attempted.
  global::DigPlan failed = scripted_dig(m);
  failed.status = nlp::Status::infeasible;
  failed.message = "scripted failure";
  global::GlobalPlan plan;
  REQUIRE_NOTHROW(plan = planner.plan_transfers(shallow_task(), failed, nlp::Backend::ipopt));
  CHECK(plan.status == nlp::Status::infeasible);
  CHECK_THAT(plan.message, Catch::Contains("phase 2") && Catch::Contains("scripted failure"));
  CHECK_FALSE(plan.has_trajectory);
}

namespace {

global::GlobalPlan plan_scenario(const std::string& name, nlp::Backend backend) {
  const io::Scenario sc = io::load_scenario(std::string(EXCAPLAN_SOURCE_DIR) + "/examples/scenarios/" + name + ".json");
  const Model model(sc.machine);
  return global::GlobalPlanner(model, untimed_options()).plan(sc.task, backend);
}

void check_full_plan(const global::GlobalPlan& plan) {
  INFO(plan.message);
  REQUIRE(plan.success());
  REQUIRE(plan.has_trajectory);
  CHECK(plan.volume >= 0.95 * plan.capacity);
  CHECK(plan.carry.success());
  CHECK(plan.approach.success());
  for (double d : plan.durations) CHECK(d > 0.0);
  check_continuity(plan.trajectory);
}

}  // namespace

namespace {

// Exact pump flows (docs/design.md, eq. (10)) written out, as a fraction of their limits.
double flow_ratio(const Limits& lim, const Eigen::Vector4d& v) {
  double worst = 0.0;
  for (int i = 0; i < 2; ++i) {
    double f = 0.0;
    for (int c = 0; c < 4; ++c) f += v(c) > 0.0 ? lim.pump_area_extend(i, c) * v(c) : -lim.pump_area_retract(i, c) * v(c);
    worst = std::max(worst, f / lim.pump_flow_max(i));
  }
  return worst;
}

// The ground of the shipped scenarios: flat at z = 0, and in the dig plane (ψ = 0, faded out
// over 0.1 rad) the dig's tip path after the dig.
double ground(const global::GlobalPlan& plan, bool after_dig, double psi, double x) {
  if (!after_dig) return 0.0;
  const std::vector<Eigen::Vector3d>& tip = plan.dig.tip;
  double z = 0.0;
  for (std::size_t k = 0; k + 1 < tip.size(); ++k)
    if (x < tip[k](0) && x >= tip[k + 1](0))
      z = tip[k](1) + (tip[k + 1](1) - tip[k](1)) * (x - tip[k](0)) / (tip[k + 1](0) - tip[k](0));
  const double u = std::min(1.0, std::abs(psi) / 0.1);
  return z * (1.0 - u * u * (3.0 - 2.0 * u));
}

// Everything the local planner needs from its reference, re-checked every 10 ms on the
// stitched trajectory: strokes, velocities, pump flows, and for phases 1 and 3 the bucket's
// tip and heel above the ground (the margin away from the contact ends).
void check_trackable(const Model& m, const global::GlobalPlan& plan, const global::GlobalPlannerOptions& o) {
  const GlobalTrajectory& traj = plan.trajectory;
  const Limits& lim = m.limits();
  const Eigen::Vector4d lo = lim.q_L_min(), hi = lim.q_L_max();
  double stroke = 0.0, velocity = 0.0, clearance_far = 1e9, clearance_near = 1e9;
  double flow[3] = {0.0, 0.0, 0.0};
  const double T1 = traj.phase_end(1), T2 = traj.phase_end(2), T = traj.duration();
  for (int j = 0; j * 0.01 <= T; ++j) {
    const double t = j * 0.01;
    const TrajectorySample s = traj.sample(t);
    stroke = std::max({stroke, (lo - s.q_L).maxCoeff(), (s.q_L - hi).maxCoeff()});
    velocity = std::max({velocity, (lim.velocity_min - s.qdot_L).maxCoeff(), (s.qdot_L - lim.velocity_max).maxCoeff()});
    flow[s.phase - 1] = std::max(flow[s.phase - 1], flow_ratio(lim, s.qdot_L));
    if (s.phase == 2) continue;
    // s ∈ [0, 1] of the transfer, measured from its contact end (the end of phase 1, the start of phase 3).
    const double from_contact = s.phase == 1 ? (T1 - t) / T1 : (t - T2) / (T - T2);
    const ChainPose<double> pose = chain_pose(m.geometry(), m.joint_angles(s.q_L));
    double& worst = from_contact >= o.carry.clearance_ramp ? clearance_far : clearance_near;
    for (const Eigen::Vector2d& P : {pose.tip, pose.heel})
      worst = std::min(worst, P(1) - ground(plan, s.phase == 3, s.q_L(0), P(0)));
  }
  CHECK(stroke <= 1e-9);
  CHECK(velocity <= 1e-6);
  CHECK(flow[0] <= o.approach.flow_fraction * (1.0 + 1e-6));
  CHECK(flow[1] <= o.timing.flow_factor * (1.0 + 1e-6));
  CHECK(flow[2] <= o.carry.flow_fraction * (1.0 + 1e-6));
  CHECK(clearance_far >= o.carry.clearance_margin - 0.01);  // 16 samples: mm between them
  CHECK(clearance_near >= -0.01);
  check_continuity(traj);
}

}  // namespace

TEST_CASE("global: the stitched plans of the shipped scenarios are trackable", "[global][scenario][trackable]") {
  for (const char* name : {"shallow", "deep"}) {
    for (nlp::Backend backend : {nlp::Backend::ipopt, nlp::Backend::nlopt}) {
      INFO(name << " " << nlp::to_string(backend));
      const io::Scenario sc = io::load_scenario(std::string(EXCAPLAN_SOURCE_DIR) + "/examples/scenarios/" + name + ".json");
      const Model model(sc.machine);
      const global::GlobalPlanner planner(model, untimed_options());
      const global::GlobalPlan plan = planner.plan(sc.task, backend);
      INFO(plan.message);
      REQUIRE(plan.success());
      REQUIRE(plan.has_trajectory);
      check_trackable(model, plan, planner.options());
    }
  }
}

TEST_CASE("global: the shipped scenarios plan end to end with Ipopt", "[global][scenario]") {
  for (const char* name : {"shallow", "deep"}) {
    INFO(name);
    check_full_plan(plan_scenario(name, nlp::Backend::ipopt));
  }
}

TEST_CASE("global: both back ends agree on the volume of the full plan", "[global][scenario]") {
  for (const char* name : {"shallow", "deep"}) {
    INFO(name);
    const global::GlobalPlan a = plan_scenario(name, nlp::Backend::ipopt);
    const global::GlobalPlan b = plan_scenario(name, nlp::Backend::nlopt);
    check_full_plan(b);
    CHECK(b.volume == Approx(a.volume).epsilon(0.02));
  }
}
