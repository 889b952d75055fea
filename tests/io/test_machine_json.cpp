#include "excaplan/io/json_value.hpp"
#include "excaplan/io/machine_json.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/sim/plant.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>

using namespace excaplan;
using io::Json;

namespace {
const std::string kMachineFile = std::string(EXCAPLAN_SOURCE_DIR) + "/data/hx300l_class.json";

Json default_json() { return io::read_json_file(kMachineFile); }

/// Reading `j` must fail with a message that contains `fragment`.
void require_rejected(const Json& j, const std::string& fragment) {
  REQUIRE_THROWS_AS(io::machine_from_json(j), excaplan::invalid_argument);
  REQUIRE_THROWS_WITH(io::machine_from_json(j), Catch::Contains(fragment));
}
}  // namespace

TEST_CASE("the C++ default machine and plant equal data/hx300l_class.json number for number", "[io][parameters]") {
  const Json file = default_json();
  const MachineParameters from_file = io::machine_from_json(file);
  const PlantParameters plant_from_file = io::plant_parameters_from_json(file);
  // Compare through the JSON form: every key, every number, exactly.
  const Json a = io::machine_to_json(from_file, plant_from_file), b = io::machine_to_json(hx300l_class(), PlantParameters{});
  CHECK(a == b);
  CHECK(a == file);  // and the written form is the file itself
  CHECK(from_file.inertia.upper.inertia_about_com(2) == 40600.0);
  CHECK(from_file.limits.pump_area_retract(1, 2) == 0.0106029);
  CHECK(plant_from_file.friction.static_force(3) == 2200.0);
}

TEST_CASE("a machine file's friction and soil sections are read into the plant's parameters", "[io][parameters]") {
  // The file parsed on its own, with nlohmann::json directly, not through the library's reader.
  std::ifstream in(kMachineFile);
  REQUIRE(in);
  const nlohmann::json raw = nlohmann::json::parse(in);
  const double static_bucket = raw.at("friction").at("static").at(3).get<double>();
  const double cohesion = raw.at("soil").at("cohesion").get<double>();
  REQUIRE(static_bucket == 2200.0);
  REQUIRE(cohesion == 15000.0);

  const PlantParameters p = io::load_plant_parameters(kMachineFile);
  CHECK(p.friction.static_force(3) == static_bucket);
  CHECK(p.soil.cohesion == cohesion);
  CHECK(io::machine_to_json(hx300l_class(), io::load_plant_parameters("hx300l_class")) == io::machine_to_json(hx300l_class(), p));

  // A file whose sections differ from the defaults: the numbers come from the file, and the
  // machine read from it is the same machine (the sections do not reach MachineParameters).
  nlohmann::json edited = raw;
  edited["friction"]["static"][3] = 2345.0;
  edited["soil"]["cohesion"] = 27500.0;
  const std::string path = std::string(EXCAPLAN_BINARY_DIR) + "/plant_parameters_machine.json";
  {
    std::ofstream out(path);
    REQUIRE(out);
    out << edited.dump(2) << '\n';
  }
  const PlantParameters q = io::load_plant_parameters(path);
  const MachineParameters m = io::load_machine(path);
  std::remove(path.c_str());
  CHECK(q.friction.static_force(3) == 2345.0);
  CHECK(q.soil.cohesion == 27500.0);
  CHECK(q.friction.coulomb == p.friction.coulomb);
  CHECK(io::machine_to_json(m) == io::machine_to_json(hx300l_class()));

  // The plant built with them uses them.
  PlantOptions o;
  o.parameters = q;
  const Model model(m);
  const Plant plant(model, o);
  CHECK(plant.friction_model().parameters().static_force(3) == 2345.0);
  CHECK(plant.soil_model().soil().cohesion == 27500.0);
}

TEST_CASE("machine JSON round trip through a file", "[io][parameters]") {
  MachineParameters m = hx300l_class();
  m.name = "modified";
  m.inertia.boom.mass = 2500.0;
  m.limits.power_max = 150000.0;
  PlantParameters plant;
  plant.friction.viscous(1) = 9000.0;
  plant.soil.surcharge_from_bucket_fill = false;
  const std::string path = std::string(EXCAPLAN_BINARY_DIR) + "/roundtrip_machine.json";
  io::save_machine(m, path, plant);
  const MachineParameters back = io::load_machine(path);
  const PlantParameters plant_back = io::load_plant_parameters(path);
  CHECK(io::machine_to_json(back, plant_back) == io::machine_to_json(m, plant));
  std::remove(path.c_str());
  CHECK(io::machine_to_json(io::load_machine("hx300l_class")) == io::machine_to_json(hx300l_class()));
}

