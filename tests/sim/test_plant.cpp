#include "sim/loop_fixture.hpp"
#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/sim/plant.hpp>

#include <catch2/catch.hpp>

#include <limits>
#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

/// The actuator forces that hold q still against gravity: J_theta^T u = G.
Eigen::Vector4d holding_forces(const Model& m, const Eigen::Vector4d& q, double payload = 0.0) {
  const Eigen::Vector4d G = m.joint_dynamics().gravity(q, payload);
  return G.cwiseQuotient(m.linkage().evaluate_angles(q).dL_dtheta);
}

/// Largest overtravel beyond the strokes (and swing limits), m.
double overtravel(const Model& m, const Eigen::Vector4d& q) {
  const Eigen::Vector4d L = m.cylinder_lengths(q);
  const Eigen::Vector4d lo = m.limits().q_L_min(), hi = m.limits().q_L_max();
  return std::max((lo - L).maxCoeff(), (L - hi).maxCoeff());
}

/// The dig of the plant tests: from above the ground at x = 8 down to 0.7 m below flat ground
/// z = 0, toward the cabin, and out with the bucket curled (theta 2.95 ≥ theta_full).
test::CosineWaypoints dig_reference(const Model& m) {
  test::CosineWaypoints ref;
  ref.poses = {test::pose_at(m, 8.0, 0.3, 1.3), test::pose_at(m, 7.5, -0.6, 1.6), test::pose_at(m, 6.0, -0.7, 2.2),
               test::pose_at(m, 5.3, 0.5, 2.95)};
  ref.segment_time = 1.5;
  return ref;
}

}  // namespace

TEST_CASE("the passive plant conserves energy (u = 0, RK4 1 ms, 2 s)", "[plant][energy]") {
  const Model& m = default_model();
  // Boom resting on its lower stroke end (a conservative spring), arm and bucket swinging as a
  // double pendulum, the upper structure turning: every Coriolis coupling is exercised.
  const Eigen::Vector4d q0(0.0, 0.85, M_PI / 2 - 0.85, 2.0 - M_PI / 2);
  const Eigen::Vector4d qd0(0.5, 0.0, 0.3, -0.3);
  Plant plant(m, PlantOptions::passive(), q0);
  plant.reset(q0, qd0);
  const double E0 = plant.energy();
  double drift = 0.0, kinetic_max = 0.0;
  for (int k = 0; k < 2000; ++k) {
    REQUIRE(plant.step(Eigen::Vector4d::Zero()).ok());
    drift = std::max(drift, std::abs(plant.energy() - E0));
    kinetic_max = std::max(kinetic_max, m.joint_dynamics().kinetic_energy(plant.q_theta(), plant.qdot_theta()));
  }
  CHECK(plant.time() == Approx(2.0));
  CHECK(kinetic_max > 1e4);                // it really moves (J)
  CHECK(drift <= 1e-6 * std::abs(E0));     // measured ≈ 4e-9
  CHECK(drift <= 1e-6 * kinetic_max);      // also against the energy that moves (≈ 2e-8)
  CHECK(plant.true_disturbance().friction.isZero(0.0));
  CHECK(plant.true_disturbance().soil.isZero(0.0));
  CHECK(plant.payload_volume() == 0.0);
}

TEST_CASE("damped end stops stop a free fall gracefully", "[plant][end_stop]") {
  const Model& m = default_model();
  PlantOptions o = PlantOptions::passive();
  o.end_stop.damping_ratio = 0.7;
  Plant plant(m, o, Plant::default_pose());
  double E_prev = plant.energy(), worst = 0.0;
  bool contact = false;
  for (int k = 0; k < 3000; ++k) {
    REQUIRE(plant.step(Eigen::Vector4d::Zero()).ok());
    REQUIRE(plant.state().allFinite());
    contact = contact || !plant.true_disturbance().end_stop.isZero(0.0);
    const double E = plant.energy();
    CHECK(E <= E_prev + 1e-6 * std::abs(E_prev));  // the stops only dissipate
    E_prev = E;
    worst = std::max(worst, overtravel(m, plant.q_theta()));
  }
  CHECK(contact);
  CHECK(worst < 0.03);  // a few cm at most after a 300 kJ fall
}

