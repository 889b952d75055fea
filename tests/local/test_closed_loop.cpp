// A short closed loop (Fig. 2 of the paper): plant with friction, FEE soil and payload at 1 ms,
// driven by a MotionController (momentum observer, FL-PID tracking the local plan, the MPC
// every 20 ms on the measured state and the observer's estimate). It must stay inside the
// constraints and not blow up.
#include <catch2/catch.hpp>

#include <iomanip>

#include "excaplan/control/motion_controller.hpp"
#include "excaplan/sim/plant.hpp"
#include "local/local_fixtures.hpp"

#include <algorithm>
#include <cmath>

using excaplan::local::LocalPlan;
using excaplan::local::LocalPlanner;
using excaplan::solver::Status;
using excaplan::test::default_model;

namespace {

struct LoopResult {
  double worst_plan_violation = 0.0;         // exact, of every local plan
  double worst_stroke_overshoot = 0.0;       // m beyond a stroke limit, plant
  Eigen::Vector2d max_plant_flow = Eigen::Vector2d::Zero();  // f_i / f_max_i of the plant's motion
  double max_plant_power = 0.0;              // u_applied^T qdot_L / p_max
  double max_tracking_error = 0.0;           // |q_L - q_L,r| of the plant
  double final_error = 0.0;
  double max_disturbance_estimate = 0.0;     // |Delta_hat_L|, N
  double tip_rms = 0.0;                      // tip position against the reference's, m
  int plans = 0, unusable = 0, solved = 0;
  bool finite = true;
};

template <class Ref>
LoopResult close_loop(const Ref& move, double duration, const excaplan::PlantOptions& plant_options,
                      bool use_observer) {
  const excaplan::Model& model = default_model();
  const excaplan::Limits& lim = model.limits();
  const Eigen::Vector4d q0 = model.joint_angles(move(0.0).q);
  excaplan::Plant plant(model, plant_options, q0);
  const auto ref = excaplan::local::make_function_reference(move);
  // Observer, MPC every 20 ms and FL-PID at the plant rate, on the measured state.
  excaplan::MotionControllerOptions options;
  options.dt = plant.options().dt;
  options.dt_mpc = 0.02;
  options.local = local_test::deterministic_options(40);
  options.use_observer = use_observer;
  excaplan::MotionController controller(model, options);
  controller.set_reference(ref);
  const excaplan::local::PhysicalConstraints constraints(lim);

  LoopResult r;
  const double dt = plant.options().dt;
  const int steps = static_cast<int>(std::lround(duration / dt));
  excaplan::ControllerInput in;
  in.u_applied.setZero();
  excaplan::ControllerOutput out;
  for (int i = 0; i < steps; ++i) {
    const excaplan::Vector8d meas = plant.measured_state();
    in.t = plant.time();
    in.q_theta = meas.head<4>();
    in.qdot_theta = meas.tail<4>();
    if (i == 0) controller.reset(in);
    controller.update(in, out);
    if (out.replanned) {
      const LocalPlan& p = *out.plan;
      ++r.plans;
      r.unusable += p.usable() ? 0 : 1;
      r.solved += p.status == Status::solved ? 1 : 0;
      r.finite = r.finite && local_test::plan_finite(p);
      r.worst_plan_violation = std::max(r.worst_plan_violation, local_test::recomputed_violation(lim, p));
    }
    // Delta_L = J_L^T Delta, what the MPC saw.
    const Eigen::Vector4d dh_L =
        model.linkage().evaluate_angles(in.q_theta).dtheta_dL().cwiseProduct(out.disturbance_estimate);
    const excaplan::PlantStepResult s = plant.step(out.u);
    in.u_applied = s.u_applied;  // reaches the observer with the next update()
    r.finite = r.finite && s.ok();
    const excaplan::Vector8d after = plant.measured_state();

    // The plant's own motion against eq. (10), and the tracking of the global reference.
    const excaplan::LinkageState<double> la = model.linkage().evaluate_angles(Eigen::Vector4d(after.head<4>()));
    const Eigen::Vector4d qdot_L = la.dL_dtheta.cwiseProduct(after.tail<4>());
    r.max_plant_flow = r.max_plant_flow.cwiseMax(constraints.flows(qdot_L).cwiseQuotient(lim.pump_flow_max));
    r.max_plant_power = std::max(r.max_plant_power, s.u_applied.dot(qdot_L) / lim.power_max);
    const Eigen::Vector3d over = (la.q_L.tail<3>() - lim.cylinder_length_max)
                                     .cwiseMax(lim.cylinder_length_min - la.q_L.tail<3>());
    r.worst_stroke_overshoot = std::max(r.worst_stroke_overshoot, over.maxCoeff());
    const double e = (la.q_L - move(plant.time()).q).cwiseAbs().maxCoeff();
    r.max_tracking_error = std::max(r.max_tracking_error, e);
    r.final_error = e;
    const Eigen::Vector3d tip_ref =
        excaplan::tip_position_base(model.geometry(), model.joint_angles(move(plant.time()).q));
    const Eigen::Vector3d tip = excaplan::tip_position_base(model.geometry(), Eigen::Vector4d(after.head<4>()));
    r.tip_rms += (tip - tip_ref).squaredNorm();
    r.max_disturbance_estimate = std::max(r.max_disturbance_estimate, dh_L.cwiseAbs().maxCoeff());
    r.finite = r.finite && after.allFinite();
    if (!r.finite) break;
  }
  r.tip_rms = std::sqrt(r.tip_rms / std::max(steps, 1));
  return r;
}

}  // namespace

