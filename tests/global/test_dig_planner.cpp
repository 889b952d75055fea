// Phase-2 (dig) planner on the shipped scenarios (docs/design.md, Scenarios), with every constraint
// re-evaluated from the model (not from the NLP), both back ends, weight insensitivity and bad
// inputs.

#include "excaplan/global/dig_planner.hpp"
#include "excaplan/trajectory/waypoint_timing.hpp"
#include "excaplan/nlp/check.hpp"
#include "global/global_fixtures.hpp"
#include "support/model_fixtures.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <utility>

using namespace excaplan;
using namespace excaplan::global;
using Catch::Matchers::Contains;

namespace {

constexpr double kShallow = -0.4, kDeep = -3.0;

using excaplan::test::flat;

// The dig's default 2 s wall-clock limit dropped: the plans end on their iteration budgets and
// tolerances only, so that a loaded machine or the sanitizers cannot turn one into max_time.
DigOptions untimed(DigOptions o = {}) {
  o.solver.max_time = std::numeric_limits<double>::infinity();
  return o;
}

// One plan per (target, back end), computed once for all test cases.
const DigPlan& scenario(double target, nlp::Backend backend) {
  static std::map<std::pair<double, int>, DigPlan> cache;
  const auto key = std::make_pair(target, int(backend));
  auto it = cache.find(key);
  if (it == cache.end())
    it = cache.emplace(key, plan_dig(test::default_model(), flat(target), 0.0, backend, untimed())).first;
  return it->second;
}

struct Pose {
  Eigen::Vector2d tip, heel;
  double theta = 0.0;
};

// Tip, heel and bucket angle straight from the model's linkage and chain.
Pose pose_of(const Model& model, const Eigen::Vector3d& L) {
  const Eigen::Vector4d q = model.joint_angles(Eigen::Vector4d(0.0, L(0), L(1), L(2)));
  const ChainPose<double> c = chain_pose(model.geometry(), q);
  return {c.tip, c.heel, c.link_angle(2)};
}

double cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a(0) * b(1) - a(1) * b(0); }

// Area between the surface and the path, written out independently of env/.
double swept_volume_of(const Model& model, const Terrain& t, const std::vector<Pose>& p) {
  double trapezoids = 0.0;
  for (size_t k = 1; k < p.size(); ++k)
    trapezoids += 0.5 * (p[k].tip(1) + p[k - 1].tip(1)) * (p[k - 1].tip(0) - p[k].tip(0));
  return model.geometry().bucket_width * (t.surface.integral(p.back().tip(0), p.front().tip(0)) - trapezoids);
}

// Every constraint of section III-A (docs/design.md) on the plan, from the model.
void check_constraints(const DigPlan& plan, const Terrain& t, const DigOptions& o = {}) {
  const Model& model = test::default_model();
  const Limits& lim = model.limits();
  const int n = o.segments;
  REQUIRE(int(plan.L.size()) == n + 1);
  REQUIRE(int(plan.tip.size()) == n + 1);
  const double tol = 1e-6;
  std::vector<Pose> p;
  for (int k = 0; k <= n; ++k) {
    for (int c = 0; c < 3; ++c) {
      CHECK(plan.L[size_t(k)](c) >= lim.cylinder_length_min(c) - tol);
      CHECK(plan.L[size_t(k)](c) <= lim.cylinder_length_max(c) + tol);
    }
    p.push_back(pose_of(model, plan.L[size_t(k)]));
    CHECK((plan.tip[size_t(k)].head<2>() - p.back().tip).norm() < 1e-9);
    CHECK(plan.tip[size_t(k)](2) == Approx(p.back().theta).margin(1e-9));
  }
  const double ell = (p[0].heel - p[0].tip).norm();
  for (int k = 0; k <= n; ++k) {
    INFO("waypoint " << k);
    const Eigen::Vector2d& E = p[size_t(k)].tip;
    CHECK(E(0) >= t.x_min - tol);
    CHECK(E(0) <= t.x_max + tol);
    CHECK(E(1) <= t.surface_height(E(0)) + tol);
    CHECK(E(1) >= t.target_height(E(0)) - tol);
    if (k == 0 || k == n) CHECK(std::abs(E(1) - t.surface_height(E(0))) < tol);
    CHECK(p[size_t(k)].theta <= M_PI + tol);
    if (k > 0) {
      CHECK(E(0) < p[size_t(k - 1)].tip(0));                            // toward the cabin
      CHECK(p[size_t(k)].theta >= p[size_t(k - 1)].theta - tol);       // never uncurls
    }
    if (k < n) {
      // Clearance angle from the bucket triangle: bottom line T → H against −(E_{k+1} − E_k).
      const Eigen::Vector2d b = E - p[size_t(k + 1)].tip, u = p[size_t(k)].heel - E;
      const double alpha = std::atan2(cross(b, u), b.dot(u));
      CHECK(alpha >= o.clearance_min - 1e-4);
      CHECK(std::abs(u.norm() - ell) < 1e-9);
    }
    // The heel on or above every segment line cut so far.
    for (int j = 1; j <= k; ++j) {
      const Eigen::Vector2d d = p[size_t(j)].tip - p[size_t(j - 1)].tip;
      const double s = cross(p[size_t(k)].heel - p[size_t(j - 1)].tip, d) / d.norm();
      INFO("heel of " << k << " against segment " << j);
      CHECK(s >= -1e-5);
    }
  }
  const double swept = swept_volume_of(model, t, p);
  const BucketCapacity& cap = model.parameters().bucket_capacity;
  const double capacity = bucket_capacity(cap, p.back().theta);
  CHECK(plan.swept_volume == Approx(swept).margin(1e-9));
  CHECK(plan.capacity == Approx(capacity).margin(1e-9));
  // The epigraph variable is the min at the solution.
  CHECK(plan.volume == Approx(std::min(swept, capacity)).margin(1e-5));
  CHECK(plan.violation < 1e-6);
}