TEST_CASE("static holding forces keep the machine still", "[plant]") {
  const Model& m = default_model();
  for (const Eigen::Vector3d& E : {Eigen::Vector3d(6.0, 2.0, 1.2), Eigen::Vector3d(8.5, 1.0, 2.0), Eigen::Vector3d(5.0, 3.5, 2.8)}) {
    const Eigen::Vector4d q0 = test::pose_at(m, E(0), E(1), E(2), 0.7);
    Plant plant(m, PlantOptions{}, q0);  // friction and soil on; the tip is above the ground
    const Eigen::Vector4d u = holding_forces(m, q0);
    for (int k = 0; k < 1000; ++k) {
      const PlantStepResult r = plant.step(u);
      REQUIRE(r.ok());
      REQUIRE_FALSE(r.saturated);
    }
    CHECK((plant.q_theta() - q0).cwiseAbs().maxCoeff() < 1e-9);
    CHECK(plant.qdot_theta().cwiseAbs().maxCoeff() < 1e-9);
  }
}

TEST_CASE("actuator forces saturate at the limits, and the saturation is reported", "[plant]") {
  const Model& m = default_model();
  const Limits& lim = m.limits();
  Plant a(m, PlantOptions{}, Plant::default_pose()), b(m, PlantOptions{}, Plant::default_pose());
  const Eigen::Vector4d u(3.0 * lim.force_max(0), 0.5 * lim.force_max(1), 2.0 * lim.force_min(2), 1e9);
  const PlantStepResult r = a.step(u);
  REQUIRE(r.ok());
  CHECK(r.saturated);
  CHECK(r.saturated_axes[0]);
  CHECK_FALSE(r.saturated_axes[1]);
  CHECK(r.saturated_axes[2]);
  CHECK(r.saturated_axes[3]);
  const Eigen::Vector4d expected(lim.force_max(0), 0.5 * lim.force_max(1), lim.force_min(2), lim.force_max(3));
  CHECK(r.u_applied == expected);
  REQUIRE(b.step(expected).ok());
  CHECK(a.state() == b.state());  // what was applied is the clamped force
  const PlantStepResult inside = a.step(0.5 * expected);
  CHECK_FALSE(inside.saturated);
  CHECK(inside.u_applied == 0.5 * expected);
}

