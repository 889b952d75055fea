// The plant's force laws hold as written at every speed (no softening for the integrator), the
// soil is conserved, and the pumps limit the cylinder speeds. Reference values are computed here
// from the formulas, independently of the plant's own evaluation.
#include "sim/loop_fixture.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/sim/plant.hpp>

#include <catch2/catch.hpp>

#include <Eigen/LU>

#include <cmath>
#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

/// Joint velocity that moves the tip with planar velocity v at a constant bucket angle.
Eigen::Vector4d tip_rate(const Model& m, const Eigen::Vector4d& q, const Eigen::Vector2d& v) {
  const Matrix34<double> J = tip_jacobian(m.geometry(), q);
  const Eigen::Matrix3d A = J.rightCols<3>();
  Eigen::Vector4d qd = Eigen::Vector4d::Zero();
  qd.tail<3>() = A.inverse() * Eigen::Vector3d(v(0), v(1), 0.0);
  return qd;
}

/// Computed torque that keeps qdot constant: J^T u = h − Delta(u), by fixed-point iteration
/// (Delta depends on u only through the friction's load term).
Eigen::Vector4d hold_velocity(const Plant& p, const Eigen::Vector4d& q, const Eigen::Vector4d& qd) {
  const Model& m = p.model();
  const Eigen::Vector4d J = m.linkage().evaluate_angles(q).dL_dtheta;
  const Eigen::Vector4d h = m.joint_dynamics().inverse_dynamics(q, qd, Eigen::Vector4d::Zero().eval(), p.payload_mass());
  Eigen::Vector4d u = h.cwiseQuotient(J);
  for (int it = 0; it < 30; ++it) u = (h - p.disturbance_at(q, qd, u, p.time()).total).cwiseQuotient(J);
  return u;
}

/// The FEE resistance by a dense scan of the wedge force balance
///   P sin(rho + delta + beta + phi) = (W + Q) sin(beta + phi) + C cos phi − C_a cos(rho + beta + phi)
/// (McKyes), written out here rather than taken from SoilModel.
double fee_by_scan(const MachineParameters& mp, const Soil& s, double d, double rho, double q) {
  const double w = mp.geometry.bucket_width, g = mp.gravity;
  const double phi = s.friction_angle, delta = s.tool_friction_angle;
  double best = 1e300;
  const double hi = std::min(M_PI / 2, M_PI - rho - delta - phi - 0.02);
  for (int i = 0; i <= 200000; ++i) {
    const double b = 0.02 + (hi - 0.02) * i / 200000.0;
    const double top = d * (1.0 / std::tan(rho) + 1.0 / std::tan(b));  // wedge top length
    const double W = 0.5 * s.density * g * d * top * w, Q = q * top * w;
    const double C = s.cohesion * d / std::sin(b) * w, Ca = s.adhesion * d / std::sin(rho) * w;
    const double P = ((W + Q) * std::sin(b + phi) + C * std::cos(phi) - Ca * std::cos(rho + b + phi)) /
                     std::sin(rho + delta + b + phi);
    best = std::min(best, P);
  }
  return best;
}

/// The friction law of the plant's data, written out: F_f(v) on cylinder j.
double friction_law(const Friction& f, int j, double v, double u, double eps) {
  return std::tanh(v / eps) * (f.coulomb(j) + (f.static_force(j) - f.coulomb(j)) * std::exp(-std::pow(v / f.stribeck_velocity(j), 2)) +
                               f.load_coefficient * std::abs(u)) +
         f.viscous(j) * v;
}

/// Runs `steps` steps holding the velocity of the start (computed torque from each state) and
/// returns Delta measured from the motion at step k: M qddot + h − J^T u, with qddot by central
/// differences of the logged velocities.
struct Measured {
  std::vector<Eigen::Vector4d> delta;  // at interior samples
  std::vector<Vector8d> state;
  std::vector<Eigen::Vector4d> u;
  std::vector<DisturbanceLog> log;
  std::vector<PlantStepResult> result;
};

