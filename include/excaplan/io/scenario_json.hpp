#pragma once
/// @file scenario_json.hpp
/// @brief Scenario files (docs/design.md, Scenario files; component excaplan::json): the machine,
///        the terrain of one dig (eq. (5)), the dig swing, the start configuration, the dump pose,
///        optional soil and friction overrides, the number of passes and the simulation settings.
///
/// Form (every key required unless marked optional; unknown keys are errors):
/// @code
/// { "name": "shallow",                      (optional, string)
///   "description": "…",                     (optional, string)
///   "machine": "hx300l_class",              name of the built-in machine, or a machine file
///                                           path, relative to the scenario file's folder
///   "terrain": { "surface": [a0, a1, …],    z_surf(x) coefficients, lowest degree first,
///                                           or sampled points (see below)
///                "target":  [a0, …],        z_target(x), the same forms
///                "x_min": 4.5, "x_max": 9.5,
///                "max_wall_slope_deg": 35 },   optional: the goal's steepest wall (75 by default)
///   "swing_dig": 0.0,                       ψ while digging, rad
///   "start_q_theta": [ψ, θ_B, θ_A, θ_K],    start at rest, rad
///   "dump": { "swing": 1.5708, "tip": [x, z, θ] },
///   "soil": { "cohesion": 20000, … },       (optional) any keys of the machine file's soil section
///   "friction": { "viscous": [ … ], … },    (optional) any keys of the machine file's friction section
///   "passes": 1,                            dig cycles, integer ≥ 1
///   "sim": { "dt_plant": 0.001, "dt_mpc": 0.02, "horizon": 50 } }
/// @endcode
/// A terrain curve may also be sampled, as a HeightField (a shape-preserving piecewise cubic
/// through the points): `{"points": [[x0, z0], [x1, z1], …]}` inline, or `{"csv": "ground.csv"}`,
/// a file relative to the scenario file's folder (or absolute) with two numeric columns x,z
/// (comma, semicolon, tab or space separated; an optional header line; blank lines and lines
/// starting with '#' skipped). The points need finite values, strictly increasing x, at least
/// two of them, and must cover [x_min, x_max]; beyond the first and last point the curve
/// continues flat.
///
/// Checks beyond the form (each error names the key): the terrain's target below its surface
/// on [x_min, x_max] (Terrain::check), the swings within the machine's limits, the start
/// inside the joint ranges the strokes reach, the dump pose reachable by inverse kinematics
/// with θ ≤ π, the overridden soil and friction valid, passes and horizon positive integers,
/// 0 < dt_plant ≤ dt_mpc with dt_mpc an integer multiple of dt_plant.
///
/// Size bounds, so that a typo cannot ask for hours of simulation or gigabytes of log (each
/// error names the key and the bound): passes ≤ kMaxPasses, horizon ≤ kMaxHorizon,
/// dt_plant in [kMinDtPlant, kMaxDtPlant], dt_mpc ≤ kMaxDtMpc, |x_min|, |x_max| ≤ kMaxTerrainX
/// and x_max − x_min ≥ kMinRegionLength.
///
/// scenario_from_json(), the overload on parsed JSON, is declared in json_value.hpp: this header
/// does not include nlohmann/json.hpp in compiled mode.

#include "excaplan/common.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/io/machine_json.hpp"
#include "excaplan/model/machine_parameters.hpp"
#include "excaplan/sim/plant_parameters.hpp"

#include <optional>
#include <string>

namespace excaplan::io {

inline constexpr int kMaxPasses = 100;             ///< "passes" (excavation stops at 60 in auto mode)
inline constexpr int kMaxHorizon = 1000;           ///< "sim.horizon" (20 times the default 50)
inline constexpr double kMinDtPlant = 1e-4;        ///< "sim.dt_plant", s (a tenth of the default)
inline constexpr double kMaxDtPlant = 0.01;        ///< "sim.dt_plant", s
inline constexpr double kMaxDtMpc = 0.2;           ///< "sim.dt_mpc", s (ten times the default)
inline constexpr double kMaxTerrainX = 100.0;      ///< |"terrain.x_min"|, |"terrain.x_max"|, m
inline constexpr double kMinRegionLength = 0.1;    ///< "terrain.x_max" − "terrain.x_min", m

/// @brief Simulation settings of a scenario (docs/design.md, Scenario files).
struct SimSettings {
  double dt_plant = 0.001;  ///< plant and controller step, s
  double dt_mpc = 0.02;     ///< local-planner period and stage length, s
  int horizon = 50;         ///< MPC stages
};

/// @brief A loaded and checked scenario.
struct Scenario {
  std::string path;            ///< the file, as given to load_scenario()
  std::string name;            ///< "name" or the file's stem
  std::string description;
  std::string machine_source;  ///< "hx300l_class" or the machine file actually read
  MachineParameters machine;   ///< the machine file's machine: what the Model is built from
  /// The machine file's friction and soil sections with the scenario's overrides applied: the
  /// plant's (PlantOptions::parameters), which the Model does not hold.
  PlantParameters plant_parameters;
  global::GlobalTask task;     ///< terrain, dig swing, start, dump
  /// "terrain.max_wall_slope_deg": the steepest wall the goal may have, as
  /// ExcavationGoalOptions::max_wall_slope, rad (unset: its default, 75°; loose soil needs about 35°).
  std::optional<double> max_wall_slope;
  int passes = 1;
  SimSettings sim;
};

/// @brief Loads a scenario file (docs/design.md, Scenario files).
/// @throws excaplan::invalid_argument naming the file and the offending key, or saying that
///         the file cannot be opened or is not valid JSON.
Scenario load_scenario(const std::string& path);

}  // namespace excaplan::io

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/io/scenario_json.hxx"
#endif
