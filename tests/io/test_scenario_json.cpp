// Scenario files (docs/design.md, Scenario files): the shipped files load with the numbers of
// docs/design.md, Scenarios; unknown keys, bad values, a target above the surface, an unreachable
// dump pose and malformed polynomials are errors that name the problem.
#include "excaplan/io/json_value.hpp"
#include "excaplan/io/scenario_json.hpp"

#include <catch2/catch.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <utility>
#include <vector>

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

TEST_CASE("scenario: the shipped files load with the numbers of the paper's scenarios", "[scenario]") {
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
    // The machine file's friction and soil (deep) or the built-in ones (shallow): the defaults.
    CHECK(io::machine_to_json(s.machine, s.plant_parameters) == io::machine_to_json(hx300l_class(), PlantParameters{}));
    // The start of the scenarios: tip at x 6.0, z 2.0, theta 1.2.
    const Model m(s.machine);
    CHECK(m.tip_pose(s.task.start_q_theta).isApprox(Eigen::Vector3d(6.0, 2.0, 1.2), 2e-3));
  }
}

TEST_CASE("scenario: the curved-floor and sloped-ground files say what their descriptions say", "[scenario]") {
  const io::Scenario c = io::load_scenario(scenario_file("curved_floor"));
  CHECK(c.name == "curved_floor");
  for (double x : {5.0, 6.0, 7.0, 8.5, 9.0})
    CHECK(c.task.terrain.target_height(x) == Approx(-1.5 + 0.12 * (x - 7.0) * (x - 7.0)).margin(1e-12));
  CHECK(c.task.terrain.surface_height(6.3) == 0.0);
  const io::Scenario g = io::load_scenario(scenario_file("sloped_ground"));
  for (double x : {5.0, 7.0, 9.0}) CHECK(g.task.terrain.surface_height(x) == Approx(0.06 * (x - 7.0)).margin(1e-12));
  CHECK(g.task.terrain.target_height(6.0) == -1.2);
  for (const io::Scenario* s : {&c, &g}) {
    CHECK(s->task.terrain.x_min == 5.0);
    CHECK(s->task.terrain.x_max == 9.0);
    CHECK_NOTHROW(s->task.terrain.check());
  }
}

TEST_CASE("scenario: overrides of soil and friction", "[scenario]") {
  Json j = shallow_json();
  j["soil"] = {{"cohesion", 20000.0}, {"surcharge_from_bucket_fill", false}};
  j["friction"] = {{"viscous", {1.0, 2.0, 3.0, 4.0}}};
  const io::Scenario s = io::scenario_from_json(j, "x.json");
  const PlantParameters& p = s.plant_parameters;
  CHECK(p.soil.cohesion == 20000.0);
  CHECK_FALSE(p.soil.surcharge_from_bucket_fill);
  CHECK(p.soil.density == Soil{}.density);
  CHECK(p.friction.viscous == Eigen::Vector4d(1, 2, 3, 4));
  CHECK(p.friction.coulomb == Friction{}.coulomb);
  CHECK(s.name == "shallow");
  // The machine is the built-in one, untouched by the overrides.
  CHECK(io::machine_to_json(s.machine) == io::machine_to_json(hx300l_class()));
}

