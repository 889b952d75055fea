#include "sim/loop_fixture.hpp"
#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/control/feedback_linearizing_pid.hpp>
#include <excaplan/control/reference_interpolator.hpp>

#include <catch2/catch.hpp>

#include <Eigen/LU>

#include <limits>
#include <random>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

/// Cosine blend over 4 s between the scenario start pose (docs/design.md, Scenarios; swing 0) and a
/// pose swung 0.4 rad with the tip further out and lower, then 0.5 s of rest.
test::CosineWaypoints blend(const Model& m) {
  test::CosineWaypoints ref;
  ref.poses = {test::pose_at(m, 6.0, 2.0, 1.2, 0.0), test::pose_at(m, 8.0, 0.5, 1.9, 0.4)};
  ref.segment_time = 4.0;
  return ref;
}

/// A soil-like load at the tip (not the plant's FEE model): a resistance rising to 30 kN in
/// 0.5 s against the tip velocity (smoothed at 0.1 m/s) plus 10 kN pulling down.
PlantOptions soil_like_load(const Model& m) {
  PlantOptions o;
  o.soil = false;
  o.payload = false;
  o.pump_limits = false;  // the test reference asks for more than the pumps deliver
  o.external.callback = [&m](double t, const Eigen::Vector4d& q, const Eigen::Vector4d& qd) {
    const Matrix34<double> J = tip_jacobian(m.geometry(), q);
    const Eigen::Vector2d v = J.topRows<2>() * qd;
    const double P = 3e4 * std::min(t / 0.5, 1.0);
    const Eigen::Vector2d F = -P * v / std::sqrt(v.squaredNorm() + 0.01) + Eigen::Vector2d(0.0, -1e4);
    return Eigen::Vector4d(J.topRows<2>().transpose() * F);
  };
  return o;
}

/// The controller of a plant without pump limits (the plants here have none): it must not cut
/// its commands at pump flows that the plant does not have.
FeedbackLinearizingPidOptions without_pumps() {
  FeedbackLinearizingPidOptions o;
  o.limit_flow = false;
  return o;
}

/// A reference standing still at q.
JointReference at_rest(const Eigen::Vector4d& q) {
  JointReference r;
  r.q = q;
  return r;
}

}  // namespace

TEST_CASE("FL-PID with the observer tracks through friction and a soil-like load", "[controller]") {
  const Model& m = default_model();
  const test::CosineWaypoints ref = blend(m);
  const PlantOptions o = soil_like_load(m);

  Plant with_plant(m, o, ref.poses.front());
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m, without_pumps());
  const test::LoopResult with = test::run_closed_loop(with_plant, observer, pid, ref, ref.duration() + 0.5, true);

  Plant without_plant(m, o, ref.poses.front());
  MomentumObserver unused(m);
  FeedbackLinearizingPid pid2(m, without_pumps());
  const test::LoopResult without = test::run_closed_loop(without_plant, unused, pid2, ref, ref.duration() + 0.5, false);

  REQUIRE(with.failed_steps == 0);
  REQUIRE(without.failed_steps == 0);
  CHECK(with.tip_rms <= 0.02);                  // measured ≈ 3.2 mm (max 9 mm)
  CHECK(with.saturated_steps == 0);
  CHECK(without.tip_rms > 3.0 * with.tip_rms);  // measured ≈ 18.5 cm: the observer matters
  CHECK(without.tip_max > with.tip_max);
}

TEST_CASE("with an exact model and no disturbance the linearized loop stays on the reference", "[controller]") {
  const Model& m = default_model();
  const test::CosineWaypoints ref = blend(m);
  PlantOptions o = PlantOptions::passive();
  o.end_stop.damping_ratio = 0.7;
  Plant plant(m, o, ref.poses.front());
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m, without_pumps());
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, ref.duration(), true);
  REQUIRE(r.failed_steps == 0);
  CHECK(r.joint_max < 1e-4);  // only the zero-order hold of u over 1 ms remains (measured ≈ 1e-5 rad)
  CHECK(r.tip_rms < 1e-4);
}

