#include "support/model_fixtures.hpp"

#include <excaplan/model/pump_flow.hpp>
#include <excaplan/sim/pump_limit.hpp>

#include <catch2/catch.hpp>

using namespace excaplan;
using excaplan::test::default_model;

TEST_CASE("PumpLimit: within the limits nothing changes", "[pump]") {
  const Limits& lim = default_model().limits();
  const PumpLimit p(lim);
  const Eigen::Vector4d v(0.3, 0.05, -0.08, 0.1);
  const Eigen::Vector4d u(1e4, 2e5, -1e5, 5e4);
  const PumpShare s = p.share(v, u);
  CHECK_FALSE(s.limited());
  CHECK(s.scale == Eigen::Vector4d::Ones());
  CHECK((s.flow - pump_flows(lim, v)).cwiseAbs().maxCoeff() < 1e-18);
  CHECK(s.power == Approx(u.dot(v)));
}

TEST_CASE("PumpLimit: an over-demanded pump shares its flow in proportion to the demand", "[pump]") {
  const Limits& lim = default_model().limits();
  const PumpLimit p(lim);
  const Eigen::Vector4d u = Eigen::Vector4d::Zero();  // no power
  // Pump 2 alone (swing, arm): 1.0 rad/s × 0.004138 + 0.2 m/s × 0.020106 = 8.16e-3 m³/s.
  const Eigen::Vector4d v(1.0, 0.0, 0.2, 0.0);
  const PumpShare s = p.share(v, u);
  CHECK(s.flow_limited);
  CHECK_FALSE(s.power_limited);
  const double demand = 1.0 * 0.004138 + 0.2 * 0.020106;
  CHECK(s.demand_flow(1) == Approx(demand));
  CHECK(s.scale(0) == Approx(0.004333 / demand));
  CHECK(s.scale(2) == Approx(0.004333 / demand));
  CHECK(s.scale(1) == 1.0);
  CHECK(s.scale(3) == 1.0);
  CHECK(s.flow(1) == Approx(0.004333).epsilon(1e-12));
  // The boom, on both pumps, takes the leaner pump's share; the other pump gives the rest to its
  // own cylinders. Bucket extending at 0.25 (pump 1) + boom extending at 0.15 (both pumps):
  // pump 1 = 0.015394 (0.15 + 0.25) = 6.16e-3 > f_max; pump 2 = 0.015394·0.15 + 0.020106·0.1.
  const Eigen::Vector4d w(0.0, 0.15, 0.1, 0.25);
  const PumpShare t = p.share(w, u);
  const double f1 = 0.015394 * 0.4, s1 = 0.004333 / f1;
  CHECK(t.scale(1) == Approx(s1));
  CHECK(t.scale(3) == Approx(s1));
  CHECK(t.flow(0) == Approx(0.004333).epsilon(1e-12));
  const double f2 = 0.015394 * 0.15 * s1 + 0.020106 * 0.1;
  CHECK(t.flow(1) == Approx(f2));  // within pump 2's limit: the arm keeps its speed
  CHECK(t.scale(2) == 1.0);
  CHECK(t.flow(1) <= 0.004333);
  // Both over, pump 2 the more: boom and arm take its share, the bucket what the boom leaves
  // of pump 1.
  const Eigen::Vector4d z(0.0, 0.15, 0.3, 0.25);
  const PumpShare b = p.share(z, u);
  const double s2 = 0.004333 / (0.015394 * 0.15 + 0.020106 * 0.3);
  CHECK(b.scale(1) == Approx(s2));
  CHECK(b.scale(2) == Approx(s2));
  CHECK(b.scale(3) == Approx((0.004333 - 0.015394 * 0.15 * s2) / (0.015394 * 0.25)));
  CHECK(b.flow(0) == Approx(0.004333).epsilon(1e-12));
  CHECK(b.flow(1) == Approx(0.004333).epsilon(1e-12));
  // Retracting uses the retract areas.
  const PumpShare r = p.share(Eigen::Vector4d(0.0, 0.0, -0.5, 0.0), u);
  CHECK(r.demand_flow(1) == Approx(0.5 * 0.0106029));
  CHECK(r.scale(2) == Approx(0.004333 / (0.5 * 0.0106029)));
}

TEST_CASE("PumpLimit: the power limit scales the coordinates that do positive work", "[pump]") {
  const Limits& lim = default_model().limits();
  const PumpLimit p(lim);
  // Within the flows; boom and bucket push (1e6·0.15 + 5e5·0.08 = 190 kW), the arm is
  // back-driven (−2e5·0.08 = −16 kW): net 174 kW.
  const Eigen::Vector4d v(0.0, 0.15, 0.08, 0.08);
  const Eigen::Vector4d u(0.0, 1e6, -2e5, 5e5);
  const double positive = 1e6 * 0.15 + 5e5 * 0.08, negative = -2e5 * 0.08;
  REQUIRE(positive + negative > lim.power_max);
  const PumpShare s = p.share(v, u);
  REQUIRE_FALSE(s.flow_limited);
  CHECK(s.power_limited);
  const double k = (lim.power_max - negative) / positive;
  CHECK(s.scale(1) == Approx(k));
  CHECK(s.scale(3) == Approx(k));
  CHECK(s.scale(2) == 1.0);
  CHECK(s.power == Approx(lim.power_max).epsilon(1e-12));
}

TEST_CASE("PumpLimit: bad limits are rejected with the option's name", "[pump]") {
  Limits lim = default_model().limits();
  lim.pump_flow_max(1) = 0.0;
  CHECK_THROWS_WITH(PumpLimit(lim), Catch::Contains("pump_flow_max"));
  lim = default_model().limits();
  lim.power_max = -1.0;
  CHECK_THROWS_WITH(PumpLimit(lim), Catch::Contains("power_max"));
}