// Length of x over which the tip path lies within `band` of the depth z_cut (below z_cut + band).
double span_near(const DigPlan& plan, double z_cut, double band) {
  const double thr = z_cut + band;
  double span = 0.0;
  for (size_t k = 1; k < plan.tip.size(); ++k) {
    const double x0 = plan.tip[k - 1](0), z0 = plan.tip[k - 1](1), x1 = plan.tip[k](0), z1 = plan.tip[k](1);
    if (z0 <= thr && z1 <= thr) {
      span += x0 - x1;
    } else if (z0 <= thr || z1 <= thr) {
      const double xc = x0 + (thr - z0) / (z1 - z0) * (x1 - x0);
      span += z0 <= thr ? x0 - xc : xc - x1;
    }
  }
  return span;
}

double deepest(const DigPlan& plan) {
  double z = 0.0;
  for (const auto& e : plan.tip) z = std::min(z, e(1));
  return z;
}

const double kVmax = 1.27;

}  // namespace

TEST_CASE("dig plan: shallow scenario grades along the target and fills the bucket", "[dig][scenario]") {
  for (nlp::Backend b : {nlp::Backend::ipopt, nlp::Backend::nlopt}) {
    INFO("back end " << b);
    const DigPlan& plan = scenario(kShallow, b);
    INFO(plan.message);
    REQUIRE(plan.success());
    check_constraints(plan, flat(kShallow));
    CHECK(plan.volume >= 0.999 * kVmax);
    CHECK(deepest(plan) == Approx(kShallow).margin(1e-4));
    // Grading-like: on the target for most of the cut (the volume allows ~2.3 m at 0.4 m depth
    // with the ramps included; see the design notes in dig_problem.hpp).
    // "A long span" is bounded by the bucket, not by the NLP: V ≤ V_cap = 1.27 m³ over the
    // 1.4 m width is 0.91 m² of cross-section; at 0.4 m that is 2.27 m of cut with vertical
    // ends, and the dive and the rise (clearance angle ≥ 5°, θ non-decreasing) take ≈ 0.2 m²
    // of it, leaving ≈ 1.8–1.9 m on the target. A longer span would sweep more than the bucket
    // holds, which the travel term (any w_d > 0) rightly refuses; the reach (x ∈ [4.5, 9.5])
    // and w_v (1…100, design notes in dig_problem.hpp) do not change it.
    CHECK(span_near(plan, kShallow, 0.05) >= 1.8);
    CHECK(plan.tip.front()(0) - plan.tip.back()(0) >= 2.3);
  }
}

TEST_CASE("dig plan: deep scenario is a shorter, deeper scoop that fills the bucket", "[dig][scenario]") {
  for (nlp::Backend b : {nlp::Backend::ipopt, nlp::Backend::nlopt}) {
    INFO("back end " << b);
    const DigPlan& plan = scenario(kDeep, b);
    INFO(plan.message);
    REQUIRE(plan.success());
    check_constraints(plan, flat(kDeep));
    CHECK(plan.volume >= 0.95 * kVmax);
    CHECK(deepest(plan) > kDeep + 1.0);   // does not reach the target
    CHECK(deepest(plan) < kShallow - 0.1);  // deeper than the shallow cut
    const DigPlan& shallow = scenario(kShallow, b);
    CHECK(plan.tip.front()(0) - plan.tip.back()(0) < shallow.tip.front()(0) - shallow.tip.back()(0));
  }
}

