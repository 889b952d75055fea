// MotionController: the controller side of ClosedLoop behind one update() per plant step.
// (a) driving the plant through it gives ClosedLoop's numbers (identical arithmetic);
// (b) update() allocates nothing; (c) non-finite input holds, never throws; (d) bad options throw.
//
// The counting allocator itself lives in test_control_no_alloc.cpp (one TU per executable):
// this TU uses its scopes only, and checks that the counter is live.
#define EXCAPLAN_ALLOCATION_COUNTER_NO_REPLACEMENT
#include "support/allocation_counter.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/control/motion_controller.hpp>
#include <excaplan/sim/closed_loop.hpp>
#include <excaplan/sim/plant.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

/// Cosine blends in q_L through tip poses [x, z, theta] at given swings, at rest at every
/// waypoint and after the last.
struct CylinderBlend {
  std::vector<Eigen::Vector4d> q_L;
  std::vector<double> durations;

  double end_time() const {
    double t = 0.0;
    for (double d : durations) t += d;
    return t;
  }

  local::ReferencePoint operator()(double t) const noexcept {
    local::ReferencePoint r;
    r.q = q_L.back();
    double t0 = 0.0;
    if (!(t > 0.0)) {
      r.q = q_L.front();
      return r;
    }
    for (std::size_t i = 0; i < durations.size(); ++i) {
      const double T = durations[i];
      if (t < t0 + T) {
        const double s = (t - t0) / T, w = M_PI / T;
        const Eigen::Vector4d d = q_L[i + 1] - q_L[i];
        r.q = q_L[i] + 0.5 * (1.0 - std::cos(M_PI * s)) * d;
        r.qdot = 0.5 * w * std::sin(M_PI * s) * d;
        r.qddot = 0.5 * w * w * std::cos(M_PI * s) * d;
        return r;
      }
      t0 += T;
    }
    return r;
  }
};

Eigen::Vector4d lengths_at(const Model& m, double x, double z, double theta, double swing) {
  const auto ik = m.inverse_kinematics(Eigen::Vector3d(x, z, theta), swing);
  REQUIRE(ik.ok());
  return ik.q_L;
}

/// Swing out and lift, in the air (no soil, no payload), within the pump flows.
CylinderBlend air_move(const Model& m) {
  return {{lengths_at(m, 6.0, 2.0, 1.2, 0.0), lengths_at(m, 7.5, 1.0, 1.6, 0.3), lengths_at(m, 6.5, 2.5, 2.2, 0.6)},
          {4.0, 4.0}};
}

/// A shallow scoop through the plant's flat ground (soil force and payload on), fast enough
/// that pumps and forces bind (tests/local/test_closed_loop.cpp's): the plans lag the
/// reference by design, so only the equality of the two runs is checked.
CylinderBlend scoop_move(const Model& m) {
  return {{lengths_at(m, 6.0, 2.0, 1.2, 0.0), lengths_at(m, 8.0, 0.1, 1.2, 0.0), lengths_at(m, 7.6, -0.35, 1.5, 0.0),
           lengths_at(m, 5.8, -0.35, 2.2, 0.0), lengths_at(m, 5.5, 1.5, 2.9, 0.0)},
          {1.2, 0.6, 1.4, 1.2}};
}

/// ClosedLoop's settings without a wall-clock budget, so that two runs are the same run.
ClosedLoopOptions loop_options() {
  ClosedLoopOptions o;
  o.local.max_time = 0.0;
  return o;
}

ControllerInput input(double t, const Vector8d& x, const Eigen::Vector4d& u_applied) {
  ControllerInput in;
  in.t = t;
  in.q_theta = x.head<4>();
  in.qdot_theta = x.tail<4>();
  in.u_applied = u_applied;
  return in;
}