Measured run_at_constant_velocity(Plant& p, int steps) {
  Measured r;
  const Model& m = p.model();
  const double dt = p.options().dt;
  for (int k = 0; k < steps; ++k) {
    const Eigen::Vector4d q = p.q_theta(), qd = p.qdot_theta();
    const Eigen::Vector4d u = hold_velocity(p, q, qd);
    r.state.push_back(p.state());
    r.u.push_back(u);
    r.result.push_back(p.step(u));
    r.log.push_back(p.true_disturbance());
  }
  r.state.push_back(p.state());
  for (int k = 1; k < steps; ++k) {
    const Eigen::Vector4d q = r.state[size_t(k)].head<4>(), qd = r.state[size_t(k)].tail<4>();
    const Eigen::Vector4d qdd = (r.state[size_t(k + 1)].tail<4>() - r.state[size_t(k - 1)].tail<4>()) / (2.0 * dt);
    const Eigen::Vector4d J = m.linkage().evaluate_angles(q).dL_dtheta;
    r.delta.push_back(m.joint_dynamics().inverse_dynamics(q, qd, qdd, p.payload_mass()) - J.cwiseProduct(r.u[size_t(k)]));
  }
  return r;
}

}  // namespace

TEST_CASE("at 1 m depth and 0.1 m/s the simulated soil force is the FEE's, within 1 %", "[plant][soil]") {
  const Model& m = default_model();
  const MachineParameters& mp = m.parameters();
  PlantOptions o;
  o.friction = false;  // the measured Delta is then the soil's alone
  o.payload = o.terrain_cut = false;
  const Eigen::Vector4d q0 = test::pose_at(m, 7.0, -1.0, 1.9);
  Plant plant(m, o, q0);
  plant.reset(q0, tip_rate(m, q0, {-0.1, 0.0}));
  const Measured r = run_at_constant_velocity(plant, 40);
  int checked = 0;
  double worst = 0.0;
  for (size_t k = 5; k < r.delta.size(); ++k) {
    const Vector8d& x = r.state[k + 1];
    const Eigen::Vector4d q = x.head<4>(), qd = x.tail<4>();
    const ChainPose<double> pose = chain_pose(m.geometry(), q);
    const double depth = -pose.tip(1), rho = std::atan2(pose.heel(1) - pose.tip(1), pose.heel(0) - pose.tip(0));
    const Eigen::Vector2d v = tip_jacobian(m.geometry(), q).topRows<2>() * qd;
    REQUIRE(depth == Approx(1.0).margin(0.01));
    REQUIRE(v.norm() == Approx(0.1).epsilon(0.01));
    // The equation: P at delta to the blade normal, (sin(rho + delta), −cos(rho + delta)).
    const double P = fee_by_scan(mp, o.parameters.soil, depth, rho, 0.0);
    const double a = rho + o.parameters.soil.tool_friction_angle;
    const Eigen::Vector2d F(P * std::sin(a), -P * std::cos(a));
    // The soil force the motion shows: Delta = J_xz^T F_soil, solved for F on the pitch joints.
    const Eigen::Matrix<double, 2, 3> Jxz = tip_jacobian(m.geometry(), q).topRows<2>().rightCols<3>();
    const Eigen::Vector3d d3 = r.delta[k - 1].tail<3>();
    const Eigen::Vector2d F_measured = (Jxz * Jxz.transpose()).inverse() * (Jxz * d3);
    worst = std::max(worst, (F_measured - F).norm() / P);
    // The rest of Delta (swing, and the residual of the least squares) is small.
    CHECK((Jxz.transpose() * F_measured - d3).norm() < 0.01 * (Jxz.transpose() * F).norm());
    ++checked;
  }
  CHECK(checked > 20);
  CHECK(worst < 0.01);  // measured ≈ 1e-5 (central differences)
  // A typical rake: the vertical part is about half of the force.
  const SoilForce& f = r.log.back().soil_force;
  CHECK(-f.force(1) / f.force.norm() == Approx(0.5).margin(0.15));
}

