// Phase-2 (dig) NLP: per-waypoint geometry against AutoDiff through the model, the line
// clearance rows, and every derivative of the NLP against central differences.

#include "excaplan/global/dig_initial_guess.hpp"
#include "excaplan/global/dig_problem.hpp"
#include "excaplan/global/dig_waypoint.hpp"
#include "excaplan/nlp/check.hpp"
#include "global/global_fixtures.hpp"
#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

#include <cmath>
#include <random>

using namespace excaplan;
using namespace excaplan::global;

namespace {

using Ad = Eigen::AutoDiffScalar<Eigen::Vector3d>;

// Tip, bucket angle and heel through the templated model, in AutoDiff with 3 directions.
Eigen::Matrix<Ad, 5, 1> features_ad(const Model& model, const Eigen::Vector3d& L) {
  Vector4<Ad> q_L;
  q_L(0) = Ad(0.0, Eigen::Vector3d::Zero());
  for (int j = 0; j < 3; ++j) q_L(j + 1) = Ad(L(j), Eigen::Vector3d::Unit(j));
  const Vector4<Ad> q = model.linkage().joint_angles(q_L);
  const ChainPose<Ad> p = chain_pose(model.geometry(), q);
  Eigen::Matrix<Ad, 5, 1> y;
  y << p.tip(0), p.tip(1), p.link_angle(2), p.heel(0), p.heel(1);
  return y;
}

using excaplan::test::flat;

Eigen::VectorXd random_point(const DigProblem& p, std::mt19937& rng) {
  const Limits& lim = p.model().limits();
  Eigen::VectorXd x(p.num_variables());
  for (int k = 0; k < p.num_waypoints(); ++k)
    for (int c = 0; c < 3; ++c)
      x(3 * k + c) = std::uniform_real_distribution<double>(lim.cylinder_length_min(c) + 1e-3,
                                                            lim.cylinder_length_max(c) - 1e-3)(rng);
  x(p.volume_index()) = std::uniform_real_distribution<double>(0.1, 1.2)(rng);
  return x;
}

}  // namespace

TEST_CASE("dig waypoint: features and Jacobian equal AutoDiff through the model", "[dig]") {
  const Model& model = test::default_model();
  for (const Eigen::Vector4d& q_L : test::random_cylinder_lengths(20, 7u, 1e-3)) {
    const Eigen::Vector3d L = q_L.tail<3>();
    DigWaypoint w;
    REQUIRE(evaluate_dig_waypoint(model, 0.3, L, w));
    const Eigen::Matrix<Ad, 5, 1> y = features_ad(model, L);
    for (int m = 0; m < 5; ++m) {
      CHECK(w.y(m) == Approx(y(m).value()).margin(1e-12));
      CHECK((w.jacobian.row(m).transpose() - y(m).derivatives()).cwiseAbs().maxCoeff() < 1e-10);
    }
    // Second derivatives against central differences of the analytic Jacobian.
    for (int m = 0; m < 5; ++m) {
      const Eigen::MatrixXd fd = test::jacobian(
          [&](const Eigen::Vector3d& l) {
            DigWaypoint v;
            evaluate_dig_waypoint(model, 0.3, l, v);
            return Eigen::Vector3d(v.jacobian.row(m).transpose());
          },
          L);
      CHECK(test::max_relative_error(w.hessian[size_t(m)], fd) < 1e-7);
      CHECK((w.hessian[size_t(m)] - w.hessian[size_t(m)].transpose()).cwiseAbs().maxCoeff() < 1e-12);
    }
  }
}

