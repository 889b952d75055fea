#include "sim/loop_fixture.hpp"
#include "support/finite_diff.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/estimation/momentum_observer.hpp>

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

/// A swinging, lifting and curling motion over 2 s (rest to rest), away from the strokes' ends.
test::CosineWaypoints moving_reference(const Model& m) {
  test::CosineWaypoints ref;
  ref.poses = {test::pose_at(m, 6.0, 2.0, 1.2, 0.0), test::pose_at(m, 8.0, 1.0, 2.0, 0.6),
               test::pose_at(m, 6.5, 3.0, 2.6, 0.2)};
  ref.segment_time = 1.0;
  return ref;
}

/// A plant whose only disturbance is the injected one (no friction, soil, payload or pump limits).
PlantOptions injected_only() {
  PlantOptions o;
  o.friction = o.soil = o.payload = o.terrain_cut = o.pump_limits = false;
  return o;
}

/// Max over samples with t >= t_from of |Delta_hat_j - Delta_j| / scale_j.
double worst_relative_error(const test::LoopResult& r, double t_from, const Eigen::Vector4d& scale) {
  double worst = 0.0;
  for (size_t k = 0; k < r.time.size(); ++k) {
    if (r.time[k] < t_from || k == 0) continue;
    // The estimate at t_k describes the step that ended at t_k: compare with that step's Delta.
    const Eigen::Vector4d e = (r.estimate[k] - r.truth[k - 1]).cwiseAbs().cwiseQuotient(scale);
    worst = std::max(worst, e.maxCoeff());
  }
  return worst;
}

}  // namespace

TEST_CASE("the observer converges to a constant disturbance while the machine moves", "[observer]") {
  const Model& m = default_model();
  const test::CosineWaypoints ref = moving_reference(m);
  PlantOptions o = injected_only();
  o.external.constant = Eigen::Vector4d(2e3, -3e4, 1.5e4, 4e3);
  Plant plant(m, o, ref.poses.front());
  MomentumObserver observer(m);  // K_E = 50/s
  FeedbackLinearizingPid pid(m);
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, ref.duration(), false, true);
  REQUIRE(r.failed_steps == 0);
  CHECK(r.joint_max > 0.0);
  const double tau = 1.0 / 50.0;
  const Eigen::Vector4d scale = o.external.constant.cwiseAbs();
  const double after_5tau = worst_relative_error(r, 5.0 * tau, scale);
  const double after_10tau = worst_relative_error(r, 10.0 * tau, scale);
  CHECK(after_5tau <= 0.05);    // e^-5 ≈ 0.7 %: measured ≈ 0.7 %
  CHECK(after_10tau <= 1e-3);   // and then it settles on Delta (measured ≈ 5e-5)
  // The machine really moved: the momentum changed a lot while Delta_hat stayed on Delta.
  CHECK((r.state.back().head<4>() - r.state.front().head<4>()).norm() > 0.5);
}

TEST_CASE("the observer follows a slowly varying disturbance (period 4 s >> 1/K_E)", "[observer]") {
  const Model& m = default_model();
  const test::CosineWaypoints ref = moving_reference(m);
  PlantOptions o = injected_only();
  o.external.constant = Eigen::Vector4d(0.0, -2e4, 0.0, 0.0);
  o.external.sine_amplitude = Eigen::Vector4d(3e3, 4e4, 2e4, 5e3);
  o.external.sine_period = 4.0;
  o.external.sine_phase = Eigen::Vector4d(0.0, 1.0, 2.0, 3.0);
  Plant plant(m, o, ref.poses.front());
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m);
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, ref.duration(), false, true);
  REQUIRE(r.failed_steps == 0);
  // First-order lag of a sinusoid: |error| ≈ A w tau / sqrt(1 + (w tau)²) ≈ 3.1 % of A.
  const double worst = worst_relative_error(r, 5.0 / 50.0, o.external.sine_amplitude);
  CHECK(worst <= 0.05);
  CHECK(worst >= 0.02);  // the lag is there, as a low pass predicts (measured 3.0 %, theory 3.1 %)
}