TEST_CASE("log consistency: the logged Delta closes M qddot + h - J^T u = Delta, and its parts add up", "[plant][disturbance]") {
  // Bookkeeping and integration, with the plant's own model on both sides; the force laws
  // themselves are checked against their formulas in test_plant_physics.cpp.
  // Friction, a sinusoidal injected load and, in the soil (the tip 0.4 m below a raised
  // surface), the soil force; out of it (the surface far below) the same motion without soil.
  const bool in_soil = GENERATE(true, false);
  INFO((in_soil ? "in the soil" : "out of the soil"));
  const Model& m = default_model();
  const Eigen::Vector4d q0 = test::pose_at(m, 7.0, -0.2, 1.6, 0.2);
  PlantOptions o;
  o.payload = false;
  o.terrain_cut = false;
  o.pump_limits = false;  // the pumps' part is a mean over the step, not a sample
  o.external.sine_amplitude = Eigen::Vector4d(3e3, 2e4, 1e4, 3e3);
  o.external.sine_period = 0.7;
  Plant plant(m, HeightProfile(Polynomial{in_soil ? 0.2 : -5.0}, 0.0, 12.0, 0.02), o, q0);
  plant.reset(q0, Eigen::Vector4d(0.15, -0.05, 0.2, 0.3));  // moving: no velocity reversal in the window
  const Eigen::Vector4d u = holding_forces(m, q0) + Eigen::Vector4d(5e3, -5e4, 6e4, 2e4);
  std::vector<Vector8d> x;
  std::vector<DisturbanceLog> logs;
  for (int k = 0; k < 300; ++k) {
    x.push_back(plant.state());
    REQUIRE(plant.step(u).ok());
    logs.push_back(plant.true_disturbance());
  }
  const double dt = plant.options().dt;
  int soil_steps = 0, smooth_samples = 0, transient_samples = 0;
  double worst = 0.0, worst_transient = 0.0;
  for (size_t k = 1; k + 1 < x.size(); ++k) {
    const Eigen::Vector4d q = x[k].head<4>(), qd = x[k].tail<4>();
    const Eigen::Vector4d qdd = (x[k + 1].tail<4>() - x[k - 1].tail<4>()) / (2.0 * dt);
    const Eigen::Vector4d J = m.linkage().evaluate_angles(q).dL_dtheta;
    const Eigen::Vector4d lhs = m.joint_dynamics().inverse_dynamics(q, qd, qdd, logs[k].payload_mass) - J.cwiseProduct(u);
    const Eigen::Vector4d& delta = logs[k].total;
    CHECK(logs[k].time == Approx(double(k) * dt));
    // Scale: the generalized forces at play (gravity, actuators).
    const double scale = J.cwiseProduct(u).cwiseAbs().maxCoeff();
    const double residual = (lhs - delta).cwiseAbs().maxCoeff() / scale;
    // The first ≈ 40 ms contain a reversal of the bucket through zero velocity, where friction
    // and soil mobilisation switch within a few steps, with fast modes that central
    // differences resolve only to O((lambda dt)²): those samples, and any with a cylinder
    // speed near zero, are checked loosely.
    const bool smooth = k >= 100 && J.cwiseProduct(qd).cwiseAbs().minCoeff() > 5e-3;
    // While the soil force is being mobilised (0 < m < 1, loading speeds under 2 cm/s) it moves
    // by up to P within a step: central differences cannot resolve that, so those samples are
    // not compared. In the soil that is every sample after the first few: the soil holds the
    // bucket to a creep below 2 cm/s (so the residual is compared out of the soil only).
    auto ramping = [&](size_t i) {
      const double mob = logs[i].soil_force.mobilisation;
      return logs[i].soil_force.in_contact() && mob > 0.0 && mob < 1.0;
    };
    const bool resolvable = !ramping(k - 1) && !ramping(k) && !ramping(k + 1);
    if (resolvable) {
      double& bucket = smooth ? worst : worst_transient;
      bucket = std::max(bucket, residual);
      ++(smooth ? smooth_samples : transient_samples);
    }
    if (logs[k].soil_force.in_contact()) ++soil_steps;
    // The parts add up.
    CHECK((logs[k].friction + logs[k].soil + logs[k].external + logs[k].end_stop - delta).cwiseAbs().maxCoeff() <=
          1e-9 * scale);
  }
  INFO("residual / max |J^T u|: smooth " << worst << " over " << smooth_samples << " samples, transient "
                                         << worst_transient << " over " << transient_samples);
  CHECK(logs.back().friction.cwiseAbs().maxCoeff() > 100.0);
  if (in_soil) {
    CHECK(soil_steps > 250);
    CHECK(logs.back().soil.cwiseAbs().maxCoeff() > 1e3);
  } else {
    CHECK(soil_steps == 0);
    // Until this test ran out of the soil too, no sample qualified and both bounds held vacuously.
    CHECK(smooth_samples > 100);
    CHECK(transient_samples > 50);
    // Central differences of RK4 samples at 1 ms, relative to max |J^T u|: measured 2.25e-6
    // over 169 smooth samples and 5.4e-4 over 129 transient ones; bounds 1.5x.
    CHECK(worst < 3.5e-6);
    CHECK(worst_transient < 8e-4);
  }
}

