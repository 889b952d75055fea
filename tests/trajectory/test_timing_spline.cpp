// Phase-2 timing: the C² cubic spline (interpolation, continuity, end conditions, derivatives),
// the timing rule and velocity limits, GlobalTrajectory stitching, and allocation-free sampling
// (this TU holds the executable's counting global allocator).
#include "support/allocation_counter.hpp"

#include "excaplan/trajectory/global_trajectory.hpp"
#include "excaplan/trajectory/waypoint_timing.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

using namespace excaplan;

namespace {

std::vector<Eigen::Vector4d> wavy_points(int n) {
  std::vector<Eigen::Vector4d> q;
  for (int k = 0; k <= n; ++k)
    q.emplace_back(0.1, 2.8 + 0.05 * std::sin(0.7 * k), 2.5 + 0.02 * k, 2.4 + 0.03 * k + 0.01 * std::cos(k));
  return q;
}

}  // namespace

TEST_CASE("spline: interpolates, is C2 and honours its end conditions", "[timing][spline]") {
  const std::vector<Eigen::Vector4d> q = wavy_points(8);
  std::vector<double> t{0.0, 0.3, 0.5, 1.1, 1.4, 2.0, 2.2, 2.9, 3.3};
  const Eigen::Vector4d v0(0.0, 0.1, -0.05, 0.02), v1(0.0, -0.02, 0.03, 0.0);
  const CubicSpline4 c = CubicSpline4::clamped(t, q, v0, v1);
  const CubicSpline4 n = CubicSpline4::natural(t, q);
  Eigen::Vector4d p, v, a, pl, vl, al, pr, vr, ar;
  for (std::size_t k = 0; k < t.size(); ++k) {
    c.evaluate(t[k], p, v, a);
    CHECK((p - q[k]).cwiseAbs().maxCoeff() < 1e-14);
    if (k > 0 && k + 1 < t.size()) {
      for (const CubicSpline4* s : {&c, &n}) {
        s->evaluate(t[k] - 1e-9, pl, vl, al);
        s->evaluate(t[k] + 1e-9, pr, vr, ar);
        CHECK((vl - vr).cwiseAbs().maxCoeff() < 1e-7);
        CHECK((al - ar).cwiseAbs().maxCoeff() < 1e-6);  // C²
      }
    }
  }
  c.evaluate(0.0, p, v, a);
  CHECK(v == v0);
  c.evaluate(3.3, p, v, a);
  CHECK(v == v1);
  n.evaluate(0.0, p, v, a);
  CHECK(a.cwiseAbs().maxCoeff() < 1e-10);
  n.evaluate(3.3, p, v, a);
  CHECK(a.cwiseAbs().maxCoeff() < 1e-10);
  // q̇ and q̈ are the derivatives of q and q̇.
  for (double s = 0.05; s < 3.3; s += 0.173) {
    const double h = 1e-6;
    c.evaluate(s, p, v, a);
    c.evaluate(s + h, pr, vr, ar);
    c.evaluate(s - h, pl, vl, al);
    CHECK(((pr - pl) / (2 * h) - v).cwiseAbs().maxCoeff() < 1e-7);
    CHECK(((vr - vl) / (2 * h) - a).cwiseAbs().maxCoeff() < 1e-5);
  }
  // Clamped outside its range.
  c.evaluate(-1.0, p, v, a);
  CHECK(p == q.front());
  c.evaluate(9.0, p, v, a);
  CHECK(p == q.back());
  CHECK_THROWS_WITH(CubicSpline4::natural({0.0, 0.0}, {q[0], q[1]}), Catch::Contains("increase"));
  CHECK_THROWS_WITH(CubicSpline4::natural({0.0}, {q[0]}), Catch::Contains("two knots"));
}