/// What driving the plant by hand through a MotionController measured, the way ClosedLoop
/// measures it.
struct DriveResult {
  double tip_rms = 0.0;
  double observer_rel_rms = 0.0;
  int mpc_calls = 0, not_ok = 0;
  bool payload_free = true;
  Vector8d final_state = Vector8d::Zero();
  Eigen::Vector4d final_estimate = Eigen::Vector4d::Zero();
};

DriveResult drive(const Model& m, const local::Reference& ref, const Eigen::Vector4d& q0, double duration,
                  const ClosedLoopOptions& lo) {
  Plant plant(m, PlantOptions{}, q0);
  MotionController mc(m, ClosedLoop::controller_options(lo));
  mc.set_reference(ref);
  const double dt = lo.dt_plant, t_start = plant.time(), t_end = t_start + duration;
  double t = t_start;
  mc.reset(input(t, plant.measured_state(), Eigen::Vector4d::Zero()));
  Eigen::Vector4d u_applied = Eigen::Vector4d::Zero();
  ControllerOutput out;
  DriveResult r;
  double tip_sum = 0.0, err_sum = 0.0, d_sum = 0.0;
  long samples = 0;
  while (t < t_end - 0.5 * dt) {
    const ControllerStatus s = mc.update(input(t, plant.measured_state(), u_applied), out);
    if (s != ControllerStatus::ok) ++r.not_ok;
    if (out.replanned) ++r.mpc_calls;
    const Vector8d x_true = plant.state();
    const PlantStepResult step = plant.step(out.u, dt);
    u_applied = step.actuator_force();  // as ClosedLoop feeds the observer
    const DisturbanceLog& truth = plant.true_disturbance();
    r.payload_free = r.payload_free && truth.payload_mass <= 0.0;
    const Eigen::Vector3d tip_global = tip_position_base(m.geometry(), m.joint_angles(ref.evaluate(t).q));
    const Eigen::Vector3d tip = tip_position_base(m.geometry(), Eigen::Vector4d(x_true.head<4>()));
    tip_sum += (tip - tip_global).squaredNorm();
    ++samples;
    if (t - t_start >= lo.observer_warmup) {
      err_sum += (out.disturbance_estimate - truth.total).squaredNorm();
      d_sum += truth.total.squaredNorm();
    }
    t += dt;
  }
  r.tip_rms = std::sqrt(tip_sum / double(samples));
  r.observer_rel_rms = d_sum > 0.0 ? std::sqrt(err_sum / d_sum) : 0.0;
  r.final_state = plant.state();
  r.final_estimate = out.disturbance_estimate;
  return r;
}

bool finite(const ControllerOutput& o) {
  return o.u.allFinite() && o.disturbance_estimate.allFinite() && o.reference.q.allFinite() &&
         o.reference.qdot.allFinite() && o.reference.qddot.allFinite() && o.x_L.allFinite() &&
         std::isfinite(o.mpc_solve_time);
}

std::vector<double>* volatile g_sink = nullptr;  // keeps the compiler from eliding the allocation

}  // namespace