TEST_CASE("above its smoothing velocity the simulated friction is its formula, within 1 %", "[plant][friction]") {
  const Model& m = default_model();
  const double eps = CylinderFriction::Options{}.sign_smoothing(3);
  PlantOptions o;
  const Friction& fp = o.parameters.friction;
  o.soil = o.payload = o.terrain_cut = false;
  // Bucket cylinder alone, tip in the air, at speeds from just above eps to 0.3 m/s.
  const Eigen::Vector4d q0 = test::pose_at(m, 7.0, 1.5, 1.8);
  for (double v : {1.2e-3, 2e-3, 5e-3, 1e-2, 2e-2, 0.05, 0.1, 0.3}) {
    for (double sign : {1.0, -1.0}) {
      Plant plant(m, o, q0);
      Eigen::Vector4d qd = Eigen::Vector4d::Zero();
      const double J3 = m.linkage().evaluate_angles(q0).dL_dtheta(3);
      qd(3) = sign * v / J3;
      plant.reset(q0, qd);
      const Measured r = run_at_constant_velocity(plant, 12);
      for (size_t k = 2; k < r.delta.size(); ++k) {
        const Vector8d& x = r.state[k + 1];
        const Eigen::Vector4d J = m.linkage().evaluate_angles(x.head<4>()).dL_dtheta;
        const double vL = J(3) * x(7);
        REQUIRE(std::abs(vL) > eps);
        const double law = -friction_law(fp, 3, vL, r.u[k + 1](3), eps);  // on the cylinder
        const double measured = r.delta[k - 1](3) / J(3);
        INFO("v = " << vL << " m/s, measured " << measured << " N, law " << law << " N");
        CHECK(std::abs(measured - law) <= 0.01 * std::abs(law));
      }
    }
  }
}

TEST_CASE("substeps: only where the laws are stiff, and the result converges", "[plant][substeps]") {
  const Model& m = default_model();
  // In the air, moving: one substep.
  {
    Plant p(m, PlantOptions{}, test::pose_at(m, 7.0, 1.5, 1.8));
    p.reset(p.q_theta(), tip_rate(m, p.q_theta(), {-0.3, 0.0}));
    const PlantStepResult r = p.step(hold_velocity(p, p.q_theta(), p.qdot_theta()));
    CHECK(r.substeps == 1);
  }
  // Deep in the soil near rest: many, and a 1 ms step matches a 10 µs reference.
  const Eigen::Vector4d q0 = test::pose_at(m, 7.0, -1.0, 1.9);
  PlantOptions o;
  o.payload = o.terrain_cut = false;
  Plant coarse(m, o, q0), fine(m, o, q0);
  const Eigen::Vector4d qd0 = tip_rate(m, q0, {-0.01, 0.0});
  coarse.reset(q0, qd0);
  fine.reset(q0, qd0);
  const Eigen::Vector4d u = hold_velocity(coarse, q0, qd0);
  int most = 0;
  for (int k = 0; k < 50; ++k) {
    const PlantStepResult r = coarse.step(u);
    REQUIRE(r.ok());
    most = std::max(most, r.substeps);
    for (int i = 0; i < 100; ++i) REQUIRE(fine.step(u, 1e-5).ok());
  }
  CHECK(most > 1);
  CHECK(coarse.counters().max_substeps == most);
  CHECK(coarse.counters().capped_steps == 0);
  const Eigen::Vector4d dv = coarse.qdot_theta() - fine.qdot_theta();
  CHECK(dv.cwiseAbs().maxCoeff() < 1e-4);  // rad/s
  CHECK((coarse.q_theta() - fine.q_theta()).cwiseAbs().maxCoeff() < 1e-6);
}

TEST_CASE("energy stays bounded in a passive drop onto the end stops, friction and pumps on", "[plant][energy]") {
  const Model& m = default_model();
  // Friction, pump limits and damped end stops; no soil, so no payload mass appears from the
  // ground (it enters without momentum exchange, which is not a matter of the integrator).
  PlantOptions o;
  o.soil = o.payload = o.terrain_cut = false;
  Plant plant(m, o, Plant::default_pose());
  const double E0 = plant.energy();
  double E_prev = E0, worst_rise = 0.0, over = 0.0;
  bool contact = false;
  for (int k = 0; k < 8000; ++k) {  // the pumps slow the fall: contact after ≈ 6 s
    REQUIRE(plant.step(Eigen::Vector4d::Zero()).ok());
    REQUIRE(plant.state().allFinite());
    contact = contact || !plant.true_disturbance().end_stop.isZero(0.0);
    const double E = plant.energy();
    worst_rise = std::max(worst_rise, E - E_prev);
    E_prev = E;
    const Eigen::Vector4d L = m.cylinder_lengths(plant.q_theta());
    over = std::max({over, (m.limits().q_L_min() - L).maxCoeff(), (L - m.limits().q_L_max()).maxCoeff()});
  }
  CHECK(contact);
  CHECK(worst_rise <= 1e-6 * std::abs(E0));  // friction, stops and pumps only dissipate
  CHECK(plant.energy() <= E0);
  CHECK(over < 0.03);
  CHECK(plant.counters().capped_steps == 0);
  CHECK(plant.counters().flow_limited_time > 1.0);  // falling draws pump flow too
}