TEST_CASE("line_clearance: value is |d| (signed distance - kappa), derivatives exact", "[dig]") {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 20; ++i) {
    Eigen::Matrix<double, 6, 1> v;
    for (int j = 0; j < 6; ++j) v(j) = u(rng);
    const double kappa = i % 2 == 0 ? 0.0 : 0.074;
    LineClearance c;
    line_clearance(v.head<2>(), v.segment<2>(2), v.tail<2>(), kappa, 2, c);
    const Eigen::Vector2d d = v.tail<2>() - v.segment<2>(2), w = v.head<2>() - v.segment<2>(2);
    const double distance = (w(0) * d(1) - w(1) * d(0)) / d.norm();
    CHECK(c.value == Approx(d.norm() * (distance - kappa)).margin(1e-12));
    auto value = [&](const Eigen::Matrix<double, 6, 1>& a) {
      LineClearance o;
      line_clearance(a.head<2>(), a.segment<2>(2), a.tail<2>(), kappa, 0, o);
      return o.value;
    };
    auto gradient = [&](const Eigen::Matrix<double, 6, 1>& a) {
      LineClearance o;
      line_clearance(a.head<2>(), a.segment<2>(2), a.tail<2>(), kappa, 1, o);
      return Eigen::Matrix<double, 6, 1>(o.gradient);
    };
    CHECK(test::max_relative_error(c.gradient, test::gradient(value, v)) < 1e-9);
    CHECK(test::max_relative_error(c.hessian, test::jacobian(gradient, v)) < 1e-8);
  }
  // Above a line running toward the cabin (−x) is positive.
  LineClearance c;
  line_clearance(Eigen::Vector2d(0.5, 0.1), Eigen::Vector2d(1.0, 0.0), Eigen::Vector2d(0.0, 0.0), 0.0, 0, c);
  CHECK(c.value > 0.0);
}

TEST_CASE("dig problem: sizes, row families and sparsity", "[dig]") {
  const Model& model = test::default_model();
  DigOptions o;
  DigProblem p(model, flat(-0.4), 0.0, o);
  const int n = o.segments;
  CHECK(p.num_variables() == 3 * (n + 1) + 1);
  CHECK(p.row_count(DigConstraint::surface_ends) == 2);
  CHECK(p.row_count(DigConstraint::below_surface) == n - 1);
  CHECK(p.row_count(DigConstraint::above_target) == n - 1);
  CHECK(p.row_count(DigConstraint::x_decreasing) == n);
  CHECK(p.row_count(DigConstraint::theta_nondecreasing) == n);
  CHECK(p.row_count(DigConstraint::clearance) == n);
  CHECK(p.row_count(DigConstraint::heel) == n * (n + 1) / 2);  // every line already cut
  CHECK(p.row_count(DigConstraint::step_length) == 0);  // max_step = ∞: the paper's NLP
  CHECK(p.row_offset(DigConstraint::capacity) + 1 == p.num_constraints());
  // Sparse: each row touches at most three waypoints, the swept volume all of them.
  CHECK(p.jacobian_nonzeros() < p.num_constraints() * 10 + 3 * (n + 1));

  DigOptions window = o;
  window.heel_lines = 4;
  DigProblem q(model, flat(-0.4), 0.0, window);
  CHECK(q.row_count(DigConstraint::heel) == 4 * n - 6);

  // The bucket entering from the air: one row, the first heel's height above the surface, from
  // the chain's own heel (a sloped surface, so that the row reads it at the heel's x).
  CHECK(p.row_count(DigConstraint::entry_heel) == 0);
  {
    DigOptions entry = o;
    entry.entry_heel = true;
    const Polynomial slope{0.3, -0.05};
    DigProblem e(model, Terrain(slope, Polynomial{-0.6}, 4.5, 9.5), 0.0, entry);
    REQUIRE(e.row_count(DigConstraint::entry_heel) == 1);
    CHECK(e.num_constraints() == p.num_constraints() + 1);
    std::mt19937 rng(11u);
    const Eigen::VectorXd x = random_point(e, rng);
    Eigen::VectorXd g(e.num_constraints());
    REQUIRE(e.constraints(x, g));
    const Eigen::Vector4d q_L(0.0, x(0), x(1), x(2));
    const ChainPose<double> c = chain_pose(model.geometry(), model.joint_angles(q_L));
    CHECK(g(e.row_offset(DigConstraint::entry_heel)) == Approx(c.heel.y() - slope.value(c.heel.x())).margin(1e-12));
  }

  // Bounded steps: one row per segment, |E_k − E_{k−1}|² against the tip of the model itself.
  DigOptions bounded = o;
  bounded.max_step = 0.3;
  DigProblem b(model, flat(-0.4), 0.0, bounded);
  REQUIRE(b.row_count(DigConstraint::step_length) == n);
  CHECK(b.num_constraints() == p.num_constraints() + n);
  std::mt19937 rng(3u);
  const Eigen::VectorXd x = random_point(b, rng);
  Eigen::VectorXd g(b.num_constraints()), gl(b.num_constraints()), gu(b.num_constraints());
  Eigen::VectorXd xl(b.num_variables()), xu(b.num_variables());
  REQUIRE(b.constraints(x, g));
  b.bounds(xl, xu, gl, gu);
  const auto tip = [&](int k) {
    const Eigen::Vector4d q_L(0.0, x(3 * k), x(3 * k + 1), x(3 * k + 2));
    return Eigen::Vector2d(model.tip_pose_from_lengths(q_L).head<2>());
  };
  for (int k = 1; k <= n; ++k) {
    const int r = b.row_offset(DigConstraint::step_length) + k - 1;
    CHECK(g(r) == Approx((tip(k) - tip(k - 1)).squaredNorm()).epsilon(1e-12));
    CHECK(gu(r) == Approx(0.09));
  }

  // A rake bound: one row, on θ_0 (ρ falls as the bucket curls on this machine), whose bound is
  // the bucket angle at which the bottom's rake, from the chain itself, is max_rake.
  DigOptions raked = o;
  raked.max_rake = 80.0 * M_PI / 180.0;
  DigProblem rp(model, flat(-0.4), 0.0, raked);
  REQUIRE(rp.row_count(DigConstraint::rake_max) == 1);
  CHECK(p.row_count(DigConstraint::rake_max) == 0);
  CHECK(rp.num_constraints() == p.num_constraints() + 1);
  {
    Eigen::VectorXd rgl(rp.num_constraints()), rgu(rp.num_constraints());
    Eigen::VectorXd rxl(rp.num_variables()), rxu(rp.num_variables());
    rp.bounds(rxl, rxu, rgl, rgu);
    const int r = rp.row_offset(DigConstraint::rake_max);
    REQUIRE(std::isfinite(rgl(r)));
    CHECK(rgu(r) == nlp::infinity);
    const InverseKinematicsResult ik = model.inverse_kinematics(Eigen::Vector3d(7.0, -0.5, rgl(r)), 0.0);
    REQUIRE(ik.ok());
    const ChainPose<double> c = chain_pose(model.geometry(), ik.q_theta);
    CHECK(std::atan2(c.heel.y() - c.tip.y(), c.heel.x() - c.tip.x()) == Approx(raked.max_rake).epsilon(1e-9));
    Eigen::VectorXd rg(rp.num_constraints());
    const Eigen::VectorXd x = random_point(rp, rng);
    REQUIRE(rp.constraints(x, rg));
    CHECK(rg(r) == Approx(model.tip_pose_from_lengths(Eigen::Vector4d(0.0, x(0), x(1), x(2)))(2)).epsilon(1e-12));
  }

  DigOptions bad = o;
  bad.max_rake = 0.0;
  CHECK_THROWS_AS(DigProblem(model, flat(-0.4), 0.0, bad), excaplan::invalid_argument);
  bad = o;
  bad.max_step = 0.0;
  CHECK_THROWS_AS(DigProblem(model, flat(-0.4), 0.0, bad), excaplan::invalid_argument);
  bad.max_step = std::nan("");
  CHECK_THROWS_AS(DigProblem(model, flat(-0.4), 0.0, bad), excaplan::invalid_argument);
}