TEST_CASE("MotionController driving the plant reproduces ClosedLoop exactly", "[motion_controller]") {
  const Model& m = default_model();
  const ClosedLoopOptions lo = loop_options();

  SECTION("in the air: tip RMS, observer error, MPC calls, final state") {
    const CylinderBlend move = air_move(m);
    const auto ref = local::make_function_reference(move);
    const Eigen::Vector4d q0 = m.joint_angles(move(0.0).q);
    const double duration = move.end_time() + 0.5;

    Plant plant(m, PlantOptions{}, q0);
    ClosedLoop loop(m, plant, ref, lo);
    ClosedLoopStats stats;
    loop.run(plant.time() + duration, stats);
    const DriveResult r = drive(m, ref, q0, duration, lo);

    INFO("ClosedLoop tip RMS " << stats.tip_rms_error() << " m, observer " << stats.observer_rel_rms_error()
                               << ", MPC calls " << stats.mpc_calls << "; MotionController tip RMS " << r.tip_rms
                               << " m, observer " << r.observer_rel_rms << ", MPC calls " << r.mpc_calls);
    REQUIRE(r.payload_free);  // so that the true disturbance w.r.t. the nominal model is truth.total
    CHECK(std::abs(r.tip_rms - stats.tip_rms_error()) <= 1e-12);
    CHECK(std::abs(r.observer_rel_rms - stats.observer_rel_rms_error()) <= 1e-12);
    CHECK(r.mpc_calls == stats.mpc_calls);
    CHECK(r.mpc_calls == 425);
    CHECK((r.final_state - plant.state()).cwiseAbs().maxCoeff() <= 1e-12);
    CHECK(r.not_ok == 0);
    CHECK(stats.mpc_unusable == 0);
    CHECK(r.tip_rms < 0.005);
    CHECK(r.observer_rel_rms < 0.5);
  }
  SECTION("through the soil: tip RMS, MPC calls, final state") {
    const CylinderBlend move = scoop_move(m);
    const auto ref = local::make_function_reference(move);
    const Eigen::Vector4d q0 = m.joint_angles(move(0.0).q);
    const double duration = move.end_time() + 0.6;

    Plant plant(m, PlantOptions{}, q0);
    ClosedLoop loop(m, plant, ref, lo);
    ClosedLoopStats stats;
    loop.run(plant.time() + duration, stats);
    const DriveResult r = drive(m, ref, q0, duration, lo);

    INFO("ClosedLoop tip RMS " << stats.tip_rms_error() << " m, MPC calls " << stats.mpc_calls
                               << "; MotionController tip RMS " << r.tip_rms << " m, MPC calls " << r.mpc_calls);
    CHECK_FALSE(r.payload_free);  // the bucket did gather soil
    CHECK(std::abs(r.tip_rms - stats.tip_rms_error()) <= 1e-12);
    CHECK(r.mpc_calls == stats.mpc_calls);
    CHECK((r.final_state - plant.state()).cwiseAbs().maxCoeff() <= 1e-12);
    CHECK(stats.plant_failures == 0);
  }
}

TEST_CASE("MotionController::update does not allocate", "[motion_controller][malloc]") {
  // The counting allocator must be in this executable (test_control_no_alloc.cpp).
  long live = 0;
  {
    test::AllocationScope scope;
    g_sink = new std::vector<double>(10, 1.0);
    live = scope.allocations();
  }
  delete g_sink;
  REQUIRE(live >= 1);

  const Model& m = default_model();
  const CylinderBlend move = scoop_move(m);
  const auto ref = local::make_function_reference(move);
  Plant plant(m, PlantOptions{}, m.joint_angles(move(0.0).q));
  // Iteration budgets only, so that the same updates take the same paths on any machine; the
  // MPC's wall-clock stop runs below, on a budget that every solve exceeds.
  MotionControllerOptions options;
  options.local.max_time = 0.0;
  MotionController mc(m, options);
  MotionControllerOptions timed_options = options;
  timed_options.local.max_time = 1e-9;
  timed_options.local.cold_start_max_time = 1e-9;
  MotionController timed(m, timed_options);
  timed.set_reference(ref);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double dt = mc.options().dt;
  ControllerOutput out;
  long allocations = 0;
  int replans = 0, invalid = 0, holding = 0;
  const auto counted = [&](const ControllerInput& in) {
    test::AllocationScope scope;
    const ControllerStatus s = mc.update(in, out);
    scope.stop();
    allocations += scope.allocations();
    replans += out.replanned ? 1 : 0;
    invalid += s == ControllerStatus::invalid_input ? 1 : 0;
    holding += s == ControllerStatus::holding ? 1 : 0;
    return s;
  };
  // Before any reference and any reset: the first call starts, the MPC cannot plan, holding.
  ControllerInput bad = input(0.0, plant.measured_state(), Eigen::Vector4d::Zero());
  bad.q_theta(1) = nan;
  counted(bad);
  counted(input(0.0, plant.measured_state(), Eigen::Vector4d::Zero()));
  mc.set_reference(ref);
  mc.reset(input(plant.time(), plant.measured_state(), Eigen::Vector4d::Zero()));
  Eigen::Vector4d u_applied = Eigen::Vector4d::Zero();
  double t = plant.time();
  for (int k = 0; k < 2500; ++k) {
    ControllerInput in = input(t, plant.measured_state(), u_applied);
    if (k % 500 == 250) in.qdot_theta(2) = nan;                                    // a bad sample
    if (k % 500 == 251) in.u_applied(0) = std::numeric_limits<double>::infinity();  // a bad input
    counted(in);
    u_applied = plant.step(out.u, dt).actuator_force();
    t += dt;
  }
  // The clock path: a cold start, then warm ones, each stopped by the 1 ns budget.
  timed.reset(input(plant.time(), plant.measured_state(), u_applied));
  long timed_allocations = 0;
  int timed_stops = 0;
  for (int k = 0; k < 200; ++k) {
    const ControllerInput in = input(t, plant.measured_state(), u_applied);
    test::AllocationScope scope;
    (void)timed.update(in, out);
    scope.stop();
    timed_allocations += scope.allocations();
    if (out.replanned && out.plan != nullptr && out.plan->status == solver::Status::max_time) ++timed_stops;
    u_applied = plant.step(out.u, dt).actuator_force();
    t += dt;
  }
  INFO("replans " << replans << ", invalid " << invalid << ", holding " << holding << ", allocations on the clock path "
                  << timed_allocations << " in " << timed_stops << " solves stopped by the clock");
  CHECK(timed_stops >= 5);  // the clock path did run (10 MPC calls)
  CHECK(timed_allocations == 0);
  CHECK(allocations == 0);
  CHECK(replans >= 120);
  CHECK(invalid == 11);
  CHECK(holding >= 1);
  CHECK(finite(out));
}

