// The paper's own case (section V): the global reference is planned without the pump-flow rows,
// so it asks for more oil than the pumps have. The local plans must keep every limit while the
// machine follows as closely as they allow, and the loop must not freeze: the observer is fed
// the actuator force the cylinders realised, and the FL-PID asks no pump for more than it has.
//
// Deterministic: iteration budgets only, no NLP time limit (sim/excavation_fixture.hpp).
#include "sim/excavation_fixture.hpp"

#include <excaplan/io/scenario_json.hpp>
#include <excaplan/sim/excavation.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <string>

using namespace excaplan;

TEST_CASE("a reference beyond the pump flows: the local plans keep every limit and the machine gets there",
          "[sim][flow]") {
  const io::Scenario sc = io::load_scenario(std::string(EXCAPLAN_SOURCE_DIR) + "/examples/scenarios/shallow.json");
  const Model model(sc.machine);
  ExcavationOptions options = test::deterministic_one_pass(sc);
  options.planner.approach.flow_limits = options.planner.carry.flow_limits = false;  // the paper's reference
  const ExcavationResult run = simulate_excavation(model, sc.task, options);
  REQUIRE(run.passes.size() == 1);
  const PassResult& pass = run.passes.front();
  REQUIRE(pass.plan.success());
  // The case is real: the transfers ask for far more than the pumps deliver (measured 1.62, 1.99).
  CHECK(std::max(pass.plan.approach.max_flow_ratio, pass.plan.carry.max_flow_ratio) > 1.5);

  const ClosedLoopStats& s = run.stats;
  INFO("status " << to_string(run.status) << ": " << run.message);
  CHECK(run.ok());
  CHECK(s.mpc_unusable == 0);
  CHECK(s.infeasible_stages == 0);
  // Every returned plan within the exact limits (measured <= 8e-10 in every family).
  CHECK(s.max_violation.max() <= 1e-6);
  // The machine's pumps did limit it, and the observer still followed the true disturbance
  // (measured 0.039; 0.24 when the observer was fed the command, which made it read the pumps'
  // cut as a load beyond the actuators and freeze the swing).
  CHECK(s.flow_limited_time > 0.5);  // measured 1.04 s
  CHECK(s.observer_rel_rms_error() <= 0.06);
  // Late but there: 1 s after the reference ends the tip is at the dump pose (measured 3.8 mm),
  // with the bucket's soil (measured 1.27 m3).
  REQUIRE(!run.log.empty());
  const ClosedLoopSample& last = run.log.back();
  CHECK((last.tip - last.tip_global).norm() <= 0.02);
  CHECK(pass.volume >= 1.2);
}