TEST_CASE("the control law is u = J^-T (h - Delta_hat + M u_PID)", "[controller]") {
  const Model& m = default_model();
  FeedbackLinearizingPid::Options o;
  o.ki.setZero();
  o.saturate = false;
  o.limit_flow = false;  // the law itself (random speeds over-demand the pumps; see the pump test)
  o.kp = Eigen::Vector4d(100, 200, 300, 400);
  o.kd = Eigen::Vector4d(10, 20, 30, 40);
  FeedbackLinearizingPid pid(m, o);
  std::mt19937 rng(5);
  for (const Eigen::Vector4d& q : test::random_joint_angles(30, 6, 1e-2)) {
    const Eigen::Vector4d qd = test::random_velocity(rng, 0.4);
    JointReference ref;
    ref.q = q + test::random_velocity(rng, 0.05);
    ref.qdot = test::random_velocity(rng, 0.3);
    ref.qddot = test::random_velocity(rng, 1.0);
    const Eigen::Vector4d delta_hat = 1e4 * test::random_velocity(rng, 1.0);
    const double payload = 800.0;
    const ControlOutput c = pid.compute(q, qd, ref, delta_hat, 1e-3, payload);
    REQUIRE(c.ok());
    const Eigen::Vector4d u_pid = ref.qddot + o.kd.cwiseProduct(ref.qdot - qd) + o.kp.cwiseProduct(ref.q - q);
    const auto t = m.joint_dynamics().terms(q, qd, payload);
    const Eigen::Matrix4d J = m.linkage().jacobian_theta(q);
    const Eigen::Vector4d expected = J.transpose().inverse() * (t.nonlinear_effects(qd) - delta_hat + t.M * u_pid);
    CHECK(test::max_relative_error(c.u, expected) < 1e-9);
    CHECK(c.u_pid.isApprox(u_pid, 1e-12));
    // Applied to eq. (2) with Delta = Delta_hat it gives qddot = u_PID.
    const Eigen::Vector4d qdd = m.joint_dynamics().forward_dynamics(q, qd, J.transpose() * c.u + delta_hat, payload);
    CHECK(test::max_relative_error(qdd, u_pid) < 1e-8);
  }
}

TEST_CASE("anti-windup: clamped integral, frozen while the command saturates", "[controller]") {
  const Model& m = default_model();
  const Eigen::Vector4d q = test::pose_at(m, 7.0, 1.0, 1.8, 0.0);
  FeedbackLinearizingPid::Options o;
  FeedbackLinearizingPid pid(m, o);
  JointReference ref;
  ref.q = q;
  // A persistent small error on the arm (the command stays inside its limits): the integral
  // grows until |K_I ∫e| reaches the limit, then stops.
  ref.q(2) += 0.01;
  for (int k = 0; k < 3000; ++k) REQUIRE(pid.compute(q, Eigen::Vector4d::Zero(), ref, Eigen::Vector4d::Zero(), 1e-3).ok());
  CHECK(o.ki(2) * pid.integral()(2) == Approx(o.integral_limit(2)));
  CHECK(pid.integral()(1) == 0.0);
  // A huge error on the boom saturates its command: the integral must not wind up at all.
  pid.reset();
  ref.q = q;
  ref.q(1) -= 0.5;  // raise the boom by 0.5 rad
  ControlOutput c;
  for (int k = 0; k < 1000; ++k) c = pid.compute(q, Eigen::Vector4d::Zero(), ref, Eigen::Vector4d::Zero(), 1e-3);
  CHECK(c.saturated);
  CHECK(c.saturated_axes[1]);
  CHECK(pid.integral()(1) == 0.0);
  CHECK(c.u(1) == m.limits().force_max(1));  // boom raising is cylinder extension (dL_B/dtheta_B < 0)
  // Released (error gone), the command is the feedback-linearized holding force at once.
  const ControlOutput hold = pid.compute(q, Eigen::Vector4d::Zero(), at_rest(q), Eigen::Vector4d::Zero(), 1e-3);
  const Eigen::Vector4d G = m.joint_dynamics().gravity(q).cwiseQuotient(m.linkage().evaluate_angles(q).dL_dtheta);
  CHECK(test::max_relative_error(hold.u, G) < 1e-9);
}