TEST_CASE("MotionController: non-finite input holds and reports, never throws", "[motion_controller]") {
  const Model& m = default_model();
  const CylinderBlend move = air_move(m);
  const auto ref = local::make_function_reference(move);
  Plant plant(m, PlantOptions{}, m.joint_angles(move(0.0).q));
  MotionControllerOptions o;
  o.local.max_time = 0.0;
  MotionController mc(m, o);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  ControllerOutput out;
  const ControllerInput good = input(0.0, plant.measured_state(), Eigen::Vector4d::Zero());

  // Nothing valid seen yet: a zero command, finite.
  ControllerInput bad = good;
  bad.q_theta.setConstant(nan);
  ControllerStatus s = ControllerStatus::ok;
  REQUIRE_NOTHROW(s = mc.update(bad, out));
  CHECK(s == ControllerStatus::invalid_input);
  CHECK(finite(out));
  CHECK(out.u.isZero());
  CHECK(out.plan == nullptr);
  CHECK_THROWS_AS(mc.reset(bad), excaplan::invalid_argument);

  // No reference: the MPC cannot plan and the controller holds the measured pose.
  s = mc.update(good, out);
  CHECK(s == ControllerStatus::holding);
  CHECK(out.replanned);
  REQUIRE(out.plan != nullptr);
  CHECK_FALSE(out.plan->usable());
  CHECK(out.reference.q == good.q_theta);
  CHECK(finite(out));

  mc.set_reference(ref);
  mc.reset(good);
  Eigen::Vector4d u_applied = Eigen::Vector4d::Zero();
  double t = 0.0;
  for (int k = 0; k < 300; ++k) {
    s = mc.update(input(t, plant.measured_state(), u_applied), out);
    REQUIRE(s == ControllerStatus::ok);
    u_applied = plant.step(out.u).actuator_force();
    t += o.dt;
  }
  const Eigen::Vector4d dh = mc.observer().estimate();

  const auto expect_hold = [&](ControllerInput in, const char* what) {
    INFO(what);
    ControllerStatus st = ControllerStatus::ok;
    REQUIRE_NOTHROW(st = mc.update(in, out));
    CHECK(st == ControllerStatus::invalid_input);
    CHECK(finite(out));
    CHECK_FALSE(out.replanned);
    CHECK(out.reference.qdot.isZero());
    CHECK(mc.observer().estimate() == dh);  // the observer was not touched
  };
  ControllerInput in = input(t, plant.measured_state(), u_applied);
  in.q_theta(2) = nan;
  expect_hold(in, "NaN angle");
  // The hold command is the static holding force at the last valid pose: J^T u = G - Delta_hat.
  const Eigen::Vector4d q_valid = out.reference.q;
  const Eigen::Vector4d J = m.linkage().evaluate_angles(q_valid).dL_dtheta;
  const Eigen::Vector4d G = m.joint_dynamics().gravity(q_valid);
  CHECK((J.cwiseProduct(out.u) - (G - dh)).cwiseAbs().maxCoeff() <= 1e-6 * G.cwiseAbs().maxCoeff());
  in = input(t, plant.measured_state(), u_applied);
  in.qdot_theta(0) = std::numeric_limits<double>::infinity();
  expect_hold(in, "infinite rate");
  in = input(nan, plant.measured_state(), u_applied);
  expect_hold(in, "NaN time");
  in = input(t, plant.measured_state(), u_applied);
  in.u_applied(1) = nan;
  expect_hold(in, "NaN applied input (the observer needs it)");
  in = input(t, plant.measured_state(), u_applied);
  in.payload_mass = -1.0;
  expect_hold(in, "negative payload");
  in.payload_mass = nan;
  expect_hold(in, "NaN payload");
  CHECK_THROWS_AS(mc.reset(in), excaplan::invalid_argument);

  // A valid sample again: back to tracking, the observer advanced over the gap.
  t += 4 * o.dt;
  s = mc.update(input(t, plant.measured_state(), u_applied), out);
  CHECK(s == ControllerStatus::ok);
  CHECK(finite(out));
  CHECK(mc.observer().status() == ObserverStatus::ok);
}

