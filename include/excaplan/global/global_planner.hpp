#pragma once
/// @file global_planner.hpp
/// @brief The global planner of paper section III: phase 2 (dig, section III-A) first, then
///        its timing, then phases 1 and 3 (eqs. (7)–(9)) with boundary values that match the
///        timed dig, stitched into one GlobalTrajectory.
///
/// Order and joins. The dig fixes where phase 1 must end (L_0 at ψ_dig) and phase 3 must start
/// (L_n₂), and the timed dig spline fixes the velocities there. Join velocities
/// (`JoinVelocity::continuous`, the default): the natural spline's end velocities through the
/// timed waypoints (what the dig "wants" to move at), scaled into speed_factor of the velocity
/// limits and into the smaller of the timing's flow_factor and the transfers' flow_fraction of
/// the pump flow limits (when those transfers bound the flows), and clipped per coordinate
/// so that the Bernstein control point behind the join (β₇ of phase 1, β₁ of phase 3, which
/// moves by T q̇/8) stays inside the strokes for transfers up to `join_room_duration` (a dig
/// that starts at a stroke end, as on this machine's far reach, starts with that cylinder at
/// rest); at the phase-3 join, a velocity that would open the bucket (θ̇ < 0, forbidden by
/// eq. (9)) is zeroed, and one that would curl β₁ beyond θ = π within join_room_duration is
/// scaled down. The spline is then the clamped C²
/// spline with exactly these end velocities, so position and velocity are continuous.
/// `JoinVelocity::zero` stops at both joins instead.
///
/// Ground. Both transfers keep tip and heel above the terrain (TransferTask::ground,
/// global/transfer_ground.hpp): phase 1 above the surface, ending on it at the dig start;
/// phase 3 starting on it at the dig end, above the surface lowered by the trench the dig
/// has cut (its tip path, near the dig's swing angle only).
///
/// Eq. (9)'s lower bound is θ_lo = min(θ_n₂, θ_dump): the paper's θ_0 = θ_n₂ would make a
/// dump pose with a smaller θ than the dig ended with infeasible (the shipped scenarios dump at
/// θ = 2.9 = θ_full, which the dig reaches to within rounding).
///
/// Errors. Inputs are checked at set-up and throw excaplan::invalid_argument (start outside
/// the joint ranges, dump pose unreachable or θ_dump > π, swing outside its limits, terrain
/// checks, bad options). Solver outcomes never throw: GlobalPlan::status is the first phase
/// that failed (phase 2 first: without a dig there is nothing to join, so phases 1 and 3 are
/// not attempted).

#include "excaplan/common.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/global/dig_planner.hpp"
#include "excaplan/global/transfer_options.hpp"
#include "excaplan/global/transfer_planner.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/global/backends.hpp"
#include "excaplan/nlp/status.hpp"
#include "excaplan/trajectory/global_trajectory.hpp"
#include "excaplan/trajectory/waypoint_timing.hpp"

#include <Eigen/Core>

#include <array>
#include <chrono>
#include <cmath>
#include <string>
#include <optional>
#include <vector>

