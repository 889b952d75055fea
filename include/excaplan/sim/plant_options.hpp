#pragma once
/// @file plant_options.hpp
/// @brief Settings of the plant simulator (plant.hpp): the injected disturbance, the stroke end
///        stops, the sensor noise and PlantOptions, which gathers them with the plant's friction
///        and soil data (PlantParameters) and the settings of their force laws.

#include "excaplan/common.hpp"
#include "excaplan/env/cylinder_friction.hpp"
#include "excaplan/env/soil.hpp"
#include "excaplan/sim/plant_parameters.hpp"

#include <functional>
#include <limits>

namespace excaplan {

/// @brief An injected joint-space disturbance Delta_ext(t, q, qdot) for tests: the sum of a
///        constant, a sinusoid, a load step (e.g. a buried rock) and an optional callback.
struct ExternalDisturbance {
  Eigen::Vector4d constant = Eigen::Vector4d::Zero();
  /// amplitude · sin(2π t / period + phase), per joint
  Eigen::Vector4d sine_amplitude = Eigen::Vector4d::Zero();
  double sine_period = 1.0;  ///< s
  Eigen::Vector4d sine_phase = Eigen::Vector4d::Zero();
  /// step_value for t ∈ [step_time, step_time + step_duration)
  Eigen::Vector4d step_value = Eigen::Vector4d::Zero();
  double step_time = std::numeric_limits<double>::infinity();
  double step_duration = std::numeric_limits<double>::infinity();
  /// Optional Delta(t, q_theta, qdot_theta); must not throw (called from noexcept code).
  std::function<Eigen::Vector4d(double, const Eigen::Vector4d&, const Eigen::Vector4d&)> callback;

  /// @brief Delta_ext at time t and state (q, qdot).
  Eigen::Vector4d evaluate(double t, const Eigen::Vector4d& q, const Eigen::Vector4d& qdot) const noexcept;
};

/// @brief Stroke end stops (docs/plant.md, Stroke end stops).
struct EndStopOptions {
  bool enabled = true;
  double stiffness = 1e8;      ///< k, N/m (swing N·m/rad)
  double damping_ratio = 0.7;  ///< zeta; 0 makes the stop conservative
  double onset = 1e-3;         ///< delta_s of the C¹ onset, m (swing rad)
};

/// @brief Gaussian noise added to the measured state (measured_state()).
struct SensorNoise {
  Eigen::Vector4d position_std = Eigen::Vector4d::Zero();  ///< rad
  Eigen::Vector4d velocity_std = Eigen::Vector4d::Zero();  ///< rad/s
  unsigned seed = 1;
};

/// @brief Settings of Plant. `PlantOptions::passive()` switches off everything dissipative.
struct PlantOptions {
  double dt = 1e-3;             ///< default step, s
  bool friction = true;         ///< cylinder friction (docs/design.md, Plant)
  bool soil = true;             ///< FEE soil force (docs/design.md, Plant)
  bool payload = true;          ///< digging gathers soil into the bucket (its mass enters eq. 2)
  bool terrain_cut = true;      ///< a finished dig lowers the surface the soil force sees
  /// The friction and soil data (plant truth; the Model has none). Default: the
  /// `hx300l_class` machine file's; a machine or scenario file's are io::Scenario's
  /// `plant_parameters` or io::load_plant_parameters().
  PlantParameters parameters{};
  CylinderFrictionOptions friction_options;
  SoilModelOptions soil_options;
  EndStopOptions end_stop;
  ExternalDisturbance external;
  SensorNoise noise;
  double terrain_spacing = 0.02;  ///< grid of the default flat terrain, m
  /// The cylinder speeds are limited by the pumps' flow and power (sim/pump_limit.hpp).
  bool pump_limits = true;
  /// Substeps: each step takes n RK4 substeps of dt/n, with n the smallest count that keeps
  /// lambda · dt/n ≤ substep_stability for the step's stiffness estimate lambda (friction and
  /// soil slopes through the inverse mass; RK4's real-axis limit is 2.785), capped at
  /// max_substeps (a capped step is reported in PlantStepResult and PlantCounters).
  double substep_stability = 2.0;
  int max_substeps = 64;
  /// Soil spilled from a full bucket falls on the profile ahead of the tip over at least
  /// spill_spread (m), and over a longer length when the heap there would otherwise stand
  /// steeper than its angle of repose (rad): length ≥ sqrt(2 A / tan(repose)) for a heap of
  /// area A ahead of the tip.
  double spill_spread = 0.1;
  double spill_repose_angle = 0.6;

  /// @brief No friction, soil, payload, cut or pump limits; conservative end stops (for energy
  ///        tests).
  static PlantOptions passive() {
    PlantOptions o;
    o.friction = o.soil = o.payload = o.terrain_cut = o.pump_limits = false;
    o.end_stop.damping_ratio = 0.0;
    return o;
  }
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/plant_options.hxx"
#endif
