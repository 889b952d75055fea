#pragma once
/// @file excavation.hpp
/// @brief Excavation to a target, pass after pass (paper section V: deep targets are reached
///        by repetition): for each pass a window and layer of the material left above the
///        achievable goal, the global plan on the ground as the plant has cut it, the closed
///        loop of Fig. 2 along it, the bucket emptied at the dump pose outside the dig region.
///        docs/excavation.md describes the choices.

#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/sim/closed_loop.hpp"
#include "excaplan/sim/excavation_goal.hpp"
#include "excaplan/sim/layer_depth.hpp"
#include "excaplan/sim/pass_planner.hpp"
#include "excaplan/sim/plant.hpp"

#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace excaplan {

/// @brief How an excavation run ended.
enum class ExcavationStatus {
  target_reached,   ///< soil left above the goal < remaining_fraction of a bucket, every point within grade_tolerance
  stalled,          ///< two passes in a row each removed < stall_fraction of a bucket
  max_passes,       ///< the passes asked for ran out first
  plan_failed,      ///< a global plan failed (`message` says which phase and why)
  plant_failed,     ///< the plant rejected a command
  limits_exceeded,  ///< a returned local plan, the applied input or the measured state beyond a limit by > 1e-3
};

/// @brief "target_reached", "stalled", …
const char* to_string(ExcavationStatus status) noexcept;