TEST_CASE("soil is conserved: terrain + bucket + dumped is constant over an over-filling pass", "[plant][payload]") {
  const Model& m = default_model();
  test::CosineWaypoints ref;  // down to 0.7 m below flat ground toward the cabin, out curled
  ref.poses = {test::pose_at(m, 8.0, 0.3, 1.3), test::pose_at(m, 7.5, -0.6, 1.6), test::pose_at(m, 6.0, -0.7, 2.2),
               test::pose_at(m, 5.3, 0.5, 2.95)};
  ref.segment_time = 1.5;
  Plant plant(m, PlantOptions{}, ref.poses.front());
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m);
  const double w = m.geometry().bucket_width;
  auto total = [&](const Plant& p) {
    const HeightProfile& h = p.cut_surface();
    return h.integral(h.x_start(), h.x_end()) * w + p.payload_volume() + p.soil_ledger().dumped +
           p.soil_ledger().spilled_off_profile;
  };
  const double V0 = total(plant);
  double drift = 0.0, spilled_while_digging = 0.0;
  auto watch = [&](const Plant& p) {
    drift = std::max(drift, std::abs(total(p) - V0));
    if (p.digging()) spilled_while_digging = p.soil_ledger().spilled;
    // The committed terrain equals the cut surface whenever the tip is out of the soil.
    if (!p.digging()) CHECK(p.terrain().heights() == p.cut_surface().heights());
  };
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, ref.duration() + 0.3, true, false, watch);
  REQUIRE(r.failed_steps == 0);
  const SoilLedger& l = plant.soil_ledger();
  CHECK(l.removed > m.parameters().bucket_capacity.volume_max);  // the pass over-fills the bucket
  CHECK(l.spilled > 0.05);
  CHECK(spilled_while_digging > 0.0);  // a full bucket pushes a heap ahead of it
  CHECK(l.spilled_off_profile == 0.0);
  CHECK(plant.payload_volume() == Approx(l.removed - l.spilled).epsilon(1e-12));
  CHECK(plant.payload_volume() <= (plant.digging() ? m.parameters().bucket_capacity.volume_max : plant.capacity()) + 1e-15);
  CHECK(drift < 1e-9);
  // Dumping moves the payload to the dumped account.
  const double payload = plant.payload_volume();
  CHECK(plant.dump_payload() == payload);
  CHECK(plant.payload_volume() == 0.0);
  CHECK(l.dumped == payload);
  CHECK(std::abs(total(plant) - V0) < 1e-9);
  // The terrain rose where the soil fell: nowhere above the surface except within the spread
  // ahead of the path, and the profile's integral fell by exactly removed − spilled.
  const HeightProfile& h = plant.cut_surface();
  CHECK(h.integral(h.x_start(), h.x_end()) * w == Approx(-(l.removed - l.spilled)).epsilon(1e-9));
}

TEST_CASE("opening the bucket pours the payload onto the ground below, or off the profile when swung", "[plant][payload]") {
  const Model& m = default_model();
  test::CosineWaypoints open;
  for (double swing : {0.0, 1.2}) {
    open.poses = {test::pose_at(m, 6.0, 2.0, 2.9, swing), test::pose_at(m, 6.0, 2.0, 1.2, swing)};
    open.segment_time = 2.5;  // within what the pumps deliver for most of the way
    Plant plant(m, PlantOptions{}, open.poses.front());
    plant.set_payload_volume(1.0);
    CHECK(plant.payload_volume() == Approx(1.0));
    MomentumObserver o2(m);
    FeedbackLinearizingPid pid2(m);
    test::run_closed_loop(plant, o2, pid2, open, 2.8, true);
    CHECK(plant.payload_volume() == 0.0);
    const HeightProfile& h = plant.terrain();
    const double on_ground = h.integral(h.x_start(), h.x_end()) * m.geometry().bucket_width;
    if (swing == 0.0) {
      // (The lagging tip may graze its own heap and take a little back.)
      CHECK(plant.soil_ledger().spilled - plant.soil_ledger().removed == Approx(1.0));
      CHECK(plant.soil_ledger().removed < 0.05);
      CHECK(on_ground == Approx(1.0));
      CHECK(h.heights().maxCoeff() > 0.0);
    } else {
      CHECK(plant.soil_ledger().spilled_off_profile == Approx(1.0));
      CHECK(on_ground == 0.0);
    }
  }
}