TEST_CASE("the estimation error is first order with time constant 1/K_E per joint", "[observer]") {
  const Model& m = default_model();
  const test::CosineWaypoints ref = moving_reference(m);
  PlantOptions o = injected_only();
  const double t_step = 0.4;
  o.external.step_value = Eigen::Vector4d(1e3, 2e4, -1e4, 3e3);
  o.external.step_time = t_step;
  Plant plant(m, o, ref.poses.front());
  MomentumObserver::Options oo;
  oo.gain = Eigen::Vector4d(20.0, 40.0, 60.0, 80.0);
  MomentumObserver observer(m, oo);
  FeedbackLinearizingPid pid(m);
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, 1.0, false, true);
  REQUIRE(r.failed_steps == 0);
  for (int j = 0; j < 4; ++j) {
    const double K = oo.gain(j), D = o.external.step_value(j);
    // Before the step the estimate is zero up to the O(dt²) residual of the trapezoid rule on
    // the moving machine's samples (measured ≈ 2e-6 of the step).
    double before = 0.0;
    for (size_t k = 0; k < r.time.size() && r.time[k] < t_step; ++k) before = std::max(before, std::abs(r.estimate[k](j)));
    CHECK(before < 1e-5 * std::abs(D));
    // Least-squares slope of log(error) over three time constants: −K.
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    int n = 0;
    double at_tau = 0.0;
    for (size_t k = 0; k < r.time.size(); ++k) {
      const double s = r.time[k] - t_step;
      if (s <= 0.0 || s > 3.0 / K) continue;
      const double e = (D - r.estimate[k](j)) / D;
      REQUIRE(e > 0.0);
      sx += s;
      sy += std::log(e);
      sxx += s * s;
      sxy += s * std::log(e);
      ++n;
      if (std::abs(s - 1.0 / K) < 0.5e-3) at_tau = r.estimate[k](j) / D;
    }
    const double slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    CHECK(-1.0 / slope == Approx(1.0 / K).epsilon(0.02));
    CHECK(at_tau == Approx(1.0 - std::exp(-1.0)).margin(0.02));
  }
}

TEST_CASE("the observer estimates friction and soil while digging", "[observer]") {
  const Model& m = default_model();
  test::CosineWaypoints ref;
  ref.poses = {test::pose_at(m, 8.0, 0.3, 1.3), test::pose_at(m, 7.5, -0.5, 1.6), test::pose_at(m, 6.0, -0.5, 2.2),
               test::pose_at(m, 5.3, 0.5, 2.95)};
  ref.segment_time = 1.5;
  PlantOptions o;
  o.payload = false;  // the soil's mass would enter Delta_hat (the observer runs the nominal model)
  Plant plant(m, o, ref.poses.front());
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m);
  const test::LoopResult r = test::run_closed_loop(plant, observer, pid, ref, ref.duration(), true, true);
  REQUIRE(r.failed_steps == 0);
  double err2 = 0.0, truth2 = 0.0;
  for (size_t k = 1; k < r.time.size(); ++k) {
    err2 += (r.estimate[k] - r.truth[k - 1]).squaredNorm();
    truth2 += r.truth[k - 1].squaredNorm();
  }
  const double relative_rms = std::sqrt(err2 / truth2);
  CHECK(relative_rms < 0.1);  // measured ≈ 4 %: the FEE force varies fast while the tip enters the soil
  CHECK(std::sqrt(truth2 / double(r.time.size())) > 1e4);
}

TEST_CASE("Delta_L_hat = J_L^T Delta_hat", "[observer]") {
  const Model& m = default_model();
  MomentumObserver observer(m);
  std::mt19937 rng(3);
  for (const Eigen::Vector4d& q : test::random_joint_angles(20, 4, 1e-2)) {
    const Eigen::Vector4d delta = 1e4 * test::random_velocity(rng, 1.0);
    observer.reset(q, Eigen::Vector4d::Zero(), 0.0, delta);
    CHECK(observer.estimate().isApprox(delta, 1e-12));
    const Eigen::Vector4d q_L = m.cylinder_lengths(q);
    const Eigen::Vector4d d_L = observer.estimate_cylinder(q_L);
    CHECK(d_L.isApprox(observer.estimate_cylinder_at_angles(q), 1e-9));
    // Virtual work: Delta_L . dq_L = Delta . dq_theta for any motion.
    const Eigen::Vector4d qd = test::random_velocity(rng, 0.5);
    const Eigen::Vector4d qd_L = m.linkage().evaluate_angles(q).dL_dtheta.cwiseProduct(qd);
    CHECK(d_L.dot(qd_L) == Approx(delta.dot(qd)).epsilon(1e-10));
    // J_L = dq_theta/dq_L by finite differences of g_L.
    const Eigen::MatrixXd JL = test::jacobian([&](const Eigen::Vector4d& L) { return m.joint_angles(L); }, q_L);
    CHECK(test::max_relative_error(d_L, Eigen::Vector4d(JL.transpose() * delta)) < 1e-6);
  }
}

