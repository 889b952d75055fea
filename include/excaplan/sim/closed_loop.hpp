#pragma once
/// @file closed_loop.hpp
/// @brief The system of the paper's Fig. 2 in one loop: a reference x_r(t) (the global plan) →
///        local MPC every dt_mpc → FL-PID at the plant rate → plant with friction, FEE soil and
///        payload → momentum observer, whose estimate feeds both the MPC and the controller.
///
/// Information flow is the paper's by default: the MPC, the controller and the observer use the
/// nominal model (no payload) and the measured state only; the plant's disturbances reach them
/// solely through the observer's estimate. With `payload_feedback` their model carries the
/// plant's payload, as an on-board payload weigher would report it.
///
/// The disturbance the observer should estimate is everything the controller's model misses:
/// Delta_nominal = M_m qddot + h_m − J_theta^T u, with qddot the plant's true acceleration and
/// M_m, h_m the model with the payload the controller is given (0 by default). It equals the
/// plant's logged Delta (friction, soil, end stops, injected loads), plus the payload's weight
/// and inertia when the controller is not given it, and is what `ClosedLoopSample::d` reports.
///
/// The controller side (observer, MPC, FL-PID and the coordinate changes between them) is one
/// MotionController (control/motion_controller.hpp), called once per plant step with the
/// measurement after the step and the input the plant applied; this driver adds the plant,
/// the statistics and the log. The driver itself is a simulation harness: it keeps a log in
/// memory (reserved up front) and is not meant for a real-time thread; MotionController is.

#include "excaplan/control/feedback_linearizing_pid.hpp"
#include "excaplan/control/motion_controller.hpp"
#include "excaplan/control/reference_interpolator.hpp"
#include "excaplan/estimation/momentum_observer.hpp"
#include "excaplan/local/constraints.hpp"
#include "excaplan/local/local_planner.hpp"
#include "excaplan/local/reference.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/sim/plant.hpp"

#include <cmath>
#include <functional>
#include <limits>
#include <string>
#include <vector>