TEST_CASE("a dig cuts the terrain along the tip path and fills the bucket up to V_cap", "[plant][terrain][payload]") {
  const Model& m = default_model();
  const test::CosineWaypoints ref = dig_reference(m);
  Plant plant(m, PlantOptions{}, ref.poses.front());
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m);
  const HeightProfile before = plant.terrain();
  const double v_max = m.parameters().bucket_capacity.volume_max;
  std::vector<Eigen::Vector2d> path{plant.tip_pose().head<2>()};
  bool was_digging = false, terrain_unchanged_while_digging = true, payload_within_cap = true, first_dig = true;
  double filling_error = 0.0;  // largest tip error while the bucket is still filling
  auto watch = [&](const Plant& p) {
    path.push_back(p.tip_pose().head<2>());
    if (was_digging && !p.digging()) first_dig = false;
    if (p.payload_volume() < 0.9 * p.capacity())
      filling_error = std::max(filling_error, (m.tip_pose(ref.at(p.time()).q).head<2>() - p.tip_pose().head<2>()).norm());
    if (p.digging() && first_dig) {
      // The surface the soil force sees is the one from before the dig until the dig ends.
      terrain_unchanged_while_digging = terrain_unchanged_while_digging && p.terrain().heights() == before.heights();
    }
    // Out of the soil the bucket holds V_cap(theta); in it, up to V_max.
    const double cap = p.digging() ? m.parameters().bucket_capacity.volume_max : p.capacity();
    payload_within_cap = payload_within_cap && p.payload_volume() <= cap + 1e-12;
    was_digging = was_digging || p.digging();
  };
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, ref.duration() + 0.3, true, false, watch);
  REQUIRE(r.failed_steps == 0);
  CHECK(was_digging);
  CHECK_FALSE(first_dig);  // the tip came out once, which committed the cut
  plant.commit_cut();      // the rest (the tip may still be in the heap it pushed)
  CHECK(terrain_unchanged_while_digging);
  CHECK(payload_within_cap);

  // The committed surface is min(surface, tip path) on the grid, plus the soil that spilled
  // from the full bucket ahead of the tip (which only raises it).
  Eigen::Matrix2Xd P(2, Eigen::Index(path.size()));
  for (size_t i = 0; i < path.size(); ++i) P.col(Eigen::Index(i)) = path[i];
  HeightProfile expected = before;
  expected.cut(P);
  const Eigen::VectorXd& h = plant.terrain().heights();
  CHECK((h - expected.heights()).minCoeff() > -1e-12);
  double x_lo = 1e9, x_hi = -1e9, z_lo = 1e9;
  for (const auto& e : path) {
    if (e(1) < 0.0) {
      x_lo = std::min(x_lo, e(0));
      x_hi = std::max(x_hi, e(0));
    }
    z_lo = std::min(z_lo, e(1));
  }
  for (Eigen::Index i = 0; i < h.size(); ++i) {
    const double x = plant.terrain().x_at(i);
    // Untouched away from the cut and the heap ahead of it (a spill spreads over at most 3 m).
    if (x < x_lo - 3.0 || x > x_hi + 0.05) CHECK(h(i) == before.heights()(i));
  }
  CHECK(h.minCoeff() == Approx(z_lo).margin(2e-3));  // as deep as the tip went
  CHECK(h.minCoeff() < -0.6);

  // More was cut than the bucket holds: it is full, and the rest spilled.
  const SoilLedger& l = plant.soil_ledger();
  CHECK(l.removed > v_max);
  CHECK(l.spilled > 0.0);
  CHECK(plant.payload_volume() == Approx(l.removed - l.spilled).epsilon(1e-12));
  CHECK(plant.payload_volume() > 0.8 * v_max);
  // The mass is what the bucket carries, min(V_p, V_cap(theta)) (the tip may still be in the
  // heap, where the ground holds the rest); the last step ran with it (V_cap moves within a step).
  CHECK(plant.payload_mass() == Approx(m.parameters().payload.soil_density * plant.carried_volume()));
  CHECK(plant.true_disturbance().payload_mass == Approx(plant.payload_mass()).epsilon(1e-3));
  // The FL-PID with the observer digs where it was told to while the bucket fills (measured
  // 0.013 m); then the heap the full bucket pushes ahead of it slows the exit (tip RMS over
  // the whole run measured 0.19 m).
  CHECK(filling_error < 0.03);
  CHECK(r.tip_rms < 0.3);
}