TEST_CASE("pump flows: a command that would over-demand a pump gets the pump's share", "[controller]") {
  const Model& m = default_model();
  const Limits& lim = m.limits();
  const Eigen::Vector4d q = test::pose_at(m, 7.0, 1.0, 1.8, 0.0);
  const Eigen::Vector4d J = m.linkage().evaluate_angles(q).dL_dtheta;
  // Pump flows written out here: f_i = sum_j A+_ij max(v_j, 0) + A-_ij max(-v_j, 0), v = J qdot.
  auto flows = [&](const Eigen::Vector4d& qdot_theta) {
    Eigen::Vector2d f = Eigen::Vector2d::Zero();
    for (int i = 0; i < 2; ++i)
      for (int j = 0; j < 4; ++j) {
        const double v = J(j) * qdot_theta(j);
        f(i) += v > 0.0 ? lim.pump_area_extend(i, j) * v : -lim.pump_area_retract(i, j) * v;
      }
    return f;
  };
  // Swing, arm and bucket moving; pump 2 (swing, boom, arm) at 99 % of its flow, pump 1 (boom,
  // bucket) well below. The reference asks all of them to speed up by half.
  Eigen::Vector4d qd(0.3, 0.0, 0.2, 0.1);
  qd *= 0.99 * lim.pump_flow_max(1) / flows(qd)(1);
  REQUIRE(flows(qd)(0) < 0.5 * lim.pump_flow_max(0));
  JointReference ref;
  ref.q = q + Eigen::Vector4d::Constant(1e-3);
  ref.qdot = 1.5 * qd;
  ref.qddot = Eigen::Vector4d(2.0, 0.0, 2.0, 2.0).cwiseProduct(qd.cwiseSign());
  const double dt = 1e-3;

  FeedbackLinearizingPid::Options on, off;
  on.saturate = off.saturate = false;  // the swing's torque would clip; the law is what is checked
  off.limit_flow = false;
  FeedbackLinearizingPid unlimited(m, off);
  const ControlOutput a = unlimited.compute(q, qd, ref, Eigen::Vector4d::Zero(), dt);
  REQUIRE(flows(qd + dt * a.u_pid)(1) > 1.001 * lim.pump_flow_max(1));  // the case is real
  CHECK_FALSE(a.flow_limited);

  FeedbackLinearizingPid limited(m, on);
  const ControlOutput b = limited.compute(q, qd, ref, Eigen::Vector4d::Zero(), dt);
  CHECK(b.flow_limited);
  const Eigen::Vector2d f = flows(qd + dt * b.u_pid);
  CHECK(f(1) == Approx(lim.pump_flow_max(1)).epsilon(1e-9));  // pump 2 runs exactly at its limit
  CHECK(f(0) <= lim.pump_flow_max(0));
  // Pump 2's cylinders share its flow: one common fraction of their demanded speeds.
  const Eigen::Vector4d demanded = qd + dt * a.u_pid, realised = qd + dt * b.u_pid;
  const double share = lim.pump_flow_max(1) / flows(demanded)(1);
  CHECK(realised(0) == Approx(share * demanded(0)).epsilon(1e-9));
  CHECK(realised(2) == Approx(share * demanded(2)).epsilon(1e-9));
  // The bucket is on pump 1 only: its command is untouched, its integral runs on.
  CHECK(b.u_pid(3) == Approx(a.u_pid(3)).epsilon(1e-12));
  CHECK(limited.integral()(3) == Approx(dt * 1e-3));
  CHECK(limited.integral()(0) == 0.0);  // frozen on the cut axes
  CHECK(limited.integral()(2) == 0.0);
  // The force is still the feedback-linearizing law, now of the cut acceleration.
  const auto t = m.joint_dynamics().terms(q, qd, 0.0);
  const Eigen::Vector4d expected = (t.nonlinear_effects(qd) + t.M * b.u_pid).cwiseQuotient(J);
  CHECK(test::max_relative_error(b.u, expected) < 1e-9);
}

TEST_CASE("the controller holds its command on bad input", "[controller]") {
  const Model& m = default_model();
  FeedbackLinearizingPid pid(m);
  const Eigen::Vector4d q = test::pose_at(m, 7.0, 1.0, 1.8, 0.0);
  const ControlOutput good = pid.compute(q, Eigen::Vector4d::Zero(), at_rest(q), Eigen::Vector4d::Zero(), 1e-3);
  REQUIRE(good.ok());
  const Eigen::Vector4d integral = pid.integral();
  Eigen::Vector4d bad = q;
  bad(3) = std::numeric_limits<double>::quiet_NaN();
  const ControlOutput held = pid.compute(bad, Eigen::Vector4d::Zero(), at_rest(q), Eigen::Vector4d::Zero(), 1e-3);
  CHECK(held.status == ControlStatus::not_finite);
  CHECK(held.u == good.u);
  CHECK(pid.integral() == integral);
  JointReference bad_ref = at_rest(q);
  bad_ref.qddot(0) = std::numeric_limits<double>::infinity();
  CHECK(pid.compute(q, Eigen::Vector4d::Zero(), bad_ref, Eigen::Vector4d::Zero(), 1e-3).status == ControlStatus::not_finite);
  FeedbackLinearizingPid::Options o;
  o.kp(0) = -1.0;
  CHECK_THROWS_AS(FeedbackLinearizingPid(m, o), excaplan::invalid_argument);
}

