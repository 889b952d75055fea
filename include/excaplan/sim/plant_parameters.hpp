#pragma once
/// @file plant_parameters.hpp
/// @brief PlantParameters: what the simulated plant knows and a Model does not, the cylinder
///        friction (a property of the plant's cylinders) and the soil (a property of the site).
///        The planners and the observer take a Model, built from MachineParameters, which
///        holds neither; the plant (PlantOptions::parameters) reads these, and a multi-pass job
///        sizes its layers by the soil unless given another (ExcavationOptions::planning_soil).
///        Machine files
///        carry them in their "friction" and "soil" sections (io::load_plant_parameters);
///        docs/plant.md, What the plant knows.

#include "excaplan/env/cylinder_friction.hpp"
#include "excaplan/env/soil.hpp"

namespace excaplan {

/// @brief The plant's friction and soil data. The default value is the `hx300l_class` machine
///        file's (data/hx300l_class.json), number for number.
struct PlantParameters {
  Friction friction;  ///< the cylinder friction law's data (env/cylinder_friction.hpp)
  Soil soil;          ///< the soil of the FEE (env/soil.hpp)
};

/// @brief Checks both parts (validate(const Friction&), validate(const Soil&)).
/// @throws excaplan::invalid_argument naming the first offending key.
inline void validate(const PlantParameters& p) {
  validate(p.friction);
  validate(p.soil);
}

}  // namespace excaplan
