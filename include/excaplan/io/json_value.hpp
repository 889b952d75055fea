#pragma once
/// @file json_value.hpp
/// @brief The overloads of the machine and scenario readers that take or return parsed JSON
///        (nlohmann::json, as excaplan::io::Json): this header, unlike machine_json.hpp and
///        scenario_json.hpp, includes nlohmann/json.hpp (through io/json.hpp). In header-only
///        mode their definitions come with machine_json.hpp (included below) and
///        scenario_json.hpp; in compiled mode from excaplan::compiled.

#include "excaplan/io/json.hpp"
#include "excaplan/model/machine_parameters.hpp"
#include "excaplan/sim/plant_parameters.hpp"

#include <string>

namespace excaplan::io {

struct Scenario;  // scenario_json.hpp

/// Reads a machine from a parsed machine file and validates it. The "friction" and "soil"
/// sections are read and validated too (a machine file needs them), but are not returned:
/// plant_parameters_from_json() gives them.
/// @throws excaplan::invalid_argument naming the missing, mistyped, unknown or impossible key.
MachineParameters machine_from_json(const Json& j);

/// Reads the "friction" and "soil" sections of a parsed machine file (both required; the other
/// sections are machine_from_json()'s) and validates them.
/// @throws excaplan::invalid_argument naming the missing, mistyped, unknown or impossible key.
PlantParameters plant_parameters_from_json(const Json& j);

/// The JSON form of a machine file (the inverse of machine_from_json and
/// plant_parameters_from_json): the machine, with `plant` as its "friction" and "soil".
Json machine_to_json(const MachineParameters& m, const PlantParameters& plant = PlantParameters{});

/// @brief A scenario from parsed JSON (include scenario_json.hpp to use it); `path` locates
///        relative machine files and names the scenario in messages.
/// @throws excaplan::invalid_argument "scenario '<path>': key '<key>' …" for a missing,
///         mistyped, unknown or inconsistent key.
Scenario scenario_from_json(const Json& j, const std::string& path);

}  // namespace excaplan::io

#include "excaplan/io/machine_json.hpp"
