#pragma once
/// @file machine_json.hpp
/// @brief Machine parameters from and to the JSON form of `data/hx300l_class.json`
///        (component excaplan::json): file paths in, MachineParameters out. The overloads on
///        parsed JSON (machine_from_json, machine_to_json) are declared in json_value.hpp,
///        which is the header that brings in nlohmann/json.hpp.

#include "excaplan/model/machine_parameters.hpp"

#include <string>

namespace excaplan::io {

/// Loads a machine file. The name `hx300l_class` (no such file needed) gives the default machine.
MachineParameters load_machine(const std::string& path_or_name);

/// Saves a machine in the JSON form (pretty-printed).
void save_machine(const MachineParameters& m, const std::string& path);

}  // namespace excaplan::io

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/io/machine_json.hxx"
#endif
