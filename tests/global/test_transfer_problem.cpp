// Transfer NLP of phases 1 and 3 (eqs. (7)–(9)): derivatives against finite differences,
// boundary conditions, box/velocity/flow/bucket-angle limits and the ground clearance
// re-checked on a dense sampling of the solved curve, a finite optimal duration without a
// time weight, and set-up errors.
#include "excaplan/global/transfer_problem.hpp"
#include "excaplan/nlp/check.hpp"
#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <random>

using namespace excaplan;
using global::TransferOptions;
using global::TransferPlan;
using global::TransferProblem;
using global::TransferTask;

namespace {

double bucket_angle(const Model& m, const Eigen::Vector4d& q_L) {
  const Eigen::Vector4d th = m.joint_angles(q_L);
  return th(1) + th(2) + th(3);
}

// Phase 1 of the shipped scenarios: from the start (docs/design.md, Scenarios) to a dig start on
// the surface.
TransferTask approach_task(const Model& m) {
  TransferTask t;
  t.q_start = m.cylinder_lengths(Eigen::Vector4d(1.2, -0.760963554, 2.096140432, -0.134390352));
  t.q_end = m.inverse_kinematics(Eigen::Vector3d(9.0, 0.0, 1.5), 0.0).q_L;
  t.qdot_end << 0.0, -0.1, 0.0, 0.1;  // entering the soil
  return t;
}

// Phase 3: from a full bucket at the dig end, moving, to the dump pose at ψ = π/2. (The
// flow-limited carry lasts ≈ 7 s; β₁ = q₀ + T q̇₀/8 must keep θ ≤ π, eq. (9), so the bucket
// curls slowly at the start.)
TransferTask carry_task(const Model& m) {
  TransferTask t;
  t.q_start = m.inverse_kinematics(Eigen::Vector3d(6.9, 0.0, 2.95), 0.0).q_L;
  t.qdot_start << 0.0, -0.015, 0.02, 0.015;
  t.q_end = m.inverse_kinematics(Eigen::Vector3d(6.0, 3.0, 2.9), M_PI / 2).q_L;
  t.payload_mass = m.payload_mass(1.27);
  t.bound_bucket_angle = true;
  t.theta_min = std::min(bucket_angle(m, t.q_start), bucket_angle(m, t.q_end));
  t.theta_max = M_PI;
  return t;
}

// Flat ground at z = 0 over [4.5, 9.5] (docs/design.md, Scenarios), and for the carry the trench of
// a shallow dig from x = 9.0 to its end at the start tip (x 6.9), 0.45 m deep (the start's heel, at
// x 7.64, lies 0.416 m deep: a curled bucket sits in its trench).
void add_ground(TransferTask& t, global::GroundContact contact) {
  t.ground.enabled = true;
  t.ground.terrain = Terrain(Eigen::VectorXd::Constant(1, 0.0), Eigen::VectorXd::Constant(1, -0.4), 4.5, 9.5);
  t.ground.swing_dig = 0.0;
  t.ground.contact = contact;
  if (contact == global::GroundContact::start)
    t.ground.trench = {{9.0, 0.0}, {8.6, -0.45}, {7.4, -0.45}, {6.9, 0.0}};
}

// Smallest clearance of tip and heel, from the chain's own points (kinematics.hpp), over
// s ∈ [from, to] of the curve, against the ground written out here: flat at z = 0, and at
// swing 0 the trench polyline (with the smoothstep fade over 0.1 rad).
double min_clearance(const Model& m, const TransferTask& task, const global::TransferCurve& c, double from, double to) {
  double worst = 1e9;
  const auto ground = [&](double psi, double x) {
    const auto& tr = task.ground.trench;
    if (tr.size() < 2 || !(x < tr.front()(0) && x > tr.back()(0))) return 0.0;
    double z = 0.0;
    for (std::size_t k = 0; k + 1 < tr.size(); ++k)
      if (x <= tr[k](0) && x >= tr[k + 1](0))
        z = tr[k](1) + (tr[k + 1](1) - tr[k](1)) * (x - tr[k](0)) / (tr[k + 1](0) - tr[k](0));
    const double u = std::min(1.0, std::abs(psi) / 0.1);
    return z * (1.0 - u * u * (3.0 - 2.0 * u));
  };
  for (int j = 0; j <= 2000; ++j) {
    const double s = from + (to - from) * j / 2000.0;
    const Eigen::Vector4d q = c.position(s * c.duration());
    const ChainPose<double> pose = chain_pose(m.geometry(), m.joint_angles(q));
    for (const Eigen::Vector2d& P : {pose.tip, pose.heel}) worst = std::min(worst, P(1) - ground(q(0), P(0)));
  }
  return worst;
}

// Exact pump flows (docs/design.md, eq. (10)) written out, as a fraction of their limits.
double flow_ratio(const Model& m, const Eigen::Vector4d& v) {
  const Limits& lim = m.limits();
  double worst = 0.0;
  for (int i = 0; i < 2; ++i) {
    double f = 0.0;
    for (int c = 0; c < 4; ++c) f += v(c) > 0.0 ? lim.pump_area_extend(i, c) * v(c) : -lim.pump_area_retract(i, c) * v(c);
    worst = std::max(worst, f / lim.pump_flow_max(i));
  }
  return worst;
}

// Dense re-evaluation of everything eq. (8)/(9) promises along the whole curve.
void check_solution(const Model& m, const TransferTask& task, const TransferPlan& plan, const TransferOptions& o) {
  const global::TransferCurve& c = plan.curve;
  const double T = c.duration();
  REQUIRE(T > 0.0);
  CHECK((c.position(0.0) - task.q_start).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((c.velocity(0.0) - task.qdot_start).cwiseAbs().maxCoeff() < 1e-10);
  CHECK((c.position(T) - task.q_end).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((c.velocity(T) - task.qdot_end).cwiseAbs().maxCoeff() < 1e-10);
  const Limits& lim = m.limits();
  const Eigen::Vector4d lo = lim.q_L_min(), hi = lim.q_L_max();
  const Eigen::Vector4d vlo = o.velocity_fraction * lim.velocity_min, vhi = o.velocity_fraction * lim.velocity_max;
  double box = 0.0, vel = 0.0, th_lo = 0.0, th_hi = 0.0, force = 0.0, flow = 0.0;
  for (int j = 0; j <= 2000; ++j) {
    const double t = T * j / 2000.0;
    const Eigen::Vector4d q = c.position(t), v = c.velocity(t);
    box = std::max({box, (lo - q).maxCoeff(), (q - hi).maxCoeff()});
    vel = std::max({vel, (vlo - v).maxCoeff(), (v - vhi).maxCoeff()});
    flow = std::max(flow, flow_ratio(m, v));
    const Eigen::Vector4d u = m.cylinder_dynamics().inverse_dynamics(q, v, c.acceleration(t), task.payload_mass);
    force = std::max({force, (u - lim.force_max).cwiseQuotient(lim.force_max).maxCoeff(),
                      (lim.force_min - u).cwiseQuotient(-lim.force_min).maxCoeff()});
    if (task.bound_bucket_angle) {
      const double th = bucket_angle(m, q);
      th_lo = std::max(th_lo, task.theta_min - th);
      th_hi = std::max(th_hi, th - task.theta_max);
    }
  }
  CHECK(box <= 1e-9);
  if (o.force_limits) CHECK(force <= 0.0);  // 90 % of the limits at the nodes: within them between nodes
  CHECK(vel <= 1e-6);
  if (o.flow_limits) CHECK(flow <= o.flow_fraction * (1.0 + 1e-6));
  CHECK(plan.max_flow_ratio == Approx(flow).epsilon(0.02));
  if (task.ground.enabled) {
    // Sampled at 16 points: between them the curve may cut below the margin by millimetres.
    const bool at_start = task.ground.contact == global::GroundContact::start;
    const double ramp = o.clearance_ramp;
    CHECK(min_clearance(m, task, c, at_start ? ramp : 0.0, at_start ? 1.0 : 1.0 - ramp) >= o.clearance_margin - 0.01);
    CHECK(min_clearance(m, task, c, 0.0, 1.0) >= -0.01);  // near the contact end: not in the ground
  }
  // Bounded at the control points and 32 samples: between samples the curve may dip by
  // ≈ θ'' δ²/8 where the bound is active along an arc (5e-4 rad measured, 0.03°).
  CHECK(th_lo <= 1e-3);
  CHECK(th_hi <= 1e-3);
}

}  // namespace

TEST_CASE("transfer: Gauss-Legendre rule is exact to degree 2n-1", "[transfer]") {
  Eigen::VectorXd x, w;
  global::detail::gauss_legendre(6, x, w);
  CHECK(w.sum() == Approx(1.0).epsilon(1e-14));
  for (int p = 0; p <= 11; ++p) {
    double s = 0.0;
    for (int i = 0; i < 6; ++i) s += w(i) * std::pow(x(i), p);
    CHECK(s == Approx(1.0 / (p + 1)).epsilon(1e-13));
  }
}

TEST_CASE("transfer: gradient, Jacobian and Hessian against finite differences", "[transfer][derivatives]") {
  const Model& m = test::default_model();
  for (int which = 0; which < 2; ++which) {
    TransferTask task = which == 0 ? approach_task(m) : carry_task(m);
    add_ground(task, which == 0 ? global::GroundContact::end : global::GroundContact::start);
    TransferOptions o;
    o.force_limits = true;  // every row family
    o.clearance_contact_samples = 3;  // and the samples next to the contact end
    TransferProblem p(m, task, o);
    Eigen::VectorXd x(p.num_variables());
    p.initial_guess(x);
    for (int trial = 0; trial < 2; ++trial) {
      if (trial == 1) {  // an interior point off the straight line
        for (int k = 0; k < TransferProblem::kFree; ++k) x.segment<3>(4 * k + 1) += Eigen::Vector3d(0.02, -0.03, 0.01) * std::sin(k + 1.0);
        x(TransferProblem::kT) *= 1.3;
      }
      Eigen::VectorXd lambda = Eigen::VectorXd::LinSpaced(p.num_constraints(), 0.5, 1.5);
      const nlp::DerivativeCheck d = nlp::check_derivatives(p, x, lambda);
      INFO("task " << which << " trial " << trial << ": " << d.message);
      REQUIRE(d.evaluated);
      CHECK(d.gradient_error < 1e-6);
      CHECK(d.jacobian_error < 1e-6);
      CHECK(d.hessian_error < 1e-4);  // the objective block is itself a forward difference
    }
  }
}

TEST_CASE("transfer: the constraint rows are those of eqs. (8) and (9)", "[transfer]") {
  const Model& m = test::default_model();
  TransferProblem p1(m, approach_task(m));
  CHECK(p1.num_variables() == 21);
  TransferOptions o;
  // Velocity rows k = 1..6 for the sides the flow rows do not imply: boom and bucket
  // retracting (the pumps could drive them faster than their limits); swing, arm, and boom and
  // bucket extending are bounded tighter by 0.9 f_max / area.
  CHECK(p1.velocity_rows() == 6 * 2);
  CHECK(p1.force_rows() == 0);
  // Flow rows k = 1..6: 2² sign patterns of pump 1 (boom, bucket), 2³ of pump 2 (swing, boom, arm).
  CHECK(p1.flow_rows() == 6 * (4 + 8));
  CHECK(p1.num_constraints() == 12 + 72);
  TransferProblem p3(m, carry_task(m), o);
  CHECK(p3.num_constraints() == 12 + 6 + o.theta_samples + 72);  // β₁…β₆ move (β₇ = β₈ at rest)
  o.force_limits = true;  // and four force rows per quadrature node
  TransferProblem p3f(m, carry_task(m), o);
  CHECK(p3f.force_rows() == 4 * o.quadrature_nodes);
  CHECK(p3f.num_constraints() == 12 + 4 * o.quadrature_nodes + 6 + o.theta_samples + 72);
  // Without the flow rows nothing implies the velocity limits: all four coordinates, both sides.
  TransferOptions no_flow;
  no_flow.flow_limits = false;
  TransferProblem p1n(m, approach_task(m), no_flow);
  CHECK(p1n.velocity_rows() == 48);
  CHECK(p1n.num_constraints() == 48);
  TransferTask grounded = carry_task(m);
  add_ground(grounded, global::GroundContact::start);
  TransferProblem p3g(m, grounded, o);
  CHECK(p3g.clearance_rows() == 2 * o.clearance_samples);  // tip and heel per sample
  CHECK(p3g.num_constraints() == p3f.num_constraints() + 2 * o.clearance_samples);
  TransferOptions dense = o;  // samples next to the contact end as well
  dense.clearance_contact_samples = 3;
  CHECK(TransferProblem(m, grounded, dense).clearance_rows() == 2 * (o.clearance_samples + 3));
  TransferTask floating = carry_task(m);  // without a contact end there are none
  add_ground(floating, global::GroundContact::none);
  CHECK(TransferProblem(m, floating, dense).clearance_rows() == 2 * o.clearance_samples);
  o.flow_limits = false;
  CHECK(TransferProblem(m, carry_task(m), o).flow_rows() == 0);
  CHECK(o.theta_samples == 32);  // β₁…β₆ move (β₇ = β₈ at rest)
}

TEST_CASE("transfer: the velocity sides left out are implied by the flow rows", "[transfer]") {
  // Random velocity points d (per unit duration) scaled onto the boundary of the flow rows,
  // flow_fraction · f_max: none may exceed a velocity limit on a side the problem left out.
  const Model& m = test::default_model();
  const Limits& lim = m.limits();
  const TransferOptions o;
  TransferProblem p(m, approach_task(m), o);
  // The kept sides are boom and bucket retracting; the others must be implied.
  const auto kept = [](int i, bool upper) { return !upper && (i == 1 || i == 3); };
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  double worst = 0.0;  // largest d_i / v_limit on a left-out side
  for (int trial = 0; trial < 20000; ++trial) {
    Eigen::Vector4d d;
    for (int i = 0; i < 4; ++i) d(i) = 2.0 * unit(rng) * std::max(lim.velocity_max(i), -lim.velocity_min(i));
    if (trial % 4 == 0) d = d.cwiseProduct(Eigen::Vector4d::Unit(trial / 4 % 4));  // one cylinder alone
    const double ratio = pump_flow_ratio(lim, d);
    if (!(ratio > 0.0)) continue;
    d *= o.flow_fraction / ratio;
    for (int i = 0; i < 4; ++i) {
      if (d(i) > 0.0 && !kept(i, true)) worst = std::max(worst, d(i) / lim.velocity_max(i));
      if (d(i) < 0.0 && !kept(i, false)) worst = std::max(worst, d(i) / lim.velocity_min(i));
    }
  }
  CHECK(worst <= 1.0 + 1e-12);
  CHECK(worst > 0.5);  // the sampling reaches the limits it checks
  CHECK(p.velocity_rows() == 6 * 2);
}

TEST_CASE("transfer: both back ends solve phase 1 and phase 3 within every limit", "[transfer][solve]") {
  const Model& m = test::default_model();
  TransferOptions o;
  o.force_limits = GENERATE(false, true);
  INFO("force_limits " << o.force_limits);
  for (int which = 0; which < 2; ++which) {
    const TransferTask task = which == 0 ? approach_task(m) : carry_task(m);
    double objective[2] = {0.0, 0.0};
    for (int b = 0; b < 2; ++b) {
      const nlp::Backend backend = b == 0 ? nlp::Backend::ipopt : nlp::Backend::nlopt;
      const TransferPlan plan = global::plan_transfer(m, task, backend, o);
      INFO("phase " << (which == 0 ? 1 : 3) << " " << nlp::to_string(backend) << ": " << plan.message);
      REQUIRE(plan.success());
      check_solution(m, task, plan, o);
      CHECK(plan.duration > o.min_duration);
      CHECK(plan.duration < o.max_duration);
      CHECK(plan.force_cost > 0.0);
      objective[b] = plan.objective;
    }
    CHECK(objective[0] == Approx(objective[1]).epsilon(0.01));
  }
}

TEST_CASE("transfer: flow limits and ground clearance hold on the solved curves", "[transfer][solve][ground]") {
  const Model& m = test::default_model();
  const TransferOptions o;
  REQUIRE(o.flow_limits);  // on by default
  for (int which = 0; which < 2; ++which) {
    TransferTask task = which == 0 ? approach_task(m) : carry_task(m);
    add_ground(task, which == 0 ? global::GroundContact::end : global::GroundContact::start);
    for (nlp::Backend backend : {nlp::Backend::ipopt, nlp::Backend::nlopt}) {
      const TransferPlan plan = global::plan_transfer(m, task, backend, o);
      INFO("phase " << (which == 0 ? 1 : 3) << " " << nlp::to_string(backend) << ": " << plan.message);
      REQUIRE(plan.success());
      check_solution(m, task, plan, o);
      CHECK(plan.max_flow_ratio > 0.8 * o.flow_fraction);  // the pumps, not the cylinders, set the pace
      CHECK(plan.min_clearance >= -1e-9);
    }
  }
  // Without the flow rows the same carry asks for more than the pumps deliver.
  TransferOptions off = o;
  off.flow_limits = false;
  const TransferPlan fast = global::plan_transfer(m, carry_task(m), nlp::Backend::ipopt, off);
  REQUIRE(fast.success());
  CHECK(fast.max_flow_ratio > 1.0);
}

TEST_CASE("transfer: ground clearance derivatives against finite differences", "[transfer][ground][derivatives]") {
  const Model& m = test::default_model();
  TransferTask task = carry_task(m);
  add_ground(task, global::GroundContact::start);
  task.ground.terrain.surface = Polynomial{0.1, -0.02, 0.003};  // curved, so z_surf'' enters
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> psi(-0.12, 0.12);
  int in_trench = 0;
  for (const Eigen::Vector4d& q_theta : test::random_joint_angles(300, 11, 0.02)) {
    Eigen::Vector4d q = m.cylinder_lengths(q_theta);
    q(0) = psi(rng);  // across the trench's fade
    for (global::BucketPoint p : {global::BucketPoint::tip, global::BucketPoint::heel}) {
      global::GroundClearance c;
      REQUIRE(task.ground.clearance(m, q, p, 2, c));
      const auto value = [&](const Eigen::Vector4d& y) {
        global::GroundClearance v;
        task.ground.clearance(m, y, p, 0, v);
        return v.value;
      };
      const auto grad = [&](const Eigen::Vector4d& y) {
        global::GroundClearance v;
        task.ground.clearance(m, y, p, 1, v);
        return Eigen::Vector4d(v.gradient);
      };
      // Skip points within a step of a trench kink or of the region's ends (h is only
      // piecewise smooth there).
      const ChainPose<double> pose = chain_pose(m.geometry(), m.joint_angles(q));
      const double x = (p == global::BucketPoint::tip ? pose.tip : pose.heel)(0);
      bool near_kink = std::abs(std::abs(q(0)) - 0.1) < 1e-3;
      for (const Eigen::Vector2d& k : task.ground.trench) near_kink = near_kink || std::abs(x - k(0)) < 1e-3;
      for (double e : {4.5, 9.5}) near_kink = near_kink || std::abs(x - e) < 1e-3;
      if (near_kink) continue;
      if (x < 9.0 && x > 6.9 && std::abs(q(0)) < 0.1) ++in_trench;
      CHECK(test::max_relative_error(c.gradient, test::gradient(value, q)) < 1e-6);
      CHECK(test::max_relative_error(c.hessian, test::jacobian(grad, q)) < 1e-5);
    }
  }
  CHECK(in_trench > 5);
}

TEST_CASE("transfer: the pure force cost has a finite optimal duration", "[transfer][solve]") {
  // Holding the load costs ≈ T ½ GᵀWG, moving it ≈ 1/T³: J(T) has an interior minimum even
  // without a time weight, and a time weight shortens it.
  const Model& m = test::default_model();
  TransferTask task = approach_task(m);
  task.qdot_end.setZero();
  TransferOptions o;
  o.time_weight = 0.0;
  const TransferPlan slow = global::plan_transfer(m, task, nlp::Backend::nlopt, o);
  REQUIRE(slow.success());
  CHECK(slow.duration > 2.0);
  CHECK(slow.duration < 0.5 * o.max_duration);
  o.time_weight = 0.1;
  const TransferPlan fast = global::plan_transfer(m, task, nlp::Backend::nlopt, o);
  REQUIRE(fast.success());
  CHECK(fast.duration < slow.duration);
  CHECK(fast.force_cost >= slow.force_cost * (1.0 - 1e-6));
}

TEST_CASE("transfer: bad inputs throw at set-up", "[transfer][errors]") {
  const Model& m = test::default_model();
  TransferTask t = approach_task(m);
  t.q_start(2) = 5.0;  // arm beyond its stroke
  CHECK_THROWS_WITH(TransferProblem(m, t), Catch::Contains("start q_L is outside"));
  t = approach_task(m);
  t.qdot_end(1) = 1.0;  // boom faster than its limit
  CHECK_THROWS_WITH(TransferProblem(m, t), Catch::Contains("velocity limits"));
  t = approach_task(m);
  t.q_end(0) = std::nan("");
  CHECK_THROWS_WITH(TransferProblem(m, t), Catch::Contains("finite"));
  t = carry_task(m);
  t.theta_min = 3.0;  // above the start's bucket angle
  CHECK_THROWS_WITH(TransferProblem(m, t), Catch::Contains("eq. (9)"));
  t = approach_task(m);
  t.qdot_end << 0.0, 0.25, 0.3, 0.0;  // boom and arm within their speed limits, beyond pump 2
  CHECK_THROWS_WITH(TransferProblem(m, t), Catch::Contains("pump flow limits"));
  TransferOptions o;
  o.quadrature_nodes = 1;
  CHECK_THROWS_WITH(TransferProblem(m, approach_task(m), o), Catch::Contains("quadrature_nodes"));
  o = TransferOptions{};
  o.flow_fraction = 0.0;
  CHECK_THROWS_WITH(TransferProblem(m, approach_task(m), o), Catch::Contains("flow_fraction"));
  t = carry_task(m);
  add_ground(t, global::GroundContact::start);
  std::swap(t.ground.trench.front(), t.ground.trench.back());
  CHECK_THROWS_WITH(TransferProblem(m, t), Catch::Contains("decreasing x"));
}

TEST_CASE("transfer: a failing solve is a status, not an exception", "[transfer][errors]") {
  const Model& m = test::default_model();
  TransferOptions o;
  o.solver.max_iterations = 1;
  TransferPlan plan;
  REQUIRE_NOTHROW(plan = global::plan_transfer(m, approach_task(m), nlp::Backend::ipopt, o));
  CHECK_FALSE(plan.success());
  CHECK(plan.curve.duration() > 0.0);  // the last iterate is still a valid curve
}