TEST_CASE("MotionController given the payload models it: the observer no longer sees it", "[motion_controller]") {
  // A full bucket swung and lifted in the air, on a plant with nothing but the payload (no
  // friction, soil or pump limits). Told the payload, the controller's model is the plant's, so
  // the observer's estimate stays near zero; told nothing (the paper's nominal model), the
  // observer must carry the payload's weight, which at rest is G(q, 0) − G(q, m), computed here
  // from the joint dynamics directly.
  const Model& m = default_model();
  // A carry: the bucket curled full (theta_full) while it swings and lifts.
  const CylinderBlend move{{lengths_at(m, 5.5, 1.5, 2.9, 0.0), lengths_at(m, 6.5, 2.5, 2.9, 0.5),
                            lengths_at(m, 6.0, 3.0, 2.9, 1.0)},
                           {3.0, 3.0}};
  const auto ref = local::make_function_reference(move);
  PlantOptions po;
  po.friction = po.soil = po.terrain_cut = po.pump_limits = false;
  const double volume = 1.2;  // m^3, about a full bucket
  MotionControllerOptions o;
  o.local.max_time = 0.0;
  struct Run {
    double tip_rms = 0.0, max_estimate_after_warmup = 0.0;
    Eigen::Vector4d final_estimate = Eigen::Vector4d::Zero();
    Eigen::Vector4d final_q = Eigen::Vector4d::Zero();
    double payload = 0.0;
    int not_ok = 0;
  };
  const auto run = [&](bool told) {
    Plant plant(m, po, m.joint_angles(move(0.0).q));
    plant.set_payload_volume(volume);
    MotionController mc(m, o);
    mc.set_reference(ref);
    Run r;
    r.payload = plant.payload_mass();
    ControllerInput in = input(plant.time(), plant.measured_state(), Eigen::Vector4d::Zero());
    in.payload_mass = told ? r.payload : 0.0;
    mc.reset(in);
    ControllerOutput out;
    double tip_sum = 0.0;
    long samples = 0;
    const double t_end = plant.time() + move.end_time() + 1.5;
    while (plant.time() < t_end) {
      in.t = plant.time();
      in.q_theta = plant.measured_state().head<4>();
      in.qdot_theta = plant.measured_state().tail<4>();
      if (mc.update(in, out) != ControllerStatus::ok) ++r.not_ok;
      if (in.t >= 0.5) r.max_estimate_after_warmup = std::max(r.max_estimate_after_warmup, out.disturbance_estimate.norm());
      const Eigen::Vector3d tip_ref = tip_position_base(m.geometry(), m.joint_angles(ref.evaluate(in.t).q));
      tip_sum += (tip_position_base(m.geometry(), in.q_theta) - tip_ref).squaredNorm();
      ++samples;
      in.u_applied = plant.step(out.u).actuator_force();
    }
    r.tip_rms = std::sqrt(tip_sum / double(samples));
    r.final_estimate = out.disturbance_estimate;
    r.final_q = plant.state().head<4>();
    return r;
  };
  const Run told = run(true), nominal = run(false);
  REQUIRE(told.payload > 1000.0);
  const Eigen::Vector4d weight =
      m.joint_dynamics().gravity(nominal.final_q, 0.0) - m.joint_dynamics().gravity(nominal.final_q, nominal.payload);
  INFO("payload " << told.payload << " kg; told: tip RMS " << told.tip_rms << " m, largest |Delta_hat| "
                  << told.max_estimate_after_warmup << "; nominal: tip RMS " << nominal.tip_rms << " m, final Delta_hat "
                  << nominal.final_estimate.transpose() << " against the weight " << weight.transpose());
  CHECK(told.not_ok == 0);
  CHECK(nominal.not_ok == 0);
  // Nominal: at rest the estimate is the payload's weight to 2 %.
  CHECK((nominal.final_estimate - weight).norm() <= 0.02 * weight.norm());
  // Told: the plant is the model, and what is left for the observer is round-off and the
  // integration error (measured 2e-8 of that weight).
  CHECK(told.max_estimate_after_warmup <= 1e-5 * weight.norm());
  // With the payload's inertia in the model, the tip follows closer (measured 0.4 against 5.2 mm).
  CHECK(told.tip_rms <= 0.25 * nominal.tip_rms);
}