TEST_CASE("the observer keeps its estimate on bad input and starts from reset", "[observer]") {
  const Model& m = default_model();
  MomentumObserver observer(m);
  const Eigen::Vector4d q = test::pose_at(m, 6.0, 2.0, 1.2);
  const Eigen::Vector4d u = Eigen::Vector4d(0.0, -3e5, 1e5, 2e4);
  CHECK(observer.update(q, Eigen::Vector4d::Zero(), u, 1e-3) == ObserverStatus::not_initialized);
  CHECK_FALSE(observer.initialized());
  observer.reset(q, Eigen::Vector4d::Zero());
  CHECK(observer.estimate().isZero(0.0));
  CHECK(observer.update(q, Eigen::Vector4d::Zero(), u, 1e-3) == ObserverStatus::ok);
  const Eigen::Vector4d kept = observer.estimate();
  CHECK_FALSE(kept.isZero());  // u does not balance gravity here: the observer sees a "disturbance"
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Eigen::Vector4d bad = q;
  bad(1) = nan;
  CHECK(observer.update(bad, Eigen::Vector4d::Zero(), u, 1e-3) == ObserverStatus::not_finite);
  CHECK(observer.update(q, Eigen::Vector4d::Constant(nan), u, 1e-3) == ObserverStatus::not_finite);
  CHECK(observer.update(q, Eigen::Vector4d::Zero(), Eigen::Vector4d::Constant(nan), 1e-3) == ObserverStatus::not_finite);
  CHECK(observer.update(q, Eigen::Vector4d::Zero(), u, 0.0) == ObserverStatus::invalid_time_step);
  CHECK(observer.update(q, Eigen::Vector4d::Zero(), u, nan) == ObserverStatus::invalid_time_step);
  CHECK(observer.status() == ObserverStatus::invalid_time_step);
  CHECK(observer.estimate() == kept);
  // The state was not touched either: the next good update continues as if nothing happened.
  MomentumObserver twin(m);
  twin.reset(q, Eigen::Vector4d::Zero());
  twin.update(q, Eigen::Vector4d::Zero(), u, 1e-3);
  observer.update(q, Eigen::Vector4d::Zero(), u, 1e-3);
  twin.update(q, Eigen::Vector4d::Zero(), u, 1e-3);
  CHECK(observer.estimate() == twin.estimate());
  // Set-up misuse throws.
  MomentumObserver::Options o;
  o.gain(2) = 0.0;
  CHECK_THROWS_AS(MomentumObserver(m, o), excaplan::invalid_argument);
  CHECK_THROWS_AS(observer.reset(bad, Eigen::Vector4d::Zero()), excaplan::invalid_argument);
}

TEST_CASE("a holding machine without disturbance gives a zero estimate", "[observer]") {
  const Model& m = default_model();
  const Eigen::Vector4d q = test::pose_at(m, 7.0, 1.5, 1.8, 0.3);
  const Eigen::Vector4d u = m.joint_dynamics().gravity(q).cwiseQuotient(m.linkage().evaluate_angles(q).dL_dtheta);
  MomentumObserver observer(m);
  observer.reset(q, Eigen::Vector4d::Zero());
  for (int k = 0; k < 100; ++k) REQUIRE(observer.update(q, Eigen::Vector4d::Zero(), u, 1e-3) == ObserverStatus::ok);
  CHECK(observer.estimate().cwiseAbs().maxCoeff() < 1e-6);
}