TEST_CASE("Closed loop through a shallow scoop: plant, observer, FL-PID and MPC stay in the limits",
          "[local][closed_loop]") {
  // Start pose of the scenarios (docs/design.md, Scenarios; swing 0), down into the ground at
  // x = 8 m, a 0.35 m deep drag toward the cabin with the bucket curling, and out. Fast enough
  // that pumps and forces bind.
  local_test::WaypointMove move;
  move.waypoints = {local_test::lengths_for_tip(6.0, 2.0, 1.2),   local_test::lengths_for_tip(8.0, 0.1, 1.2),
                    local_test::lengths_for_tip(7.6, -0.35, 1.5), local_test::lengths_for_tip(5.8, -0.35, 2.2),
                    local_test::lengths_for_tip(5.5, 1.5, 2.9)};
  move.durations = {1.2, 0.6, 1.4, 1.2};
  move.t_start = 0.1;
  const double duration = move.end_time() + 0.6;

  SECTION("with the momentum observer") {
    const LoopResult r = close_loop(move, duration, excaplan::PlantOptions{}, true);
    INFO("plans " << r.plans << ", solved " << r.solved << ", worst plan violation " << r.worst_plan_violation
                  << std::setprecision(10) << ", plant flow " << r.max_plant_flow.transpose() << ", plant power " << r.max_plant_power
                  << ", stroke overshoot " << r.worst_stroke_overshoot << ", tracking " << r.max_tracking_error
                  << ", final " << r.final_error << ", |Delta_hat_L| " << r.max_disturbance_estimate);
    REQUIRE(r.finite);
    CHECK(r.unusable == 0);
    CHECK(r.worst_plan_violation <= 1e-6);  // measured 0 (was 1e-3)
    CHECK(r.worst_stroke_overshoot <= 1e-3);
    // The plant's pumps limit its flows (pump-limited plant, the default) and the FL-PID keeps
    // its command within them: measured flow 1.0 / 1.0 of the limits (both pumps at their
    // limit, as the fast move asks), power 0.57; final error 1.3e-3. Bounds: the limits to a
    // small tolerance (were 1.15x), the final error at 1.5x measured (was 0.02).
    CHECK(r.max_plant_flow.maxCoeff() <= 1.0 + 1e-6);
    CHECK(r.max_plant_flow.minCoeff() >= 0.95);  // the pumps were worked: the bound is not vacuous
    CHECK(r.max_plant_power <= 1.0 + 1e-6);
    CHECK(r.max_disturbance_estimate > 1e4);  // the soil and friction did push back
    CHECK(r.final_error < 2e-3);
  }
  SECTION("without an observer the loop is still stable (and the plans still feasible)") {
    // Unmodelled soil, friction and payload then go uncompensated: the bucket lags and may not
    // reach the end pose, but nothing blows up and every plan respects eq. (10).
    const LoopResult r = close_loop(move, duration, excaplan::PlantOptions{}, false);
    INFO("worst plan violation " << r.worst_plan_violation << ", tracking " << r.max_tracking_error << ", final "
                                 << r.final_error);
    REQUIRE(r.finite);
    CHECK(r.unusable == 0);
    CHECK(r.worst_plan_violation <= 1e-6);  // measured 0 (was 1e-3)
    CHECK(r.worst_stroke_overshoot <= 1e-3);
  }
}