namespace excaplan::global {

/// @brief What one dig cycle must do (docs/design.md, Scenarios): terrain, dig swing, start and
///        dump.
struct GlobalTask {
  Terrain terrain;                                    ///< surface, target and region (eq. (5))
  double swing_dig = 0.0;                             ///< ψ during the dig, rad
  Eigen::Vector4d start_q_theta = Eigen::Vector4d::Zero();  ///< start configuration, at rest
  double dump_swing = M_PI / 2;                       ///< ψ at the dump pose, rad
  Eigen::Vector3d dump_tip{6.0, 3.0, 2.9};            ///< dump tip pose [x, z, θ] in F_C
  /// The ground the transfers keep the bucket above, wider than the dig region (unset: the
  /// terrain's surface, held level beyond the region). A pass planned on a window of a cut
  /// site needs it: beyond the window the ground can stand higher than at the window's edge.
  std::optional<HeightField> ground;
};

/// @brief Velocity at the joins of phase 2 with phases 1 and 3.
enum class JoinVelocity {
  zero,        ///< stop at both joins
  continuous,  ///< move through them at the timed dig's own end velocities (clipped, see above)
};

inline const char* to_string(JoinVelocity v) noexcept {
  return v == JoinVelocity::zero ? "zero" : "continuous";
}

/// @brief Settings of the global planner.
struct GlobalPlannerOptions {
  DigOptions dig;                   ///< phase 2
  TransferOptions approach;         ///< phase 1
  TransferOptions carry;            ///< phase 3
  WaypointTimingOptions timing;     ///< phase-2 timing
  JoinVelocity join_velocity = JoinVelocity::continuous;
  /// Transfers may last this long, s, before a join velocity pushes a control point out of
  /// the strokes (the clipping rule above).
  double join_room_duration = 12.0;
};

/// @brief The plan of one dig cycle.
struct GlobalPlan {
  nlp::Status status = nlp::Status::backend_error;
  std::string message;          ///< which phase failed and why (empty when all succeeded)
  DigPlan dig;                  ///< phase 2
  TransferPlan approach;        ///< phase 1
  TransferPlan carry;           ///< phase 3
  CubicSpline4 dig_spline;      ///< the timed phase 2 (its own clock starts at 0)
  GlobalTrajectory trajectory;  ///< phases 1–3 stitched (valid when has_trajectory)
  bool has_trajectory = false;
  double volume = 0.0;          ///< V = min(V_swept, V_cap) of the dig, m³
  double swept_volume = 0.0;    ///< V_swept, m³
  double capacity = 0.0;        ///< V_max of the bucket, m³ (for V / V_max)
  std::array<double, 3> durations{};    ///< T₁, T₂, T₃, s
  std::array<double, 3> phase_times{};  ///< wall-clock planning time of phases 1, 2, 3, s
  double plan_time = 0.0;       ///< wall-clock time of the whole plan (all phases, timing, stitching), s
  /// Sum of the three phase objectives (eq. (4) for phase 2, eq. (8)'s force integral plus
  /// the time term for phases 1 and 3); each phase's own is in its result.
  double objective = 0.0;
  Eigen::Vector4d q_start = Eigen::Vector4d::Zero();  ///< q_L at the start
  Eigen::Vector4d q_dump = Eigen::Vector4d::Zero();   ///< q_L at the dump pose
  Eigen::Vector4d join_velocity_dig_start = Eigen::Vector4d::Zero();  ///< q̇_L at the 1–2 join
  Eigen::Vector4d join_velocity_dig_end = Eigen::Vector4d::Zero();    ///< q̇_L at the 2–3 join
  double theta_lower = 0.0;     ///< θ_lo of eq. (9) in phase 3

  bool success() const noexcept { return nlp::is_success(status); }
};

/// @brief Runs phases 2, 1 and 3 and stitches them (see the file comment).
class GlobalPlanner {
 public:
  /// @throws excaplan::invalid_argument for bad options (checked here and by the phases).
  explicit GlobalPlanner(const Model& model, GlobalPlannerOptions options = {});

  const GlobalPlannerOptions& options() const noexcept { return options_; }
  const Model& model() const noexcept { return model_; }

  /// @brief The start configuration in cylinder space.
  /// @throws excaplan::invalid_argument when q_θ is not finite or outside the joint ranges the
  ///         strokes reach (and the swing limits).
  Eigen::Vector4d start_lengths(const GlobalTask& task) const;

  /// @brief The dump pose in cylinder space by inverse kinematics.
  /// @throws excaplan::invalid_argument when unreachable, outside the strokes, θ > π or the
  ///         swing outside its limits.
  Eigen::Vector4d dump_lengths(const GlobalTask& task) const;

  /// @brief Plans one dig cycle: phase 2, its timing, phases 1 and 3, stitching.
  /// @throws excaplan::invalid_argument for bad inputs (see the file comment); never for
  ///         solver outcomes.
  GlobalPlan plan(const GlobalTask& task, nlp::Backend backend) const;

  /// @brief Phases 1 and 3 and the stitching for a given dig plan (what plan() does after
  ///        phase 2; for re-planning the transfers, and for tests with a scripted dig).
  /// @throws as plan(), and for a dig with other than ≥ 2 finite waypoints when its status
  ///         is a success.
  GlobalPlan plan_transfers(const GlobalTask& task, const DigPlan& dig, nlp::Backend backend) const;

  /// @brief The join velocities for timed dig waypoints (the rule of the file comment).
  void join_velocities(const std::vector<Eigen::Vector4d>& waypoints, Eigen::Vector4d& v_start,
                       Eigen::Vector4d& v_end) const;

 private:
  using Clock = std::chrono::steady_clock;
  static double seconds(Clock::time_point since);

  void check_task(const GlobalTask& task) const;

  // Timing, phases 1 and 3, stitching; out.dig, q_start and q_dump are set.
  void finish(const GlobalTask& task, nlp::Backend backend, GlobalPlan& out, Clock::time_point start) const;

  double bucket_angle(const Eigen::Vector4d& q_L) const;

  const Model& model_;
  GlobalPlannerOptions options_;
};

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/global_planner.hxx"
#endif