TEST_CASE("spline: the shape-preserving spline is C1, interpolates and never overshoots a coordinate",
          "[timing][spline]") {
  const std::vector<Eigen::Vector4d> q = wavy_points(8);
  std::vector<double> t{0.0, 0.3, 0.5, 1.1, 1.4, 2.0, 2.2, 2.9, 3.3};
  const Eigen::Vector4d v0(0.0, 0.1, 0.05, 0.02), v1(0.0, -0.02, 0.03, 0.0);
  const CubicSpline4 m = CubicSpline4::monotone(t, q, v0, v1);
  const CubicSpline4 c = CubicSpline4::clamped(t, q, v0, v1);
  CHECK(m.shape_preserving());
  CHECK_FALSE(c.shape_preserving());
  Eigen::Vector4d p, v, a, pl, vl, al, pr, vr, ar;
  m.evaluate(t.front(), p, v, a);
  CHECK(v == v0);
  m.evaluate(t.back(), p, v, a);
  CHECK(v == v1);
  double c2_overshoot = 0.0;
  for (std::size_t k = 0; k < t.size(); ++k) {
    m.evaluate(t[k], p, v, a);
    CHECK((p - q[k]).cwiseAbs().maxCoeff() < 1e-14);
    if (k > 0 && k + 1 < t.size()) {
      m.evaluate(t[k] - 1e-9, pl, vl, al);
      m.evaluate(t[k] + 1e-9, pr, vr, ar);
      CHECK((vl - vr).cwiseAbs().maxCoeff() < 1e-7);  // C¹ (not C²: no check on a)
      for (int i = 1; i < 4; ++i) {
        // A coordinate that turns at a knot stops there.
        const double d0 = q[k](i) - q[k - 1](i), d1 = q[k + 1](i) - q[k](i);
        if (d0 * d1 <= 0.0) CHECK(v(i) == 0.0);
      }
    }
    if (k == 0 || k + 2 >= t.size()) continue;  // the prescribed end velocities may overshoot
    // Between interior knots every coordinate stays within its two knots.
    for (int j = 1; j < 50; ++j) {
      const double tj = t[k] + (t[k + 1] - t[k]) * j / 50.0;
      m.evaluate(tj, p, v, a);
      Eigen::Vector4d pc;
      c.evaluate(tj, pc, v, a);
      for (int i = 1; i < 4; ++i) {
        const double lo = std::min(q[k](i), q[k + 1](i)), hi = std::max(q[k](i), q[k + 1](i));
        CHECK(p(i) >= lo - 1e-12);
        CHECK(p(i) <= hi + 1e-12);
        c2_overshoot = std::max(c2_overshoot, std::max(lo - pc(i), pc(i) - hi));
      }
    }
  }
  CHECK(c2_overshoot > 1e-3);  // the C² spline through the same knots does overshoot
  // Stretched, it stays shape-preserving with the same end velocities.
  const CubicSpline4 s = m.stretched(1.5);
  CHECK(s.shape_preserving());
  CHECK(s.duration() == Approx(1.5 * m.duration()));
  s.evaluate(s.end_time(), p, v, a);
  CHECK(v == v1);
  // The timing rule builds it when asked, and still meets the digging speed.
  WaypointTimingOptions o;
  o.shape_preserving = true;
  const Limits lim;
  const CubicSpline4 timed = time_waypoints(q, lim, Eigen::Vector4d::Zero(), Eigen::Vector4d::Zero(), o);
  CHECK(timed.shape_preserving());
  CHECK(timed.max_velocity_ratio(o.speed_factor * lim.velocity_min, o.speed_factor * lim.velocity_max) <= 1.0 + 1e-9);
}

