#pragma once
/// @file excavation.hpp
/// @brief Dig cycles end to end (paper section V, SPEC §4 and §8): for each pass, the global
///        plan on the current surface, then the closed loop of Fig. 2 along it; after the pass
///        the bucket is emptied at the dump pose, the cut surface is refit as a polynomial and
///        the next pass starts from where the machine stands — until the target is reached or
///        the passes run out (the paper says deep targets are reached by repetition).

#include "excaplan/env/terrain.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/sim/closed_loop.hpp"
#include "excaplan/sim/plant.hpp"

#include <functional>
#include <string>
#include <vector>

namespace excaplan {

/// @brief Settings of simulate_excavation().
struct ExcavationOptions {
  int passes = 1;
  nlp::Backend backend = nlp::Backend::ipopt;
  global::GlobalPlannerOptions planner{};
  ClosedLoopOptions loop{};
  PlantOptions plant{};
  double settle_time = 1.0;        ///< closed loop kept running after the global plan ends, s
  double target_tolerance = 0.05;  ///< the target counts as reached within this height, m
  int refit_degree = 6;            ///< degree of the polynomial refit of the cut surface
  double terrain_spacing = 0.02;   ///< grid of the plant's height profile, m
  bool keep_log = true;            ///< keep every ClosedLoopSample (one per log_every plant steps)
};

/// @brief One pass.
struct PassResult {
  global::GlobalPlan plan;  ///< the global plan it followed
  double volume = 0.0;      ///< soil in the bucket at the end of the pass, m³
  double gap_after = 0.0;   ///< largest height of the surface above the target after it, m
  double start_time = 0.0;  ///< plan clock at its start, s
};

/// @brief The whole run.
struct ExcavationResult {
  /// ok, target_reached, plan_failed, plant_failed, limits_exceeded (a returned local plan,
  /// or the applied input or the measured state, beyond a limit by more than 1e-3: `message`
  /// says which, when and why)
  std::string status = "ok";
  std::string message;
  std::vector<PassResult> passes;
  ClosedLoopStats stats;
  std::vector<ClosedLoopSample> log;
  std::vector<int> log_pass;               ///< pass of each log sample (1-based)
  std::vector<HeightProfile> surfaces;     ///< the plant's surface before the first pass and after each
  double total_volume() const;
  bool ok() const { return status == "ok" || status == "target_reached"; }
};

/// @brief Largest height of `surface` above the target over the region (0 when reached).
double gap_to_target(const HeightProfile& surface, const Terrain& terrain);

/// @brief The surface of `profile` over the task's region as a polynomial for the next plan:
///        a least-squares fit raised to at most 1 cm below the profile (so the next plan never
///        meets more soil than it planned for: a fit below the surface made the machine cut
///        deeper than its plan, beyond its force limits, and stall), and raised further where
///        it would dip below the target (the planner requires z_target <= z_surf). The price is
///        air: a degree-6 polynomial cannot follow a trench, so later passes fill less.
Terrain refit_terrain(const HeightProfile& profile, const Terrain& region, int degree);

/// @brief Runs the passes (file comment). Called once per finished pass, `on_pass` may report
///        progress. Planning failures come back in the status; bad set-up throws.
ExcavationResult simulate_excavation(const Model& model, const global::GlobalTask& first_task,
                                     const ExcavationOptions& options,
                                     const std::function<void(const PassResult&, int)>& on_pass = {});

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/excavation.hxx"
#endif