TEST_CASE("Closed loop with a simple plant: u = FL(x, v_0) on the nominal dynamics plus a load",
          "[local][closed_loop]") {
  // The loop the MPC was designed for, without controller or observer: the plant integrates
  // M_L qddot + h_L = u + Delta_L with Delta_L a constant load; the MPC knows Delta_L exactly,
  // so the plant realises v_0 and follows the plan.
  const excaplan::Model& model = default_model();
  const excaplan::CylinderDynamics& dyn = model.cylinder_dynamics();
  // 0.2 m of boom and 0.3 m of arm in 1 s: 2.2 s of pump 2 at its limit.
  const local_test::QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.05, 3.0, 3.3, 2.3), 1.0, 0.1};
  const auto ref = excaplan::local::make_function_reference(move);
  LocalPlanner planner(model, ref, local_test::deterministic_options(40));
  const Eigen::Vector4d load(-2e4, -1e5, -2e5, -5e4);
  local_test::Vector8d x = local_test::at_rest(move.qa);
  const double dt = 1e-3;
  double worst = 0.0, overshoot = 0.0;
  Eigen::Vector4d u = Eigen::Vector4d::Zero();
  for (int i = 0; i < 3500; ++i) {
    const double t = i * dt;
    if (i % 20 == 0) {
      const LocalPlan& p = planner.plan(t, x, load);
      REQUIRE(local_test::plan_finite(p));
      worst = std::max(worst, local_test::recomputed_violation(model.limits(), p));
      u = p.u.front();  // FL(x_0, v_0), held for 20 ms
    }
    const auto f = [&](const local_test::Vector8d& s) {
      local_test::Vector8d d;
      d << s.tail<4>(), dyn.forward_dynamics(Eigen::Vector4d(s.head<4>()), Eigen::Vector4d(s.tail<4>()),
                                             Eigen::Vector4d(u + load));
      return d;
    };
    const local_test::Vector8d k1 = f(x), k2 = f(x + 0.5 * dt * k1), k3 = f(x + 0.5 * dt * k2), k4 = f(x + dt * k3);
    x += (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4);
    REQUIRE(x.allFinite());
    const Eigen::Vector3d L = x.segment<3>(1);
    overshoot = std::max(overshoot, (L - model.limits().cylinder_length_max)
                                        .cwiseMax(model.limits().cylinder_length_min - L)
                                        .maxCoeff());
  }
  INFO("worst plan violation " << worst << ", stroke overshoot " << overshoot);
  CHECK(worst <= 1e-3);
  CHECK(overshoot <= 1e-3);
  CHECK((x.head<4>() - move.qb).cwiseAbs().maxCoeff() < 0.01);
}

namespace {

/// Cosine blend in q_L between two reachable tip poses over T seconds (at rest at both ends).
struct CosineMove {
  Eigen::Vector4d qa, qb;
  double T = 4.0;

  excaplan::local::ReferencePoint operator()(double t) const noexcept {
    excaplan::local::ReferencePoint r;
    const double s = std::clamp(t / T, 0.0, 1.0), w = M_PI / T;
    const bool moving = t > 0.0 && t < T;
    const Eigen::Vector4d d = qb - qa;
    r.q = qa + 0.5 * (1.0 - std::cos(M_PI * s)) * d;
    r.qdot = moving ? Eigen::Vector4d(0.5 * w * std::sin(M_PI * s) * d) : Eigen::Vector4d::Zero();
    r.qddot = moving ? Eigen::Vector4d(0.5 * w * w * std::cos(M_PI * s) * d) : Eigen::Vector4d::Zero();
    return r;
  }
};

}  // namespace

TEST_CASE("MPC in the loop tracks a cosine blend between two tip poses through a soil-like load",
          "[local][closed_loop]") {
  // 4 s between two reachable poses, a resistance against the tip velocity
  // rising to 30 kN plus 10 kN pulling down (not the plant's FEE model), friction on.
  const excaplan::Model& m = default_model();
  const CosineMove move{local_test::lengths_for_tip(7.0, 1.2, 1.4), local_test::lengths_for_tip(8.0, 0.5, 1.8, 0.1),
                        4.0};
  excaplan::PlantOptions o;
  o.soil = false;
  o.payload = false;
  o.external.callback = [&m](double t, const Eigen::Vector4d& q, const Eigen::Vector4d& qd) {
    const excaplan::Matrix34<double> J = excaplan::tip_jacobian(m.geometry(), q);
    const Eigen::Vector2d v = J.topRows<2>() * qd;
    const double P = 3e4 * std::min(t / 0.5, 1.0);
    const Eigen::Vector2d F = -P * v / std::sqrt(v.squaredNorm() + 0.01) + Eigen::Vector2d(0.0, -1e4);
    return Eigen::Vector4d(J.topRows<2>().transpose() * F);
  };
  // The reference is within the machine's pump flows (the tracking error is then the loop's).
  const excaplan::local::PhysicalConstraints pc(m.limits());
  double demand = 0.0;
  for (double t = 0.0; t <= move.T; t += 0.01)
    demand = std::max(demand, pc.flows(move(t).qdot).cwiseQuotient(m.limits().pump_flow_max).maxCoeff());
  INFO("reference's peak pump flow " << demand << " of the limit");
  REQUIRE(demand < 0.9);
  const LoopResult r = close_loop(move, move.T + 1.5, o, true);
  INFO("tip RMS " << r.tip_rms << ", max q_L error " << r.max_tracking_error << ", solved " << r.solved << "/" << r.plans << ", worst plan violation " << r.worst_plan_violation << ", final " << r.final_error);
  REQUIRE(r.finite);
  CHECK(r.unusable == 0);
  CHECK(r.tip_rms <= 0.02);
  CHECK(r.worst_plan_violation <= 1e-6);  // measured 0 (was 1e-3)
  CHECK(r.final_error < 2e-3);  // measured 1.36e-3 (was 5e-3); tip RMS measured 1.69 cm
  CHECK(r.max_disturbance_estimate > 1e3);  // the load was felt
}