TEST_CASE("dig plan: Ipopt and NLopt agree", "[dig][scenario]") {
  for (double target : {kShallow, kDeep}) {
    const DigPlan& a = scenario(target, nlp::Backend::ipopt);
    const DigPlan& b = scenario(target, nlp::Backend::nlopt);
    REQUIRE(a.success());
    REQUIRE(b.success());
    CHECK(std::abs(a.volume - b.volume) <= 0.02 * a.volume);
    CHECK(b.objective == Approx(a.objective).epsilon(1e-3));
    CHECK(a.backend == "ipopt");
    CHECK(b.backend == "nlopt");
  }
}

TEST_CASE("dig plan: derivatives at the solution", "[dig][scenario]") {
  const DigPlan& plan = scenario(kDeep, nlp::Backend::ipopt);
  DigProblem p(test::default_model(), flat(kDeep), 0.0, DigOptions{});
  const nlp::DerivativeCheck d = nlp::check_derivatives(p, plan.x);
  REQUIRE(d.evaluated);
  CHECK(d.gradient_error < 1e-8);
  CHECK(d.jacobian_error < 1e-5);
  CHECK(d.hessian_error < 1e-4);  // V_cap's second derivative jumps at θ_full, where θ_n₂ ends
  // Every heel line (docs/design.md, section III-A) holds although the first solve screened them.
  CHECK(plan.family_violation[size_t(DigConstraint::heel)] < 1e-6);
  CHECK(plan.solves >= 1);
}

TEST_CASE("dig plan: the plan does not depend on w_v once the bucket fills", "[dig][weights]") {
  const DigPlan& reference = scenario(kShallow, nlp::Backend::ipopt);
  for (double w_v : {1.0, 100.0}) {
    DigOptions o = untimed();
    o.w_v = w_v;
    const DigPlan plan = plan_dig(test::default_model(), flat(kShallow), 0.0, nlp::Backend::ipopt, o);
    INFO("w_v " << w_v << ": " << plan.message);
    REQUIRE(plan.success());
    CHECK(plan.volume == Approx(reference.volume).epsilon(1e-3));
    CHECK(plan.travel == Approx(reference.travel).epsilon(0.01));
    for (size_t k = 0; k < plan.tip.size(); ++k) {
      CHECK((plan.tip[k].head<2>() - reference.tip[k].head<2>()).norm() < 0.01);
      CHECK(std::abs(plan.tip[k](2) - reference.tip[k](2)) < 0.01);
    }
  }
}

TEST_CASE("dig plan: the travel term does not depend on n2", "[dig][weights]") {
  const DigPlan& reference = scenario(kDeep, nlp::Backend::ipopt);
  DigOptions o = untimed();
  o.segments = 10;
  const DigPlan plan = plan_dig(test::default_model(), flat(kDeep), 0.0, nlp::Backend::ipopt, o);
  REQUIRE(plan.success());
  check_constraints(plan, flat(kDeep), o);
  CHECK(plan.volume == Approx(reference.volume).epsilon(1e-3));
  CHECK(plan.travel == Approx(reference.travel).epsilon(0.05));
  CHECK(plan.objective == Approx(reference.objective).epsilon(1e-3));
}

TEST_CASE("dig plan: heel against the current segment only sinks; screening re-solves", "[dig]") {
  const Model& model = test::default_model();
  // docs/design.md, section III-A: checking only the segment just cut lets the heel sink into the
  // soil behind a curved cut, ~16 cm below the target in the shallow case.
  DigOptions current_only = untimed();
  current_only.heel_lines = 1;
  current_only.heel_screen = 0;
  const DigPlan sunk = plan_dig(model, flat(kShallow), 0.0, nlp::Backend::ipopt, current_only);
  REQUIRE(sunk.success());
  double lowest_heel = 0.0;
  for (const Eigen::Vector3d& L : sunk.L) lowest_heel = std::min(lowest_heel, pose_of(model, L).heel(1));
  CHECK(lowest_heel < kShallow - 0.1);
  // The same relaxation as a screen: the full set is checked and the plan re-solved.
  DigOptions screened = untimed();
  screened.heel_screen = 1;
  const DigPlan plan = plan_dig(model, flat(kShallow), 0.0, nlp::Backend::ipopt, screened);
  REQUIRE(plan.success());
  CHECK(plan.solves == 2);
  check_constraints(plan, flat(kShallow));
  CHECK(plan.objective == Approx(scenario(kShallow, nlp::Backend::ipopt).objective).epsilon(1e-4));
}

