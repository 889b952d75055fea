#pragma once
/// @file machine_json.hpp
/// @brief Machine files, the JSON form of `data/hx300l_class.json` (component excaplan::json):
///        file paths in, MachineParameters (the machine: what a Model is built from) and
///        PlantParameters (the file's "friction" and "soil" sections: only the plant's) out.
///        The overloads on parsed JSON (machine_from_json, plant_parameters_from_json,
///        machine_to_json) are declared in json_value.hpp, which is the header that brings in
///        nlohmann/json.hpp.

#include "excaplan/model/machine_parameters.hpp"
#include "excaplan/sim/plant_parameters.hpp"

#include <string>

namespace excaplan::io {

/// Loads the machine of a machine file; the whole file is checked, its "friction" and "soil"
/// sections too. The name `hx300l_class` (no such file needed) gives the default machine.
MachineParameters load_machine(const std::string& path_or_name);

/// Loads the "friction" and "soil" sections of a machine file, for PlantOptions::parameters.
/// The name `hx300l_class` gives PlantParameters{}, the default machine file's.
PlantParameters load_plant_parameters(const std::string& path_or_name);

/// Saves a machine file (pretty-printed): the machine, with `plant` as its "friction" and
/// "soil" sections.
void save_machine(const MachineParameters& m, const std::string& path, const PlantParameters& plant = PlantParameters{});

}  // namespace excaplan::io

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/io/machine_json.hxx"
#endif