TEST_CASE("a missing key is an error naming the key", "[io][errors]") {
  Json j = default_json();
  j["geometry"].erase("bucket_width");
  require_rejected(j, "missing key 'geometry.bucket_width'");
  j = default_json();
  j.erase("limits");
  require_rejected(j, "missing key 'limits'");
}

TEST_CASE("a mistyped or unknown key is an error naming the key", "[io][errors]") {
  Json j = default_json();
  j["inertia"]["arm"]["mass"] = "heavy";
  require_rejected(j, "'inertia.arm.mass' must be a number");
  j = default_json();
  j["limits"]["force_max"] = Json::array({1.0, 2.0});
  require_rejected(j, "'limits.force_max' must be a list of 4 numbers");
  j = default_json();
  j["geometry"]["bucket_widht"] = 1.4;
  require_rejected(j, "unknown key 'geometry.bucket_widht'");
  j = default_json();
  j["soil"]["surcharge_from_bucket_fill"] = 1;
  require_rejected(j, "'soil.surcharge_from_bucket_fill' must be true or false");
  CHECK_THROWS_WITH(io::plant_parameters_from_json(j), Catch::Contains("'soil.surcharge_from_bucket_fill' must be true or false"));
  j = default_json();
  j["friction"]["viscus"] = 1.0;
  require_rejected(j, "unknown key 'friction.viscus'");  // the machine reader checks the whole file
  CHECK_THROWS_WITH(io::plant_parameters_from_json(j), Catch::Contains("unknown key 'friction.viscus'"));
  j = default_json();
  j.erase("soil");
  require_rejected(j, "missing key 'soil'");
  CHECK_THROWS_WITH(io::plant_parameters_from_json(j), Catch::Contains("missing key 'soil'"));
  CHECK_THROWS_WITH(io::load_machine("/no/such/machine.json"), Catch::Contains("cannot open"));
}

TEST_CASE("a bad machine file's error names the file and the key", "[io][errors]") {
  const std::string path = std::string(EXCAPLAN_BINARY_DIR) + "/bad_machine_names_file.json";
  const auto write = [&](const Json& j) {
    std::ofstream out(path);
    REQUIRE(out);
    out << j.dump(2) << '\n';
  };
  Json j = default_json();
  j["limits"]["power_max"] = -1.0;
  write(j);
  CHECK_THROWS_WITH(io::load_machine(path), Catch::StartsWith("excaplan: machine file '" + path + "': ") &&
                                                Catch::Contains("power_max") && !Catch::Contains("excaplan: excaplan"));
  j = default_json();
  j["soil"]["cohesion"] = "sticky";
  write(j);
  CHECK_THROWS_WITH(io::load_plant_parameters(path),
                    Catch::StartsWith("excaplan: machine file '" + path + "': ") && Catch::Contains("'soil.cohesion'"));
  std::remove(path.c_str());
}

TEST_CASE("impossible values are rejected", "[io][errors][parameters]") {
  Json j = default_json();
  j["inertia"]["boom"]["mass"] = -2400.0;
  require_rejected(j, "inertia.boom.mass");
  j = default_json();
  j["inertia"]["bucket"]["inertia_about_com"] = Json::array({200.0, 0.0, 380.0});
  require_rejected(j, "inertia.bucket.inertia_about_com");
  j = default_json();
  j["limits"]["cylinder_length_min"][1] = 4.5;
  require_rejected(j, "cylinder_length_min");
  j = default_json();
  j["bucket_capacity"]["theta_empty"] = 3.0;
  require_rejected(j, "bucket_capacity.theta_empty");
  j = default_json();
  j["inertia"]["upper"]["inertia_about_com"] = Json::array({1.0, 1.0, 40600.0});  // not a real body
  require_rejected(j, "triangle inequality");
  j = default_json();
  j["soil"]["friction_angle"] = 1.6;
  require_rejected(j, "soil.friction_angle");
  CHECK_THROWS_WITH(io::plant_parameters_from_json(j), Catch::Contains("soil.friction_angle"));
  j = default_json();
  j["friction"]["stribeck_velocity"][0] = 0.0;
  CHECK_THROWS_WITH(io::plant_parameters_from_json(j), Catch::Contains("friction.stribeck_velocity"));
}

TEST_CASE("NaN parameters are rejected by validate() and by the Model", "[parameters][errors]") {
  MachineParameters m = hx300l_class();
  m.geometry.arm_length = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(validate(m), Catch::Contains("geometry.arm_length"));
  CHECK_THROWS_AS(Model(m), excaplan::invalid_argument);
  m = hx300l_class();
  m.limits.force_max(2) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(validate(m), Catch::Contains("limits.force_max"));
  m = hx300l_class();
  m.limits.swing_angle_min = 4.0;
  CHECK_THROWS_WITH(validate(m), Catch::Contains("swing_angle_min"));
  CHECK_NOTHROW(validate(hx300l_class()));
}