TEST_CASE("a cylinder-space plan at 20 ms knots is tracked through the interpolator", "[controller][interpolator]") {
  const Model& m = default_model();
  // The plan: the exact double integrator of the MPC (eq. (13)) with v_k the acceleration of a
  // cosine blend in q_L at the middle of each 20 ms interval, 2 s long.
  const Eigen::Vector4d L0 = m.cylinder_lengths(test::pose_at(m, 6.0, 2.0, 1.2, 0.0));
  const Eigen::Vector4d L1 = m.cylinder_lengths(test::pose_at(m, 7.5, 0.8, 2.0, -0.3));
  const double T = 2.0, h = 0.02;
  const int n = int(std::lround(T / h));
  ReferenceInterpolator::States X(8, n + 1);
  ReferenceInterpolator::Inputs V(4, n);
  X.col(0) << L0, Eigen::Vector4d::Zero();
  for (int k = 0; k < n; ++k) {
    const double s = (k + 0.5) * h / T;
    V.col(k) = 0.5 * M_PI * M_PI / (T * T) * std::cos(M_PI * s) * (L1 - L0);
    X.col(k + 1).head<4>() = X.col(k).head<4>() + h * X.col(k).tail<4>() + 0.5 * h * h * V.col(k);
    X.col(k + 1).tail<4>() = X.col(k).tail<4>() + h * V.col(k);
  }
  ReferenceInterpolator interp(m.linkage(), n + 1);
  REQUIRE(interp.set_plan(0.0, h, X, V) == ReferenceStatus::ok);
  struct PlanReference {
    const ReferenceInterpolator* i;
    JointReference at(double t) const {
      JointReference r;
      i->joint(t, r);
      return r;
    }
  } ref{&interp};
  PlantOptions o;
  o.soil = false;
  o.pump_limits = false;  // the plan's 20 ms knots ask for more than the pumps deliver
  Plant plant(m, o, m.joint_angles(L0));
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m, without_pumps());
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, T + 0.3, true);
  REQUIRE(r.failed_steps == 0);
  CHECK(r.tip_rms < 0.01);
  CHECK((m.cylinder_lengths(plant.q_theta()) - X.col(n).head<4>()).cwiseAbs().maxCoeff() < 2e-3);
}

TEST_CASE("a saturated axis at its limit leaves the others their commanded accelerations", "[controller]") {
  const Model& m = default_model();
  const Eigen::Vector4d q = test::pose_at(m, 7.0, 1.0, 1.8, 0.0);
  const Eigen::Vector4d qdot(0.1, -0.05, 0.08, 0.1);
  JointReference ref;
  ref.q = q;
  ref.q(0) += 0.001;  // small swing, arm and bucket errors
  ref.q(2) += 0.002;
  ref.q(3) -= 0.002;
  ref.q(1) -= 0.5;    // the boom's command saturates; through the inertia, so do the others' in the plain law
  ref.qdot = qdot;
  // Forward dynamics of the applied command: M qddot = J_theta u − h (no disturbance).
  const MassMatrixDerivatives<double> d = m.joint_dynamics().mass_matrix_derivatives(q, 0.0);
  const Eigen::Vector4d h = JointDynamics::nonlinear_effects_from(d, qdot);
  const Eigen::Vector4d J = m.linkage().evaluate_angles(q).dL_dtheta;
  const auto acceleration = [&](const Eigen::Vector4d& u) -> Eigen::Vector4d {
    return d.M.partialPivLu().solve(J.cwiseProduct(u) - h);
  };
  FeedbackLinearizingPid::Options o;
  o.limit_flow = false;  // the pumps' share would cut every axis on the boom's pump
  FeedbackLinearizingPid decoupled(m, o);
  o.decouple_saturation = false;
  FeedbackLinearizingPid plain(m, o);
  const ControlOutput a = decoupled.compute(q, qdot, ref, Eigen::Vector4d::Zero(), 1e-3);
  const ControlOutput b = plain.compute(q, qdot, ref, Eigen::Vector4d::Zero(), 1e-3);
  INFO("u " << a.u.transpose() << " / " << b.u.transpose());
  REQUIRE(a.saturated);
  CHECK(a.saturated_axes[1]);
  CHECK_FALSE((a.saturated_axes[0] || a.saturated_axes[2] || a.saturated_axes[3]));
  CHECK(a.u(1) == m.limits().force_max(1));
  CHECK(b.u(1) == m.limits().force_max(1));
  CHECK(a.u_pid == b.u_pid);
  const Eigen::Vector4d qa = acceleration(a.u), qb = acceleration(b.u);
  for (int j : {0, 2, 3}) {
    INFO("axis " << j << ": commanded " << a.u_pid(j) << ", decoupled " << qa(j) << ", plain " << qb(j));
    CHECK(std::abs(qa(j) - a.u_pid(j)) <= 1e-9 * (1.0 + std::abs(a.u_pid(j))));
    CHECK(a.u(j) < m.limits().force_max(j));
    CHECK(a.u(j) > m.limits().force_min(j));
  }
  // Without it the inertia's coupling to the boom moves the others off their commands.
  CHECK((qb - b.u_pid).tail<3>().cwiseAbs().maxCoeff() > 1e-3);
  CHECK(std::abs(qa(1)) < std::abs(a.u_pid(1)));  // the boom itself gets less than it asked for
}