TEST_CASE("scenario: a machine file's friction and soil become the plant's, under the overrides", "[scenario]") {
  PlantParameters plant;
  plant.soil.cohesion = 31000.0;
  plant.soil.adhesion = 7000.0;
  plant.friction.load_coefficient = 0.03;
  const std::string machine = std::string(EXCAPLAN_BINARY_DIR) + "/scenario_test_machine.json";
  io::save_machine(hx300l_class(), machine, plant);
  Json j = shallow_json();
  j["machine"] = machine;  // absolute
  j["soil"] = {{"adhesion", 6000.0}};
  const io::Scenario s = io::scenario_from_json(j, "x.json");
  std::remove(machine.c_str());
  CHECK(s.machine_source == machine);
  CHECK(s.plant_parameters.soil.cohesion == 31000.0);   // the file's
  CHECK(s.plant_parameters.soil.adhesion == 6000.0);    // the scenario's override
  CHECK(s.plant_parameters.friction.load_coefficient == 0.03);
  CHECK(s.plant_parameters.friction.viscous == Friction{}.viscous);
  CHECK(io::machine_to_json(s.machine) == io::machine_to_json(hx300l_class()));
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

TEST_CASE("scenario: sizes and steps are bounded, with a one-line message naming the key", "[scenario][errors][bounds]") {
  using Catch::Contains;
  // The cases a new user tried (issue 12): a run of over 120 s, a bare std::bad_alloc, and a
  // planner failure with no word of the cause.
  const std::string horizon = error_of([](Json& j) { j["sim"]["horizon"] = 100000; });
  CHECK_THAT(horizon, Contains("key 'sim.horizon' = 100000 is above its bound 1000"));
  const std::string dt = error_of([](Json& j) { j["sim"]["dt_plant"] = 1e-9; });
  CHECK_THAT(dt, Contains("key 'sim.dt_plant' = 1e-09 s is outside [0.0001, 0.01] s"));
  const std::string region = error_of([](Json& j) { j["terrain"]["x_max"] = 4.51; });
  CHECK_THAT(region, Contains("keys 'terrain.x_min', 'terrain.x_max'") && Contains("[4.5, 4.51] m is shorter than 0.1 m"));
  for (const std::string& m : {horizon, dt, region}) {
    CHECK_THAT(m, Contains("scenario 'edited.json'"));
    CHECK(m.find('\n') == std::string::npos);
  }
  CHECK_THAT(error_of([](Json& j) { j["passes"] = 1000; }), Contains("key 'passes' = 1000 is above its bound 100"));
  CHECK_THAT(error_of([](Json& j) { j["sim"]["dt_plant"] = 0.02; }), Contains("key 'sim.dt_plant' = 0.02 s is outside"));
  CHECK_THAT(error_of([](Json& j) { j["sim"]["dt_mpc"] = 1.0; }), Contains("key 'sim.dt_mpc' = 1 s is outside [0.0001, 0.2] s"));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["x_min"] = -1e6; }), Contains("key 'terrain.x_min' = -1e+06 m is outside"));
  CHECK_THAT(error_of([](Json& j) { j["terrain"]["x_max"] = 1e300; }), Contains("key 'terrain.x_max' = 1e+300 m is outside"));
  CHECK_THAT(error_of([](Json& j) { j["sim"]["dt_plant"] = 0.0; }), Contains("key 'sim.dt_plant' must be positive"));
  // The bounds themselves are allowed.
  CHECK(error_of([](Json& j) {
          j["sim"]["horizon"] = io::kMaxHorizon;
          j["passes"] = io::kMaxPasses;
        }) == "");
  CHECK(error_of([](Json& j) {
          j["sim"]["dt_plant"] = io::kMinDtPlant;
          j["sim"]["dt_mpc"] = 0.2;
          j["terrain"]["x_min"] = 7.0;
          j["terrain"]["x_max"] = 7.0 + io::kMinRegionLength;
        }) == "");
  CHECK(error_of([](Json& j) { j["sim"]["dt_plant"] = io::kMaxDtPlant; }) == "");
}