TEST_CASE("MotionController: options are validated at construction", "[motion_controller]") {
  const Model& m = default_model();
  const auto throws = [&](const MotionControllerOptions& o) {
    CHECK_THROWS_AS(MotionController(m, o), excaplan::invalid_argument);
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  MotionControllerOptions o;
  o.dt = 0.0;
  throws(o);
  o.dt = -1e-3;
  throws(o);
  o.dt = nan;
  throws(o);
  o.dt = std::numeric_limits<double>::infinity();
  throws(o);
  o = MotionControllerOptions{};
  o.dt_mpc = 0.5e-3;  // shorter than dt
  throws(o);
  o.dt_mpc = 0.0205;  // not a whole multiple of dt
  throws(o);
  o.dt_mpc = nan;
  throws(o);
  o = MotionControllerOptions{};
  o.local.horizon = 0;
  throws(o);
  o = MotionControllerOptions{};
  o.observer.gain(1) = -1.0;
  throws(o);
  o = MotionControllerOptions{};
  o.controller.kp(0) = nan;
  throws(o);

  o = MotionControllerOptions{};
  CHECK(MotionController(m, o).mpc_every() == 20);
  o.dt = 2e-3;
  o.dt_mpc = 0.03;
  CHECK(MotionController(m, o).mpc_every() == 15);
  o.dt_mpc = o.dt;
  CHECK(MotionController(m, o).mpc_every() == 1);
  CHECK(std::string(to_string(ControllerStatus::replanned_unusable)) == "replanned_unusable");
  CHECK(std::string(to_string(ControllerStatus::invalid_input)) == "invalid_input");
}