namespace excaplan {

/// @brief Settings of ClosedLoop.
struct ClosedLoopOptions {
  double dt_plant = 1e-3;  ///< plant, controller and observer step, s
  double dt_mpc = 0.02;    ///< local-planner period, s (also its stage length)
  local::LocalPlannerOptions local{};
  MomentumObserverOptions observer{};
  FeedbackLinearizingPidOptions controller{};
  /// Feed the observer's estimate to the MPC and the controller (false: both see zero).
  bool use_observer = true;
  /// Give the controller the plant's payload mass (ControllerInput::payload_mass), as an
  /// on-board weigher would: the MPC, the PID and the observer then model the soil's weight and
  /// inertia instead of leaving them to the observer (false: the paper's payload-free model).
  bool payload_feedback = false;
  /// Observer error statistics skip this initial transient, s.
  double observer_warmup = 0.5;
  /// Keep one log sample every this many plant steps (1: every step).
  int log_every = 1;
};

/// @brief One logged plant step (all at the start of the step).
struct ClosedLoopSample {
  double t = 0.0;
  Eigen::Vector4d q_theta, qdot_theta;      ///< true state
  Eigen::Vector4d q_L, qdot_L;              ///< true state in cylinder space
  Eigen::Vector4d u;                        ///< applied (saturated) actuator forces
  Eigen::Vector4d d;                        ///< true disturbance w.r.t. the nominal model (file comment)
  Eigen::Vector4d dh;                       ///< observer estimate Delta_hat
  Eigen::Vector4d q_L_global;               ///< global reference x_r(t), positions
  Eigen::Vector4d q_L_local;                ///< local-plan reference at t, positions
  Eigen::Vector3d tip, tip_global;          ///< tip in F_B (x, y, z) and its global reference
  double power = 0.0;                       ///< u^T qdot_L, W
  Eigen::Vector2d flow = Eigen::Vector2d::Zero();  ///< pump flows, m^3/s
  double payload_kg = 0.0;
  double mpc_solve_ms = -1.0;               ///< solve time when the MPC ran at this step, else -1
  bool saturated = false;
};

/// @brief What the stop test of ClosedLoop::run() sees after each plant step: what a supervisor
///        on the machine would, the measurement at the step's start and the global reference.
struct ClosedLoopProbe {
  double t = 0.0;
  Eigen::Vector4d q_theta = Eigen::Vector4d::Zero();            ///< measured joint angles
  Eigen::Vector4d q_theta_reference = Eigen::Vector4d::Zero();  ///< the global reference's
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();                ///< measured tip in F_B (x, y, z)
  Eigen::Vector3d tip_reference = Eigen::Vector3d::Zero();      ///< its global reference
};

/// @brief A supervisor's test: true stops ClosedLoop::run() after the step.
using ClosedLoopStopTest = std::function<bool(const ClosedLoopProbe&)>;

/// @brief Statistics of a run (the summary keys).
struct ClosedLoopStats {
  std::vector<double> mpc_solve_ms;  ///< every local-plan solve
  std::vector<int> mpc_iterations;   ///< DDP iterations of every local-plan solve
  /// Largest normalised violation (exact formulas of eq. (10)) of the returned local plans,
  /// after the feasibility filter, and of the solver's own plans before it.
  local::FamilyViolation max_violation;
  local::FamilyViolation max_solver_violation;
  /// Of what the plant was given: force and power of the applied input, strokes and pump
  /// flows of the measured state, every plant step.
  local::FamilyViolation max_applied_violation;
  /// First plan-clock time a returned plan, or the applied input or state, exceeded 1e-3
  /// (NaN: never).
  double plan_exceeded_at = std::numeric_limits<double>::quiet_NaN();
  double applied_exceeded_at = std::numeric_limits<double>::quiet_NaN();
  int mpc_calls = 0, mpc_not_solved = 0;
  /// Plans the filter moved, stages it moved, stages with no feasible input (a load beyond
  /// what the cylinders can hold, or a start outside the limits), its largest move.
  int filtered_plans = 0;
  long filtered_stages = 0, infeasible_stages = 0;
  double max_filter_change = 0.0;
  /// Local plans the loop could not use (invalid input or a numerical failure): the controller
  /// then kept tracking the previous plan.
  int mpc_unusable = 0;
  long plant_steps = 0, saturated_steps = 0;
  /// Plant time during which the pumps could not deliver the cylinder speeds the dynamics
  /// asked for, by their flow or their power limit (PlantStepResult::flow_limited_time), s.
  double flow_limited_time = 0.0;
  double tip_square_error_sum = 0.0;
  long tip_samples = 0;
  /// Sums of |Delta_hat - Delta_o|^2 and |Delta_o|^2 after the observer's warm-up, with
  /// Delta_o the disturbance less the pumps' cut (DisturbanceLog::pump), which the observer's
  /// input, the measured actuator force, already contains.
  double observer_error_square_sum = 0.0, disturbance_square_sum = 0.0;
  double simulated_time = 0.0, wall_time = 0.0;
  int plant_failures = 0;