TEST_CASE("scenario: the goal's steepest wall, for loose soil", "[scenario]") {
  using Catch::Contains;
  CHECK_FALSE(io::scenario_from_json(shallow_json(), "shallow.json").max_wall_slope);
  Json j = shallow_json();
  j["terrain"]["max_wall_slope_deg"] = 35.0;
  const io::Scenario sc = io::scenario_from_json(j, "loose.json");
  REQUIRE(sc.max_wall_slope);
  CHECK(*sc.max_wall_slope == Approx(35.0 * M_PI / 180.0).epsilon(1e-15));
  for (double bad : {0.0, 90.0, -10.0})
    CHECK_THAT(error_of([bad](Json& e) { e["terrain"]["max_wall_slope_deg"] = bad; }),
               Contains("key 'terrain.max_wall_slope_deg'") && Contains("outside [1, 89] deg"));
  CHECK_THAT(error_of([](Json& e) { e["terrain"]["max_wall_slope_deg"] = "steep"; }),
             Contains("terrain.max_wall_slope_deg"));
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

namespace {

// A fresh folder for scenario and CSV files written by a test.
std::string temp_folder(const std::string& name) {
  const std::filesystem::path p = std::filesystem::temp_directory_path() / ("excaplan_scenario_" + name);
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p.string() + "/";
}

void write_file(const std::string& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
}

// The shallow scenario with sampled ground sloping from 0.3 at x = 3 to -0.2 at x = 11.
Json sampled_json() {
  Json j = shallow_json();
  Json pts = Json::array();
  for (int i = 0; i <= 16; ++i) pts.push_back({3.0 + 0.5 * i, 0.3 - 0.5 * (0.5 * i) / 8.0});
  j["terrain"]["surface"] = {{"points", pts}};
  j["terrain"]["target"] = {{"points", {{3.0, 0.0}, {5.0, -0.05}, {5.5, -0.6}, {8.5, -0.6}, {9.0, -0.3}, {11.0, -0.4}}}};
  return j;
}

template <typename Edit>
std::string sampled_error_of(Edit&& edit) {
  Json j = sampled_json();
  edit(j);
  try {
    io::scenario_from_json(j, "edited.json");
  } catch (const excaplan::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("scenario: sampled terrain as inline points", "[scenario][height_field]") {
  const io::Scenario s = io::scenario_from_json(sampled_json(), "sampled.json");
  const Terrain& t = s.task.terrain;
  REQUIRE(t.surface.is_height_field());
  REQUIRE(t.target.is_height_field());
  CHECK(t.surface.height_field().size() == 17);
  CHECK(t.surface_height(5.0) == Approx(0.3 - 0.5 * 2.0 / 8.0));
  CHECK(t.target_height(7.0) == Approx(-0.6));
  // A polynomial and a sampled curve mix.
  Json j = sampled_json();
  j["terrain"]["target"] = {-1.0};
  const io::Scenario m = io::scenario_from_json(j, "mixed.json");
  CHECK(m.task.terrain.surface.is_height_field());
  CHECK(m.task.terrain.target.is_polynomial());
  CHECK(m.task.terrain.target_height(6.0) == -1.0);
}

TEST_CASE("scenario: sampled terrain from a CSV file beside the scenario", "[scenario][height_field]") {
  const std::string dir = temp_folder("csv");
  std::string csv = "x,z\n";
  for (int i = 0; i <= 80; ++i) csv += std::to_string(3.0 + 0.1 * i) + "," + std::to_string(0.2 - 0.01 * i) + "\r\n";
  write_file(dir + "ground.csv", csv);
  write_file(dir + "floor.csv", "# no header, semicolons, a comment and a blank line\n3.0; -1\n\n11.0; -1\n");
  Json j = shallow_json();
  j["terrain"]["surface"] = {{"csv", "ground.csv"}};
  j["terrain"]["target"] = {{"csv", dir + "floor.csv"}};  // an absolute path
  write_file(dir + "scenario.json", j.dump(2));
  const io::Scenario s = io::load_scenario(dir + "scenario.json");
  REQUIRE(s.task.terrain.surface.is_height_field());
  CHECK(s.task.terrain.surface.height_field().size() == 81);
  CHECK(s.task.terrain.surface_height(7.0) == Approx(0.2 - 0.01 * 40).margin(1e-9));
  CHECK(s.task.terrain.target_height(6.0) == -1.0);
  // The shipped sampled scenario loads too.
  const io::Scenario shipped = io::load_scenario(scenario_file("trench_sampled"));
  CHECK(shipped.task.terrain.surface.is_height_field());
  CHECK(shipped.task.terrain.target_height(7.0) == Approx(-0.5));
  CHECK(shipped.task.terrain.smallest_gap().second > 0.0);
}

TEST_CASE("scenario: sampled terrain errors name the key", "[scenario][height_field][errors]") {
  using Catch::Contains;
  struct Case {
    const char* what;
    Json value;  // terrain.surface
    const char* message;
  };
  const Json inf = std::numeric_limits<double>::infinity();
  const std::vector<Case> cases{
      {"not increasing", {{"points", {{3.0, 0.0}, {5.0, 0.0}, {6.0, 0.0}, {6.0, 0.1}, {11.0, 0.0}}}},
       "'terrain.surface.points[3]': x must increase (x = 6 after 6)"},
      {"decreasing", {{"points", {{3.0, 0.0}, {11.0, 0.0}, {10.0, 0.0}}}}, "'terrain.surface.points[2]': x must increase"},
      {"one point", {{"points", {{3.0, 0.0}}}}, "'terrain.surface.points' needs at least two points (got 1)"},
      {"no points", {{"points", Json::array()}}, "needs at least two points (got 0)"},
      {"not covering x_max", {{"points", {{3.0, 0.0}, {9.0, 0.0}}}},
       "'terrain.surface.points': the points span x in [3, 9], which does not cover [x_min, x_max] = [4.5, 9.5]"},
      {"not covering x_min", {{"points", {{4.6, 0.0}, {11.0, 0.0}}}}, "does not cover [x_min, x_max]"},
      {"a string", {{"points", {{3.0, 0.0}, {"a", 0.0}, {11.0, 0.0}}}}, "'terrain.surface.points[1][0]' must be a number"},
      {"three numbers", {{"points", {{3.0, 0.0, 1.0}, {11.0, 0.0}}}}, "'terrain.surface.points[0]' must be a point [x, z]"},
      {"not a list", {{"points", 3.0}}, "'terrain.surface.points' must be a list of [x, z] points"},
      {"both", {{"points", {{3.0, 0.0}, {11.0, 0.0}}}, {"csv", "a.csv"}}, "exactly one of 'points' or 'csv'"},
      {"neither", Json::object(), "exactly one of 'points' or 'csv'"},
      {"typo", {{"pionts", {{3.0, 0.0}, {11.0, 0.0}}}}, "unknown key 'terrain.surface.pionts'"},
      {"missing csv", {{"csv", "no_such_file.csv"}}, "'terrain.surface.csv': cannot open 'no_such_file.csv'"},
      {"csv not a string", {{"csv", 3}}, "'terrain.surface.csv' must be a string"},
      {"a string value", "flat", "'terrain.surface' must be a list of coefficients, or an object with 'points' or 'csv'"},
  };
  for (const Case& c : cases) {
    INFO(c.what);
    CHECK_THAT(sampled_error_of([&](Json& j) { j["terrain"]["surface"] = c.value; }), Contains(c.message));
  }
  // A non-finite value (parsed JSON cannot hold one, an edited document can).
  CHECK_THAT(sampled_error_of([&](Json& j) { j["terrain"]["surface"]["points"][2][1] = inf; }),
             Contains("'terrain.surface.points[2][1]' must be finite"));
  CHECK_THAT(sampled_error_of([&](Json& j) { j["terrain"]["surface"]["points"][2][0] = nullptr; }),
             Contains("'terrain.surface.points[2][0]' must be a number"));
  // The target above a sampled surface between its points.
  CHECK_THAT(sampled_error_of([](Json& j) { j["terrain"]["target"] = {0.0}; }),
             Contains("key 'terrain'") && Contains("target above the surface"));
  CHECK_THAT(sampled_error_of([](Json& j) { j["terrain"]["target"]["points"][1] = {5.0, 0.5}; }),
             Contains("target above the surface at x = 5"));

  // Malformed CSV files, each with the line that is wrong.
  const std::string dir = temp_folder("bad_csv");
  const std::vector<std::pair<std::string, std::string>> files{
      {"x,z\n3,0\n5,zero\n11,0\n", "line 3: expected two numbers x,z, got '5,zero'"},
      {"3,0\n5\n11,0\n", "line 2: expected two numbers x,z, got '5'"},
      {"3,0,1\n11,0,1\n", "line 1: expected two numbers x,z"},
      {"3,0\n5,nan\n11,0\n", "line 2: x and z must be finite"},
      {"3,0\n5,1e999\n11,0\n", "line 2: expected two numbers"},
      {"x,z\n3,0\n7,0\n6,0\n11,0\n", "line 4: x must increase (x = 6 after 7)"},
      {"x,z\n3,0\n", "needs at least two points (got 1)"},
      {"x,z\n", "needs at least two points (got 0)"},
      {"x,z\n5,0\n11,0\n", "which does not cover [x_min, x_max] = [4.5, 9.5]"},
      {"x,z\nx,z\n3,0\n11,0\n", "line 2: expected two numbers"},
  };
  for (std::size_t i = 0; i < files.size(); ++i) {
    INFO(files[i].first);
    const std::string name = "bad" + std::to_string(i) + ".csv";
    write_file(dir + name, files[i].first);
    Json j = sampled_json();
    j["terrain"]["surface"] = {{"csv", name}};
    write_file(dir + "scenario.json", j.dump());
    std::string message;
    try {
      io::load_scenario(dir + "scenario.json");
    } catch (const excaplan::invalid_argument& e) {
      message = e.what();
    }
    CHECK_THAT(message, Contains("key 'terrain.surface.csv'") && Contains(dir + name) && Contains(files[i].second));
  }
}
