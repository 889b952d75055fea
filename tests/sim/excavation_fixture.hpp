#pragma once
/// @file excavation_fixture.hpp
/// @brief Excavation settings that do not depend on the wall clock: the local planner on its
///        iteration budgets only (max_time = 0 also drops the cold-start time budget) and the
///        global planner's NLPs without a time limit, so that a result is the same on a loaded
///        machine or under the sanitizers.

#include <excaplan/io/scenario_json.hpp>
#include <excaplan/sim/excavation.hpp>

#include <limits>

namespace excaplan::test {

inline ExcavationOptions deterministic_excavation(int passes) {
  ExcavationOptions o;
  o.passes = passes;
  o.loop.local.max_time = 0.0;
  const double no_limit = std::numeric_limits<double>::infinity();
  o.planner.dig.solver.max_time = no_limit;
  o.planner.approach.solver.max_time = no_limit;
  o.planner.carry.solver.max_time = no_limit;
  return o;
}

/// One pass of the paper's single dig over the whole region, with the scenario's step sizes,
/// horizon and plant data (friction and soil), as excaplan_sim runs it, made independent of the
/// wall clock.
inline ExcavationOptions deterministic_one_pass(const io::Scenario& sc) {
  ExcavationOptions o = deterministic_excavation(1);
  o.plant.parameters = sc.plant_parameters;
  o.pass_planning = false;
  o.backend = nlp::Backend::ipopt;
  o.loop.dt_plant = sc.sim.dt_plant;
  o.loop.dt_mpc = sc.sim.dt_mpc;
  o.loop.local.horizon = sc.sim.horizon;
  return o;
}

}  // namespace excaplan::test