/// @brief Settings of simulate_excavation().
struct ExcavationOptions {
  /// Passes to run; 0: until target_reached or stalled, at most max_auto_passes.
  int passes = 1;
  int max_auto_passes = 60;
  nlp::Backend backend = nlp::Backend::ipopt;
  global::GlobalPlannerOptions planner{};
  ClosedLoopOptions loop{};
  PlantOptions plant{};
  ExcavationGoalOptions goal{};
  PassPlannerOptions pass{};
  /// false: every pass plans on the whole dig region down to the target, as the paper's single
  /// dig does (the first pass on the task's own terrain, later ones on the ground as cut).
  bool pass_planning = true;
  /// With pass planning, the dig NLP's longest tip step (DigOptions::max_step, the smaller of
  /// the two), m: between waypoints far apart the timed reference leaves the floor.
  double dig_max_step = 0.3;
  /// With pass planning, the dig NLP's largest bucket rake (DigOptions::max_rake, the smaller of
  /// the two), rad: a dive down a far wall with the heel leading meets several times the
  /// resistance, which pushes the tip into the wall.
  double dig_max_rake = 85.0 * M_PI / 180.0;
  /// With pass planning, the approach's extra clearance samples next to the dig's start
  /// (TransferOptions::clearance_contact_samples, the larger of the two): a dig that starts at
  /// the foot of a wall left by an earlier pass has the approach cut its top otherwise.
  int approach_contact_samples = 3;
  /// With pass planning, the dig reference is the shape-preserving spline
  /// (WaypointTimingOptions::shape_preserving), which does not bend past the floor at a corner.
  bool shape_preserving_dig = true;
  /// With pass planning, the dig NLP's barrier update (Ipopt's mu_strategy, "monotone" or
  /// "adaptive"; empty: the planner's own). On cut ground the adaptive rule saves few iterations
  /// and pays several solves for each (docs/design.md, Solver settings).
  std::string pass_dig_mu_strategy = "monotone";
  /// With pass planning, the dig NLP's heel screening (DigOptions::heel_screen; negative: the
  /// planner's own, 8 lines; 0: none). On cut ground the screened optimum often violates a heel
  /// line and the full solve starts again; neither choice is faster on every job
  /// (docs/design.md, Solver settings).
  int pass_dig_heel_screen = -1;
  double settle_time = 1.0;         ///< closed loop kept running after the global plan ends, s
  double grade_tolerance = 0.10;    ///< target_reached: every point within this of the goal, m
  double remaining_fraction = 0.05; ///< target_reached: soil above the goal below this × V_max
  double stall_fraction = 0.10;     ///< a pass removing less than this × V_max counts toward stalled
  /// Re-plan (once, on a finer height field) when the plan's swept volume and the one its path
  /// cuts from the real ground differ by more than this fraction.
  double volume_check = 0.10;
  /// When a window's plans fail, the pass tries up to this many other windows (the failed ones
  /// set aside until a pass succeeds) before it reports plan_failed.
  int window_retries = 2;
  /// Each pass's layer is at most as deep as the earthmoving equation, with the site's soil,
  /// lets the cylinders hold at a digging pose (sim/layer_depth.hpp).
  bool force_limited_layers = true;
  LayerDepthOptions layer_force{};
  /// With force-limited layers, a pass whose planned dig needs more than force_check_fraction
  /// of a cylinder's force at one of its waypoints (dig_force_usage, the planning soil)
  /// re-plans on a layer thinned by layer_force.force_fraction / usage, up to force_replans
  /// times. The layer cap assumes one rake; the dig curls the bucket, and at a low rake the
  /// soil pushes it down harder than the boom can hold. 1: the static forces alone exceed a
  /// limit, which the closed loop cannot hold either (docs/excavation.md, The next pass).
  int force_replans = 2;
  double force_check_fraction = 1.0;
  /// The soil the pass planner assumes, as a site survey would give it; unset: the plant's own
  /// (plant.parameters.soil), which is exact knowledge of the simulated truth.
  std::optional<Soil> planning_soil;
  /// The pass guard (docs/excavation.md, The pass guard), m: a pass stops, holds still for
  /// guard_hold_time, lifts the bucket out at the careful speed and dumps when the cutting tip
  /// is more than guard_depth below the goal (guard_outside_depth beyond the region, where the
  /// goal is the ground) and more than guard_offset deeper below it than its reference (a plan
  /// that dips below the goal is not the tracking's fault); or, where finite, more than
  /// guard_tracking_error off its reference. guard_depth leaves the stop room within
  /// grade_tolerance. Infinity: off.
  double guard_depth = 0.08;
  double guard_outside_depth = 0.15;
  double guard_offset = 0.04;
  double guard_tracking_error = std::numeric_limits<double>::infinity();
  double guard_hold_time = 0.3;  ///< s
  /// The next pass over a window the guard stopped digs at this fraction of the usual speed
  /// (WaypointTimingOptions::speed_factor) and enters the soil from rest: the soil's force
  /// then builds up no faster than the observer follows it.
  double guard_speed_factor = 0.5;
  double terrain_spacing = 0.02;    ///< grid of the plant's height profile, m
  bool keep_log = true;             ///< keep every ClosedLoopSample (one per log_every plant steps)

  /// @throws excaplan::invalid_argument naming the first bad option.
  void check() const;
};

/// @brief Why a pass re-planned: its first plan's volume disagreed with what its path cuts
///        from the ground (by more than ExcavationOptions::volume_check), that plan failed, or
///        its dig needed more force than the layer cap allows (ExcavationOptions::force_replans).
enum class ReplanCause { none, volume, failed, force };

/// @brief "none", "volume", "failed" or "force".
inline const char* to_string(ReplanCause cause) noexcept {
  switch (cause) {
    case ReplanCause::none: return "none";
    case ReplanCause::volume: return "volume";
    case ReplanCause::failed: return "failed";
    case ReplanCause::force: return "force";
  }
  return "unknown";
}

/// @brief Why the pass guard stopped a pass (ExcavationOptions::guard_depth).
enum class PassStop { none, below_goal, off_reference };

/// @brief "none", "below_goal" or "off_reference".
inline const char* to_string(PassStop stop) noexcept {
  switch (stop) {
    case PassStop::none: return "none";
    case PassStop::below_goal: return "below_goal";
    case PassStop::off_reference: return "off_reference";
  }
  return "unknown";
}