TEST_CASE("dig plan: a sloped surface and a curved target", "[dig]") {
  const Terrain t(Polynomial{0.3, -0.04}, Polynomial{-0.6, 0.0, -0.002}, 5.0, 9.5);
  const DigPlan plan = plan_dig(test::default_model(), t, 0.0, nlp::Backend::ipopt, untimed());
  INFO(plan.message);
  REQUIRE(plan.success());
  check_constraints(plan, t);
  CHECK(plan.volume >= 0.95 * kVmax);
}

TEST_CASE("dig plan: bounded tip steps, and a shape-preserving timing that keeps the path on a thin floor",
          "[dig]") {
  // A grading pass (the pass planner's case) over ground already cut to the floor in the
  // middle, soil left at both ends. The NLP sees the path at its waypoints only.
  const Model& model = test::default_model();
  const HeightField surface = HeightField::from_points(
      {{5.0, 0.0}, {6.6, 0.0}, {6.9, -0.15}, {8.1, -0.15}, {8.4, 0.0}, {10.0, 0.0}});
  const HeightField floor = HeightField::from_points({{5.0, -0.151}, {10.0, -0.151}});
  const Terrain t(surface, floor, 6.5, 8.5);
  const auto longest_step = [&](const DigPlan& plan) {
    double longest = 0.0;
    for (size_t k = 1; k < plan.L.size(); ++k)
      longest = std::max(longest, (pose_of(model, plan.L[k]).tip - pose_of(model, plan.L[k - 1]).tip).norm());
    return longest;
  };
  // The lowest tip of the timed spline through the waypoints (cylinder space), sampled finely.
  const auto lowest_between = [&](const DigPlan& plan, bool shape_preserving) {
    std::vector<Eigen::Vector4d> wp;
    for (const Eigen::Vector3d& L : plan.L) wp.emplace_back(0.0, L(0), L(1), L(2));
    WaypointTimingOptions timing;
    timing.shape_preserving = shape_preserving;
    const CubicSpline4 s = time_waypoints(wp, model.limits(), Eigen::Vector4d::Zero(), Eigen::Vector4d::Zero(), timing);
    CHECK(s.shape_preserving() == shape_preserving);
    double lowest = std::numeric_limits<double>::infinity();
    for (int i = 0; i <= 4000; ++i) {
      Eigen::Vector4d q, qd, qdd;
      s.evaluate(s.start_time() + s.duration() * i / 4000.0, q, qd, qdd);
      lowest = std::min(lowest, pose_of(model, q.tail<3>()).tip(1));
    }
    return lowest;
  };
  const DigPlan free = plan_dig(model, t, 0.0, nlp::Backend::ipopt, untimed());
  REQUIRE(free.success());
  DigOptions o = untimed();
  o.max_step = 0.12;  // shorter than the free plan's dive
  REQUIRE(longest_step(free) > 0.13);
  const DigPlan plan = plan_dig(model, t, 0.0, nlp::Backend::ipopt, o);
  INFO(plan.message);
  REQUIRE(plan.success());
  check_constraints(plan, t);
  CHECK(longest_step(plan) <= 0.12 + 1e-6);
  const double soil = model.geometry().bucket_width * (surface.integral(6.5, 8.5) - floor.integral(6.5, 8.5));
  CHECK(plan.volume >= 0.97 * soil);  // the bound costs no volume here
  // Through the free plan's waypoints the C² spline bends past the corner where the 15 cm dive
  // meets the floor (3.5 cm below it, measured); the shape-preserving one stays within 1 cm
  // (7 mm). With the steps bounded, both do (3 and 5 mm).
  const double c2 = lowest_between(free, false), monotone = lowest_between(free, true);
  INFO("lowest tip, free plan: C2 " << c2 << " m, shape-preserving " << monotone << " m, floor -0.151 m");
  CHECK(monotone >= -0.151 - 0.01);
  CHECK(c2 < monotone - 0.02);
  CHECK(lowest_between(plan, false) >= -0.151 - 0.01);
  CHECK(lowest_between(plan, true) >= -0.151 - 0.01);
}

