// Scenario files (SPEC §9): the shipped files load with SPEC §8's numbers; unknown keys, bad
// values, a target above the surface, an unreachable dump pose and malformed polynomials are
// errors that name the problem.
#include "excaplan/io/json_value.hpp"
#include "excaplan/io/scenario_json.hpp"

#include <catch2/catch.hpp>

#include <string>

using namespace excaplan;
using io::Json;

namespace {

std::string scenario_file(const std::string& name) {
  return std::string(EXCAPLAN_SOURCE_DIR) + "/examples/scenarios/" + name + ".json";
}

Json shallow_json() { return io::read_json_file(scenario_file("shallow")); }

// Loads a modified shallow scenario and returns the error message ("" if it loads).
template <typename Edit>
std::string error_of(Edit&& edit) {
  Json j = shallow_json();
  edit(j);
  try {
    io::scenario_from_json(j, "edited.json");
  } catch (const excaplan::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("scenario: the shipped files load with the numbers of SPEC 8", "[scenario]") {
  for (const char* name : {"shallow", "deep"}) {
    INFO(name);
    const io::Scenario s = io::load_scenario(scenario_file(name));
    const bool deep = std::string(name) == "deep";
    CHECK(s.name == name);
    CHECK(s.path == scenario_file(name));
    CHECK(s.task.terrain.surface_height(7.0) == 0.0);
    CHECK(s.task.terrain.target_height(7.0) == (deep ? -3.0 : -0.4));
    CHECK(s.task.terrain.x_min == 4.5);
    CHECK(s.task.terrain.x_max == 9.5);
    CHECK(s.task.swing_dig == 0.0);
    CHECK(s.task.start_q_theta.isApprox(Eigen::Vector4d(1.2, -43.6 * M_PI / 180, 120.1 * M_PI / 180, -7.7 * M_PI / 180), 1e-9));
    CHECK(s.task.dump_swing == Approx(M_PI / 2));
    CHECK(s.task.dump_tip == Eigen::Vector3d(6.0, 3.0, 2.9));
    CHECK(s.passes == (deep ? 4 : 1));
    CHECK(s.sim.dt_plant == 0.001);
    CHECK(s.sim.dt_mpc == 0.02);
    CHECK(s.sim.horizon == 50);
    // The deep file names the machine file relative to its own folder.
    if (deep) {
      CHECK_THAT(s.machine_source, Catch::EndsWith("examples/scenarios/../../data/hx300l_class.json"));
    } else {
      CHECK(s.machine_source == "hx300l_class");
    }
    CHECK(s.machine.geometry.boom_length == hx300l_class().geometry.boom_length);
    // The start of SPEC 8: tip at x 6.0, z 2.0, theta 1.2.
    const Model m(s.machine);
    CHECK(m.tip_pose(s.task.start_q_theta).isApprox(Eigen::Vector3d(6.0, 2.0, 1.2), 2e-3));
  }
}

TEST_CASE("scenario: overrides of soil and friction", "[scenario]") {
  Json j = shallow_json();
  j["soil"] = {{"cohesion", 20000.0}, {"surcharge_from_bucket_fill", false}};
  j["friction"] = {{"viscous", {1.0, 2.0, 3.0, 4.0}}};
  const io::Scenario s = io::scenario_from_json(j, "x.json");
  CHECK(s.machine.soil.cohesion == 20000.0);
  CHECK_FALSE(s.machine.soil.surcharge_from_bucket_fill);
  CHECK(s.machine.soil.density == hx300l_class().soil.density);
  CHECK(s.machine.friction.viscous == Eigen::Vector4d(1, 2, 3, 4));
  CHECK(s.name == "shallow");
}

TEST_CASE("scenario: errors name the key and the problem", "[scenario][errors]") {
  using Catch::Contains;
  CHECK_THAT(error_of([](Json& j) { j["swing_dgi"] = 0.0; }), Contains("unknown key 'swing_dgi'") && Contains("edited.json"));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["x_mx"] = 1.0; }), Contains("unknown key 'terrain.x_mx'"));
  CHECK_THAT(error_of([](Json& j) { j["dump"]["tipp"] = 1.0; }), Contains("unknown key 'dump.tipp'"));
  CHECK_THAT(error_of([](Json& j) { j["soil"] = {{"cohesin", 1.0}}; }), Contains("unknown key 'soil.cohesin'"));
  CHECK_THAT(error_of([](Json& j) { j.erase("passes"); }), Contains("missing key 'passes'"));
  CHECK_THAT(error_of([](Json& j) { j["passes"] = 1.5; }), Contains("'passes' must be a positive integer"));
  CHECK_THAT(error_of([](Json& j) { j["passes"] = 0; }), Contains("'passes' must be a positive integer"));
  CHECK_THAT(error_of([](Json& j) { j["sim"]["dt_plant"] = -0.001; }), Contains("sim.dt_plant"));
  CHECK_THAT(error_of([](Json& j) { j["sim"]["dt_mpc"] = 0.0025; j["sim"]["dt_plant"] = 0.001; }),
             Contains("'sim.dt_mpc' must be an integer multiple"));
  CHECK_THAT(error_of([](Json& j) { j["sim"]["horizon"] = "fifty"; }), Contains("sim.horizon"));
  CHECK_THAT(error_of([](Json& j) { j["swing_dig"] = 4.0; }), Contains("'swing_dig'") && Contains("swing limits"));
  CHECK_THAT(error_of([](Json& j) { j["start_q_theta"] = {1.2, -0.76, 3.0, -0.13}; }),
             Contains("'start_q_theta'") && Contains("out_of_range"));
  CHECK_THAT(error_of([](Json& j) { j["start_q_theta"] = {1.2, -0.76}; }), Contains("'start_q_theta' must be a list of 4 numbers"));
  CHECK_THAT(error_of([](Json& j) { j["soil"] = {{"density", -5.0}}; }), Contains("soil.density"));
  CHECK_THAT(error_of([](Json& j) { j["machine"] = "no_such_machine.json"; }),
             Contains("key 'machine'") && Contains("cannot open"));
}

TEST_CASE("scenario: terrain errors name the polynomial", "[scenario][errors]") {
  using Catch::Contains;
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["target"] = {0.5}; }),
             Contains("'terrain'") && Contains("target above the surface"));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["target"] = {-0.4, 0.0, 0.1}; }),  // crosses the surface
             Contains("target above the surface at x ="));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["surface"] = Json::array(); }),
             Contains("'terrain.surface' must list at least one coefficient"));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["surface"] = {0.0, "a"}; }), Contains("'terrain.surface[1]' must be a number"));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["surface"] = 0.0; }), Contains("'terrain.surface' must be a list"));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["x_min"] = 10.0; }), Contains("x_min must be below x_max"));
}

TEST_CASE("scenario: the dump pose must be reachable and keep the soil", "[scenario][errors]") {
  using Catch::Contains;
  CHECK_THAT(error_of([](Json& j) { j["dump"]["tip"] = {14.0, 3.0, 2.9}; }), Contains("'dump.tip' is unreachable"));
  CHECK_THAT(error_of([](Json& j) { j["dump"]["tip"] = {6.0, 3.0, 3.3}; }), Contains("'dump.tip'") && Contains("> pi"));
  CHECK_THAT(error_of([](Json& j) { j["dump"]["swing"] = 7.0; }), Contains("'dump.swing'"));
  CHECK_THROWS_WITH(io::load_scenario("/nonexistent/scenario.json"), Contains("cannot open"));
}