TEST_CASE("NaN input and bad time steps are rejected with a status", "[plant]") {
  const Model& m = default_model();
  Plant plant(m, PlantOptions{}, Plant::default_pose());
  const Eigen::Vector4d u = holding_forces(m, Plant::default_pose());
  REQUIRE(plant.step(u).ok());
  const Vector8d x = plant.state();
  const double t = plant.time();
  Eigen::Vector4d bad = u;
  bad(2) = std::numeric_limits<double>::quiet_NaN();
  CHECK(plant.step(bad).status == PlantStatus::not_finite_input);
  bad(2) = std::numeric_limits<double>::infinity();
  CHECK(plant.step(bad).status == PlantStatus::not_finite_input);
  CHECK(plant.step(u, 0.0).status == PlantStatus::invalid_time_step);
  CHECK(plant.step(u, -1e-3).status == PlantStatus::invalid_time_step);
  CHECK(plant.step(u, std::numeric_limits<double>::quiet_NaN()).status == PlantStatus::invalid_time_step);
  CHECK(plant.last_step().status == PlantStatus::invalid_time_step);
  CHECK(plant.state() == x);
  CHECK(plant.time() == t);
  CHECK(plant.step(u).ok());
  // Set-up misuse throws.
  Eigen::Vector4d outside = Plant::default_pose();
  outside(2) = 3.0;
  CHECK_THROWS_AS(plant.reset(outside), excaplan::invalid_argument);
  CHECK_THROWS_AS(plant.set_payload_volume(-1.0), excaplan::invalid_argument);
  PlantOptions o;
  o.dt = 0.0;
  CHECK_THROWS_AS(Plant(m, o), excaplan::invalid_argument);
  PlantOptions n;
  n.noise.velocity_std(1) = -1.0;
  CHECK_THROWS_AS(Plant(m, n), excaplan::invalid_argument);
}

TEST_CASE("injected disturbances and sensor noise", "[plant]") {
  const Model& m = default_model();
  PlantOptions o = PlantOptions::passive();
  o.external.constant = Eigen::Vector4d(1.0, 2.0, 3.0, 4.0);
  o.external.step_value = Eigen::Vector4d(0.0, 0.0, 5e4, 0.0);  // a buried rock on the arm
  o.external.step_time = 0.1;
  o.external.step_duration = 0.05;
  o.external.callback = [](double t, const Eigen::Vector4d&, const Eigen::Vector4d&) {
    return Eigen::Vector4d(0.0, t, 0.0, 0.0);
  };
  o.noise.position_std = Eigen::Vector4d::Constant(1e-3);
  o.noise.velocity_std = Eigen::Vector4d::Constant(2e-3);
  o.noise.seed = 5;
  const Eigen::Vector4d q0 = Plant::default_pose();
  Plant plant(m, o, q0);
  const Eigen::Vector4d u = holding_forces(m, q0);
  Eigen::Vector4d sum_p = Eigen::Vector4d::Zero(), sum_v = Eigen::Vector4d::Zero();
  const int n = 2000;
  for (int k = 0; k < n; ++k) {
    REQUIRE(plant.step(u).ok());
    const double t = plant.true_disturbance().time;
    const Eigen::Vector4d ext = plant.true_disturbance().external;
    const bool rock = t >= 0.1 && t < 0.15;
    CHECK(ext(2) == Approx(3.0 + (rock ? 5e4 : 0.0)));
    CHECK(ext(1) == Approx(2.0 + t));
    const Vector8d e = plant.measured_state() - plant.state();
    sum_p += e.head<4>().cwiseAbs2();
    sum_v += e.tail<4>().cwiseAbs2();
  }
  for (int j = 0; j < 4; ++j) {
    CHECK(std::sqrt(sum_p(j) / n) == Approx(1e-3).epsilon(0.1));
    CHECK(std::sqrt(sum_v(j) / n) == Approx(2e-3).epsilon(0.1));
  }
  Plant quiet(m, PlantOptions{}, q0);
  REQUIRE(quiet.step(u).ok());
  CHECK(quiet.measured_state() == quiet.state());
}