TEST_CASE("timing: segment durations follow the velocity limits and the speed factor", "[timing]") {
  const Limits lim;
  WaypointTimingOptions o;
  o.speed_factor = 0.5;
  const std::vector<Eigen::Vector4d> q{Eigen::Vector4d(0, 2.8, 2.5, 2.4), Eigen::Vector4d(0, 2.7, 2.5, 2.4),
                                       Eigen::Vector4d(0, 2.7, 2.6, 2.45), Eigen::Vector4d(0, 2.7, 2.6, 2.45)};
  const std::vector<double> h = segment_durations(q, lim, o);
  REQUIRE(h.size() == 3);
  CHECK(h[0] == Approx(0.1 / (0.5 * 0.35)));  // boom retracting
  // Arm out by 0.1 m: its speed (0.1 / (0.5 · 0.4) s) or pump 2's flow, 0.020106 m² × 0.1 m
  // within flow_factor · 0.004333 m³/s, whichever is slower.
  CHECK(h[1] == Approx(std::max({0.1 / (0.5 * 0.4), 0.05 / (0.5 * 0.45), 0.020106 * 0.1 / (o.flow_factor * 0.004333)})));
  CHECK(h[2] == o.min_segment_duration);
  o.speed_factor = 0.0;
  CHECK_THROWS_WITH(segment_durations(q, lim, o), Catch::Contains("speed_factor"));
  o.speed_factor = 0.5;
  o.flow_factor = 1.5;
  CHECK_THROWS_WITH(segment_durations(q, lim, o), Catch::Contains("flow_factor"));
}

TEST_CASE("timing: the timed spline keeps the pump flows within flow_factor everywhere", "[timing][flow]") {
  // Boom and arm extending together share pump 2 (docs/design.md, eq. (10)): at the digging speed
  // factor alone they would ask for more than it delivers.
  const Limits lim;
  WaypointTimingOptions o;
  o.speed_factor = 0.9;
  std::vector<Eigen::Vector4d> q;
  for (int k = 0; k <= 20; ++k)
    q.emplace_back(0.0, 2.6 + 0.03 * k + 0.01 * std::sin(k), 2.6 + 0.04 * k, 2.0 + 0.02 * k * std::cos(0.3 * k));
  const Eigen::Vector4d v0(0.0, 0.02, 0.03, 0.0), v1(0.0, 0.0, 0.02, -0.01);
  for (double factor : {1.0, 0.8, 0.5}) {
    o.flow_factor = factor;
    const CubicSpline4 s = time_waypoints(q, lim, v0, v1, o);
    double worst = 0.0, velocity = 0.0;
    Eigen::Vector4d p, v, a;
    for (int j = 0; j <= 20000; ++j) {
      s.evaluate(s.duration() * j / 20000.0, p, v, a);
      // The exact flows, written out from eq. (10d).
      for (int i = 0; i < 2; ++i) {
        double f = 0.0;
        for (int c = 0; c < 4; ++c)
          f += v(c) > 0.0 ? lim.pump_area_extend(i, c) * v(c) : -lim.pump_area_retract(i, c) * v(c);
        worst = std::max(worst, f / lim.pump_flow_max(i));
      }
      velocity = std::max(velocity, detail::velocity_ratio(v, o.speed_factor * lim.velocity_min, o.speed_factor * lim.velocity_max));
    }
    INFO("flow_factor " << factor);
    CHECK(worst <= factor * (1.0 + 1e-6));
    CHECK(worst >= 0.97 * factor);  // the flow, not the velocity, sets the pace
    CHECK(velocity <= 1.0 + 1e-6);
    CHECK(s.max_flow_ratio(lim) == Approx(worst).epsilon(1e-4));
  }
}

TEST_CASE("timing: the timed spline respects the digging speed everywhere", "[timing]") {
  const Limits lim;
  const WaypointTimingOptions o;
  const std::vector<Eigen::Vector4d> q = wavy_points(20);
  const Eigen::Vector4d v0(0.0, 0.05, 0.05, 0.05), v1 = Eigen::Vector4d::Zero();
  const CubicSpline4 s = time_waypoints(q, lim, v0, v1, o);
  CHECK(s.duration() > 0.0);
  double worst = 0.0;
  Eigen::Vector4d p, v, a;
  for (int j = 0; j <= 5000; ++j) {
    s.evaluate(s.duration() * j / 5000.0, p, v, a);
    worst = std::max(worst, detail::velocity_ratio(v, o.speed_factor * lim.velocity_min, o.speed_factor * lim.velocity_max));
  }
  CHECK(worst <= 1.0 + 1e-6);
  CHECK(s.max_velocity_ratio(o.speed_factor * lim.velocity_min, o.speed_factor * lim.velocity_max) ==
        Approx(worst).epsilon(1e-3));
  s.evaluate(0.0, p, v, a);
  CHECK(v == v0);
  CHECK_THROWS_WITH(time_waypoints(q, lim, Eigen::Vector4d(0, 1.0, 0, 0), v1, o), Catch::Contains("velocity limits"));
}