TEST_CASE("dig plan: a rake bound keeps the heel from leading the tip", "[dig]") {
  const Model& model = test::default_model();
  const auto rake = [&](const Eigen::Vector3d& L) {
    const Pose p = pose_of(model, L);
    return std::atan2(p.heel(1) - p.tip(1), p.heel(0) - p.tip(0));
  };
  const auto largest_rake = [&](const DigPlan& plan) {
    double r = -M_PI;
    for (const Eigen::Vector3d& L : plan.L) r = std::max(r, rake(L));
    return r;
  };
  // A pass at the foot of a wall an earlier pass left: the free plan dives down its face with
  // the heel leading (measured 1.66 rad, 95°).
  const HeightField surface = HeightField::from_points({{5.0, -1.0}, {8.45, -1.0}, {8.6, 0.0}, {10.0, 0.0}});
  const HeightField floor = HeightField::from_points({{5.0, -1.01}, {10.0, -1.01}});
  const Terrain t(surface, floor, 7.0, 8.6);
  const DigPlan free = plan_dig(model, t, 0.0, nlp::Backend::ipopt, untimed());
  REQUIRE(free.success());
  const double bound = largest_rake(free) - 0.15;
  REQUIRE(bound > 1.0);
  DigOptions o = untimed();
  o.max_rake = bound;
  const DigPlan plan = plan_dig(model, t, 0.0, nlp::Backend::ipopt, o);
  INFO(plan.message << "; largest rake " << largest_rake(free) << " free, " << largest_rake(plan) << " bounded");
  REQUIRE(plan.success());
  check_constraints(plan, t);
  CHECK(largest_rake(plan) <= bound + 1e-6);
  // The price: a dive no steeper than the bound allows takes little of a face this steep
  // (measured 0.021 against 0.127 m³).
  CHECK(plan.volume < free.volume);
}

TEST_CASE("dig plan: bad inputs are named at set-up", "[dig][errors]") {
  const Model& model = test::default_model();
  // Target above the surface in the region.
  Terrain crossing = flat(-0.4);
  crossing.target = Polynomial{-1.0, 0.2};  // above z = 0 from x = 5 on
  REQUIRE_THROWS_WITH(plan_dig(model, crossing, 0.0, nlp::Backend::ipopt, untimed()), Contains("target above the surface"));
  // A region beyond reach.
  const Terrain far(Polynomial{0.0}, Polynomial{-0.4}, 11.0, 12.0);
  REQUIRE_THROWS_WITH(plan_dig(model, far, 0.0, nlp::Backend::ipopt, untimed()), Contains("cannot reach the surface"));
  // A malformed polynomial (set after construction, as a loader might).
  Terrain broken = flat(-0.4);
  REQUIRE_THROWS_WITH(Polynomial(Eigen::VectorXd(), "surface polynomial"), Contains("surface polynomial has no coefficients"));
  REQUIRE_THROWS_WITH(Terrain(Eigen::VectorXd::Constant(2, std::nan("")), Eigen::VectorXd::Zero(1), 4.5, 9.5),
                      Contains("surface polynomial has a non-finite coefficient"));
  broken.x_min = 9.5;
  broken.x_max = 4.5;
  REQUIRE_THROWS_WITH(plan_dig(model, broken, 0.0, nlp::Backend::ipopt, untimed()), Contains("x_min must be below x_max"));
  // Options and swing.
  DigOptions o = untimed();
  o.segments = 1;
  REQUIRE_THROWS_WITH(plan_dig(model, flat(-0.4), 0.0, nlp::Backend::ipopt, o), Contains("segments"));
  o = untimed();
  o.w_v = -1.0;
  REQUIRE_THROWS_WITH(plan_dig(model, flat(-0.4), 0.0, nlp::Backend::ipopt, o), Contains("w_v"));
  o = untimed();
  o.W_diag(1) = 0.0;
  REQUIRE_THROWS_WITH(plan_dig(model, flat(-0.4), 0.0, nlp::Backend::ipopt, o), Contains("W_diag"));
  REQUIRE_THROWS_WITH(plan_dig(model, flat(-0.4), 4.0, nlp::Backend::ipopt, untimed()), Contains("swing"));
}

TEST_CASE("dig plan: numerical failure is a status, not an exception", "[dig][errors]") {
  DigOptions o = untimed();
  o.solver.max_iterations = 2;
  o.heel_screen = 0;
  DigPlan plan;
  REQUIRE_NOTHROW(plan = plan_dig(test::default_model(), flat(-3.0), 0.0, nlp::Backend::ipopt, o));
  CHECK(plan.status == nlp::Status::max_iterations);
  CHECK_FALSE(plan.success());
  CHECK(plan.L.size() == 21);  // the last iterate is still reported
  CHECK_FALSE(plan.message.empty());
}