TEST_CASE("dig problem: gradient, Jacobian and Hessian against finite differences", "[dig]") {
  const Model& model = test::default_model();
  // A sloped surface and a curved target exercise the polynomial terms.
  const Terrain terrain(Polynomial{0.1, -0.02, 0.003}, Polynomial{-0.5, 0.0, -0.001}, 4.5, 9.5);
  for (int segments : {20, 7}) {
    DigOptions o;
    o.segments = segments;
    if (segments == 7) {  // the step, rake and entry rows too
      o.max_step = 0.4;
      o.max_rake = 1.3;
      o.entry_heel = true;
    }
    DigProblem p(model, terrain, 0.0, o);
    std::mt19937 rng(5u + unsigned(segments));
    for (int r = 0; r < 3; ++r) {
      const Eigen::VectorXd x = random_point(p, rng);
      Eigen::VectorXd lambda = Eigen::VectorXd::Zero(p.num_constraints());
      for (int i = 0; i < lambda.size(); ++i) lambda(i) = std::uniform_real_distribution<double>(-1.0, 1.0)(rng);
      const nlp::DerivativeCheck d = nlp::check_derivatives(p, x, lambda);
      INFO(d.message);
      REQUIRE(d.evaluated);
      CHECK(d.gradient_error < 1e-8);
      CHECK(d.jacobian_error < 1e-5);
      CHECK(d.hessian_error < 1e-5);
    }
    // Near the starting point (a dig, where the volume rows matter). The guess ends exactly at
    // θ_full, where V_cap (C¹, docs/design.md, Fig. 4) has a jump in its second derivative that
    // central differences straddle: uncurl the last waypoint a little first.
    DigGuess g = dig_initial_guess(p);
    g.x(3 * segments + 2) -= 2e-3;
    const nlp::DerivativeCheck d = nlp::check_derivatives(p, g.x);
    REQUIRE(d.evaluated);
    CHECK(d.gradient_error < 1e-8);
    CHECK(d.jacobian_error < 1e-5);
    CHECK(d.hessian_error < 1e-5);
  }
}