namespace {

// Phase 1 from a to the spline's start, phase 3 from its end to b, joined with its end velocities.
GlobalTrajectory stitched(const CubicSpline4& s, double T1, double T3) {
  GlobalTrajectory::Curve::ControlPoints c1, c3;
  const Eigen::Vector4d a(1.2, 3.3, 3.8, 1.9), b(1.57, 3.2, 3.2, 2.8);
  const Eigen::Vector4d& q0 = s.points().front();
  const Eigen::Vector4d& qn = s.points().back();
  for (int k = 0; k <= 8; ++k) {
    c1.col(k) = a + (q0 - a) * std::min(1.0, std::max(0.0, (k - 1) / 6.0));
    c3.col(k) = qn + (b - qn) * std::min(1.0, std::max(0.0, (k - 1) / 6.0));
  }
  c1.col(7) = q0 - T1 * s.velocities().front() / 8.0;
  c3.col(1) = qn + T3 * s.velocities().back() / 8.0;
  return GlobalTrajectory(GlobalTrajectory::Curve(c1, T1), s, GlobalTrajectory::Curve(c3, T3));
}

}  // namespace

EXCAPLAN_TEST_ALLOCATION_COUNTER_IS_LIVE("[trajectory][malloc]")

TEST_CASE("trajectory: stitching checks the joins and samples without allocating", "[timing][trajectory][malloc]") {
  const Limits lim;
  const CubicSpline4 s = time_waypoints(wavy_points(20), lim, Eigen::Vector4d(0, 0.05, 0.05, 0.05),
                                        Eigen::Vector4d(0, -0.02, 0.03, 0.02));
  const GlobalTrajectory traj = stitched(s, 4.0, 5.0);
  CHECK(traj.phase_duration(1) == 4.0);
  CHECK(traj.phase_duration(2) == Approx(s.duration()));
  CHECK(traj.phase_duration(3) == 5.0);
  CHECK(traj.duration() == Approx(9.0 + s.duration()));
  CHECK(traj.phase_at(-1.0) == 1);
  CHECK(traj.phase_at(3.99) == 1);
  CHECK(traj.phase_at(4.0) == 2);
  CHECK(traj.phase_at(traj.phase_end(2)) == 3);
  CHECK(traj.phase_at(1e9) == 3);
  for (int p = 1; p <= 2; ++p) {
    const double tj = traj.phase_end(p), eps = 1e-7;
    const TrajectorySample l = traj.sample(tj - eps), r = traj.sample(tj + eps);
    CHECK((l.q_L - r.q_L).cwiseAbs().maxCoeff() < 1e-6);
    CHECK((l.qdot_L - r.qdot_L).cwiseAbs().maxCoeff() < 1e-5);
  }
  // A phase 3 that starts elsewhere is rejected.
  GlobalTrajectory::Curve::ControlPoints bad = traj.phase3().control_points();
  bad.col(0) += Eigen::Vector4d::Constant(0.01);
  CHECK_THROWS_WITH(GlobalTrajectory(traj.phase1(), s, GlobalTrajectory::Curve(bad, 5.0)),
                    Catch::Contains("phases 2 and 3 do not join"));

  Eigen::Matrix<double, 8, 1> acc = Eigen::Matrix<double, 8, 1>::Zero();
  Eigen::Vector4d qdd = Eigen::Vector4d::Zero();
  int phases = 0;
  long allocations = 0;
  {
    test::AllocationScope scope;
    for (int j = -10; j <= 3000; ++j) {
      const double t = traj.duration() * j / 2900.0;
      const TrajectorySample x = traj.sample(t);
      acc += x.state() + traj.state(t);
      qdd += traj.acceleration(t);
      phases += x.phase;
    }
    allocations = scope.allocations();
  }
  CHECK(allocations == 0);
  CHECK(acc.allFinite());
  CHECK(qdd.allFinite());
  CHECK(phases > 0);
}