  double tip_rms_error() const noexcept { return tip_samples ? std::sqrt(tip_square_error_sum / tip_samples) : 0.0; }
  double observer_rel_rms_error() const noexcept {
    return disturbance_square_sum > 0.0 ? std::sqrt(observer_error_square_sum / disturbance_square_sum) : 0.0;
  }
  double saturation_fraction() const noexcept { return plant_steps ? double(saturated_steps) / plant_steps : 0.0; }
  double realtime_factor() const noexcept { return wall_time > 0.0 ? simulated_time / wall_time : 0.0; }
  /// @brief Fraction of the local-plan solves that met the solver's own convergence test.
  double converged_fraction() const noexcept {
    return mpc_calls ? double(mpc_calls - mpc_not_solved) / mpc_calls : 0.0;
  }
  /// @brief Quantile q in [0, 1] of the iterations per solve.
  double iterations_quantile(double q) const;
  /// @brief Empty when every returned plan and everything applied stayed within `tolerance`
  ///        (normalised); otherwise one sentence naming what was exceeded, when and, where the
  ///        loop can tell, why.
  std::string limit_report(double tolerance = 1e-3) const;
  /// @brief Adds another run's statistics (e.g. one pass of several) to these.
  void merge(const ClosedLoopStats& other);
  /// @brief Quantile q in [0, 1] of the MPC solve times, ms.
  double solve_ms_quantile(double q) const;
  double solve_ms_mean() const;
  double solve_ms_max() const;
};

/// @brief The closed loop of Fig. 2 around a plant the caller owns.
class ClosedLoop {
 public:
  using Options = ClosedLoopOptions;
  /// Normalised violation beyond which a plan or the applied input counts as exceeding a limit.
  static constexpr double kLimitTolerance = 1e-3;

  /// @param model the nominal model of planner, controller and observer (must outlive this)
  /// @param plant the simulated machine (must outlive this); its current state is the start
  /// @param reference the global reference (must outlive this, or be replaced)
  /// @throws excaplan::invalid_argument for inconsistent options.
  ClosedLoop(const Model& model, Plant& plant, const local::Reference& reference, const Options& options = Options{});

  /// @brief Starts the observer, controller and planner afresh at the plant's current state
  ///        (e.g. after the caller reset the plant for a new pass) with the plan clock at t.
  void restart(double t);

  /// @brief Replaces the reference (the next pass's global plan).
  void set_reference(const local::Reference& reference) noexcept {
    reference_ = &reference;
    controller_.set_reference(reference);
  }

  /// @brief Runs until the plan clock reaches t_end, or until `stop` (if given) returns true
  ///        after a step; appends samples to `log` (if given) and accumulates `stats`.
  /// @return true when `stop` ended the run.
  bool run(double t_end, ClosedLoopStats& stats, std::vector<ClosedLoopSample>* log = nullptr,
           const ClosedLoopStopTest& stop = {});

  double time() const noexcept { return t_; }
  const local::LocalPlanner& planner() const noexcept { return controller_.planner(); }
  /// @brief The observer, as of the last plant step's start: the sample after a step reaches
  ///        it with the next step (MotionController's call order).
  const MomentumObserver& observer() const noexcept { return controller_.observer(); }
  const MotionController& controller() const noexcept { return controller_; }
  const Options& options() const noexcept { return options_; }

  /// @brief The settings of the MotionController a ClosedLoop with options `o` runs.
  static MotionControllerOptions controller_options(const Options& o);

 private:
  static Options checked(const Options& o);
  /// The payload mass the controller is given: the plant's with `payload_feedback`, else 0.
  double controller_payload() const noexcept { return options_.payload_feedback ? plant_->payload_mass() : 0.0; }

  /// Delta w.r.t. the controller's model (payload `model_payload`) over the step just taken,
  /// from the true state at its start (file comment): the plant's Delta plus
  /// M_m qddot + h_m − (M_p qddot + h_p).
  Eigen::Vector4d nominal_disturbance(const Vector8d& x, const DisturbanceLog& truth, const Eigen::Vector4d& u,
                                      double model_payload) const noexcept;

  const Model* model_;
  Plant* plant_;
  const local::Reference* reference_;
  Options options_;
  MotionController controller_;
  local::PhysicalConstraints constraints_;
  ControllerOutput out_;
  Eigen::Vector4d u_applied_ = Eigen::Vector4d::Zero();  // the plant's input over the last step
  double t_ = 0.0, t_restart_ = 0.0;
  long steps_ = 0;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/closed_loop.hxx"
#endif