/// @brief One pass.
struct PassResult {
  global::GlobalPlan plan;  ///< the global plan it followed
  PassWindow window;        ///< where and how deep it dug
  int replans = 0;          ///< re-plans (volume check, failed plans, other windows)
  /// Why the pass re-planned (none when it did not).
  ReplanCause replan_cause = ReplanCause::none;
  double plan_time = 0.0;   ///< wall-clock time of its global plans (re-plans included), s
  /// Where plan_time went, summed over its global plans (re-plans included): the dig NLP
  /// (its starting point included) and the two transfers, s; and their Ipopt/NLopt iterations.
  double dig_time = 0.0, transfer_time = 0.0;
  double dig_guess_time = 0.0;  ///< of dig_time, the dig's starting points, s
  int dig_iterations = 0, transfer_iterations = 0;
  /// The plan's swept volume, and what its tip path cuts from the real ground (capped at the
  /// bucket's capacity), m³.
  double planned_volume = 0.0, predicted_volume = 0.0;
  /// dig_force_usage() of the kept plan with the planning soil (0 when not checked).
  double force_usage = 0.0;
  double volume = 0.0;          ///< soil in the bucket at the end of the pass (dumped), m³
  double removed_volume = 0.0;  ///< the ground's loss of volume in this pass, m³
  double remaining_volume = 0.0;  ///< soil left above the goal after it, m³
  GoalGap gap;                  ///< the ground against the goal after it
  double start_time = 0.0, end_time = 0.0;  ///< plan clock, s
  /// The pass guard: why it stopped the pass (none: it ran to its end), when, and the carry to
  /// the dump pose after the lift out (its plan time is in plan_time and transfer_time).
  PassStop stop = PassStop::none;
  double stop_time = 0.0;
  global::TransferPlan retreat;
  ClosedLoopStats stats;        ///< the closed loop of this pass
};

/// @brief The whole run.
struct ExcavationResult {
  ExcavationStatus status = ExcavationStatus::max_passes;
  std::string message;
  ExcavationGoal goal;  ///< the achievable goal of the first ground
  std::vector<PassResult> passes;
  ClosedLoopStats stats;  ///< every pass's closed loop
  std::vector<ClosedLoopSample> log;
  std::vector<int> log_pass;            ///< pass of each log sample (1-based)
  std::vector<HeightProfile> surfaces;  ///< the plant's ground before the first pass and after each
  /// Soil balance over the run, m³: ground + bucket + dumped (+ spilled while swung away from
  /// the dig plane), after minus before (0 up to rounding).
  double volume_balance = 0.0;
  double total_volume() const;  ///< dumped, m³
  bool ok() const noexcept {
    return status == ExcavationStatus::target_reached || status == ExcavationStatus::max_passes;
  }
};

/// @brief Largest height of `surface` above the target over the region (0 when reached).
double gap_to_target(const HeightProfile& surface, const Terrain& terrain);

/// @brief The global planner's settings simulate_excavation() plans with: options.planner, and
///        with pass planning the bounded dig steps and rake, the shape-preserving dig timing, the pass
///        dig's barrier update and heel screening (ExcavationOptions::dig_max_step,
///        shape_preserving_dig, pass_dig_mu_strategy, pass_dig_heel_screen).
global::GlobalPlannerOptions pass_planner_options(const ExcavationOptions& options);

/// @brief The ground a pass's transfers keep clear of (GlobalTask::ground): the pass's surface
///        over its window, `ground` (as cut) up to 3 m beyond the region elsewhere. A
///        TransferGround holds a terrain level beyond its region, which beyond a window's edge
///        can lie below the soil standing there.
HeightField pass_transfer_ground(const HeightProfile& ground, const Terrain& pass, const Terrain& region);

/// @brief Runs the passes (file comment). Called once per finished pass, `on_pass` may report
///        progress. Planning failures come back in the status; bad set-up throws.
ExcavationResult simulate_excavation(const Model& model, const global::GlobalTask& first_task,
                                     const ExcavationOptions& options,
                                     const std::function<void(const PassResult&, int)>& on_pass = {});

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/excavation.hxx"
#endif