TEST_CASE("pump limits: a demand beyond a pump's flow is shared in proportion at the limit", "[plant][pump]") {
  const Model& m = default_model();
  const Limits& lim = m.limits();
  // Arm and swing alone (pump 2 only) commanded hard from a moving start.
  const Eigen::Vector4d q0 = test::pose_at(m, 7.0, 1.5, 1.8);
  const Eigen::Vector4d J = m.linkage().evaluate_angles(q0).dL_dtheta;
  Eigen::Vector4d qd0 = Eigen::Vector4d::Zero();
  qd0(0) = 0.6;              // swing, rad/s: 0.6 × 0.004138 = 2.5e-3 m³/s
  qd0(2) = 0.12 / J(2);      // arm extending at 0.12 m/s: 0.12 × 0.020106 = 2.4e-3 m³/s
  PlantOptions on;
  on.soil = on.payload = on.terrain_cut = false;
  PlantOptions off = on;
  off.pump_limits = false;
  Plant a(m, on, q0), b(m, off, q0);
  a.reset(q0, qd0);
  b.reset(q0, qd0);
  const Eigen::Vector4d u = hold_velocity(b, q0, qd0);
  // One short step from the same state: b shows the demand, a what the pumps allow.
  const PlantStepResult ra = a.step(u, 1e-4), rb = b.step(u, 1e-4);
  REQUIRE(ra.substeps == 1);
  REQUIRE(rb.substeps == 1);
  const Eigen::Vector4d va = m.linkage().evaluate_angles(a.q_theta()).dL_dtheta.cwiseProduct(a.qdot_theta());
  const Eigen::Vector4d vb = m.linkage().evaluate_angles(b.q_theta()).dL_dtheta.cwiseProduct(b.qdot_theta());
  const double demand = lim.pump_area_extend(1, 0) * vb(0) + lim.pump_area_extend(1, 2) * vb(2);
  REQUIRE(demand > 1.05 * lim.pump_flow_max(1));
  const double share = lim.pump_flow_max(1) / demand;
  CHECK(va(0) == Approx(share * vb(0)).epsilon(1e-9));
  CHECK(va(2) == Approx(share * vb(2)).epsilon(1e-9));
  CHECK(lim.pump_area_extend(1, 0) * va(0) + lim.pump_area_extend(1, 2) * va(2) == Approx(lim.pump_flow_max(1)).epsilon(1e-9));
  CHECK(ra.flow_limited_time == Approx(1e-4));
  CHECK(ra.at_flow_max_time == Approx(1e-4));
  CHECK(ra.pump_force(2) < 0.0);  // the pump took force from the extending arm
  CHECK(rb.flow_limited_time == 0.0);
  // Held there: pump 2 stays at its limit, never above.
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) {
    REQUIRE(a.step(hold_velocity(b, q0, qd0)).ok());
    const Eigen::Vector4d v = m.linkage().evaluate_angles(a.q_theta()).dL_dtheta.cwiseProduct(a.qdot_theta());
    worst = std::max(worst, a.pump_limit().flows(v)(1) / lim.pump_flow_max(1));
  }
  CHECK(worst <= 1.0 + 1e-9);
  CHECK(worst > 0.999);
  CHECK(a.counters().flow_limited_time > 0.15);
}

TEST_CASE("pump limits: below the limits the plant is unchanged", "[plant][pump]") {
  const Model& m = default_model();
  const test::CosineWaypoints ref = [&] {
    test::CosineWaypoints r;
    r.poses = {test::pose_at(m, 8.0, 0.3, 1.3), test::pose_at(m, 7.5, -0.4, 1.7), test::pose_at(m, 6.5, 0.4, 2.4)};
    r.segment_time = 2.0;
    return r;
  }();
  PlantOptions off;
  off.pump_limits = false;
  Plant a(m, PlantOptions{}, ref.poses.front()), b(m, off, ref.poses.front());
  MomentumObserver oa(m), ob(m);
  FeedbackLinearizingPid pa(m), pb(m);
  test::run_closed_loop(a, oa, pa, ref, ref.duration(), true);
  test::run_closed_loop(b, ob, pb, ref, ref.duration(), true);
  REQUIRE(a.counters().flow_limited_time == 0.0);
  CHECK(a.state() == b.state());
  CHECK(a.cut_surface().heights() == b.cut_surface().heights());
}