TEST_CASE("dig problem on height fields: gradient, Jacobian and Hessian against finite differences",
          "[dig][height_field]") {
  const Model& model = test::default_model();
  // The curves of the polynomial test sampled every 5 cm, and a trench target with a flat
  // floor: the rows see the height fields' cubics. The second derivative jumps at a knot (C¹
  // interpolant), which central differences straddle when a waypoint sits on one: the guess
  // starts at x_max, so the grid is shifted off it.
  const Polynomial ground{0.1, -0.02, 0.003}, curved{-0.5, 0.0, -0.001};
  const HeightField surface = HeightField::sample(ground, 2.013, 12.0, 0.05);
  const HeightField sampled_target = HeightField::sample(curved, 2.013, 12.0, 0.05);
  const HeightField trench = HeightField::from_points(
      {{2.0, 0.0}, {4.8, -0.1}, {5.6, -0.9}, {8.0, -1.0}, {8.9, -0.3}, {9.6, -0.05}, {12.0, -0.1}});
  DigOptions o;
  o.segments = 20;
  o.entry_heel = true;  // its row reads the surface's cubics at the heel
  std::mt19937 rng(17u);
  for (const HeightField* target : {&sampled_target, &trench}) {
    const Terrain terrain(surface, *target, 4.5, 9.5);
    DigProblem p(model, terrain, 0.0, o);
    for (int r = 0; r < 3; ++r) {
      const Eigen::VectorXd x = random_point(p, rng);
      Eigen::VectorXd lambda = Eigen::VectorXd::Zero(p.num_constraints());
      for (int i = 0; i < lambda.size(); ++i) lambda(i) = std::uniform_real_distribution<double>(-1.0, 1.0)(rng);
      const nlp::DerivativeCheck d = nlp::check_derivatives(p, x, lambda);
      INFO(d.message);
      REQUIRE(d.evaluated);
      CHECK(d.gradient_error < 1e-8);
      CHECK(d.jacobian_error < 1e-5);
      CHECK(d.hessian_error < 1e-5);
    }
  }
  // Near the starting point of the sampled polynomial terrain, as in the polynomial test (at
  // the trench's guess the Hessian error is 3e-5 with polynomial curves too).
  const Terrain terrain(surface, sampled_target, 4.5, 9.5);
  DigProblem p(model, terrain, 0.0, o);
  DigGuess g = dig_initial_guess(p);
  g.x(3 * o.segments + 2) -= 2e-3;  // off θ_full
  const nlp::DerivativeCheck d = nlp::check_derivatives(p, g.x);
  INFO(d.message);
  REQUIRE(d.evaluated);
  CHECK(d.gradient_error < 1e-8);
  CHECK(d.jacobian_error < 1e-5);
  CHECK(d.hessian_error < 1e-5);
  // The swept volume: the polynomial's within the interpolation error.
  DigProblem exact(model, Terrain(ground, curved, 4.5, 9.5), 0.0, o);
  CHECK(p.swept_volume(g.x) == Approx(exact.swept_volume(g.x)).epsilon(1e-5));
}

TEST_CASE("dig initial guess: feasible for both scenarios", "[dig]") {
  const Model& model = test::default_model();
  for (double target : {-0.4, -3.0}) {
    DigProblem p(model, flat(target), 0.0, DigOptions{});
    const DigGuess g = dig_initial_guess(p);
    CHECK(g.violation < 1e-6);
    CHECK(g.reach_max == Approx(9.5));
    CHECK(nlp::max_violation(p, g.x).max() < 1e-6);
  }
}
