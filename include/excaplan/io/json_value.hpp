#pragma once
/// @file json_value.hpp
/// @brief The overloads of the machine and scenario readers that take or return parsed JSON
///        (nlohmann::json, as excaplan::io::Json): this header, unlike machine_json.hpp and
///        scenario_json.hpp, includes nlohmann/json.hpp (through io/json.hpp). In header-only
///        mode their definitions come with machine_json.hpp (included below) and
///        scenario_json.hpp; in compiled mode from excaplan::compiled.

#include "excaplan/io/json.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <string>

namespace excaplan::io {

struct Scenario;  // scenario_json.hpp

/// Reads a machine from parsed JSON and validates it.
/// @throws excaplan::invalid_argument naming the missing, mistyped, unknown or impossible key.
MachineParameters machine_from_json(const Json& j);

/// The JSON form of a machine (the inverse of machine_from_json).
Json machine_to_json(const MachineParameters& m);

/// @brief A scenario from parsed JSON (include scenario_json.hpp to use it); `path` locates
///        relative machine files and names the scenario in messages.
/// @throws excaplan::invalid_argument "scenario '<path>': key '<key>' …" for a missing,
///         mistyped, unknown or inconsistent key.
Scenario scenario_from_json(const Json& j, const std::string& path);

}  // namespace excaplan::io

#include "excaplan/io/machine_json.hpp"
