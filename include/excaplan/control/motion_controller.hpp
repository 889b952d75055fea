#pragma once
/// @file motion_controller.hpp
/// @brief The one object that drives a machine: the controller side of the paper's Fig. 2
///        (local MPC every dt_mpc, FL-PID at the controller rate, momentum observer), fed with
///        measurements and returning the command, like a trajectory generator that is called
///        once per control period.
///
/// @code
///   excaplan::MotionController mc(model);            // options: periods, MPC, observer, PID
///   mc.set_reference(global_plan.trajectory);         // copied; or any local::Reference
///   mc.reset({t, q, qdot, u_zero});                   // the state the machine starts from
///   excaplan::ControllerOutput out;
///   for (;;) {                                        // every dt, in the real-time thread
///     const excaplan::ControllerInput in{t, q_measured, qdot_measured, u_applied_last};
///     mc.update(in, out);                             // noexcept, allocation-free
///     u_applied_last = machine.apply(out.u);          // what the actuators really exerted
///     t += dt;
///   }
/// @endcode
///
/// One update() does, in this order:
///  1. the observer step to the new sample: MomentumObserver::update(q, qdot, u_applied, dt)
///     (every component's model carries in.payload_mass)
///     with in.u_applied the actuator force over the period that just ended (skipped by the
///     first call after construction or reset(): the observer starts at that sample);
///  2. Delta_hat = observer estimate (zero without `use_observer`);
///  3. every dt_mpc / dt calls (the first call after reset() included): the local plan from
///     x_L = [q_L; J_theta qdot] and Delta_hat_L = J_L^T Delta_hat; a usable plan's knots go
///     into the ReferenceInterpolator, an unusable one leaves the previous plan in place;
///  4. the joint reference at in.t (no plan yet: hold the measured pose at rest);
///  5. the FL-PID command u for (q, qdot), the reference and Delta_hat.
///
/// Call order. Call update() exactly once per controller period dt with the measurement of
/// that instant and the command that was applied since the previous call; then apply out.u for
/// one period. The observer's update for a sample therefore happens at the start of the call
/// that receives the sample — in ClosedLoop's original loop it happened at the end of the
/// previous iteration, after the plant step, with the same sample and the same applied u, and
/// the observer is read only after it: a plant driven this way gives the same numbers,
/// bit for bit (tests/control/test_motion_controller.cpp). The period is fixed: the observer
/// and the PID integrate over `dt`, and the MPC is scheduled by counting calls; in.t is the
/// planner's clock (the reference's time, and the interpolator's).
///
/// Invalid input. A non-finite t, q or qdot (or u_applied, when the observer needs it), or a
/// negative or non-finite payload_mass, returns ControllerStatus::invalid_input without
/// touching the observer, the PID or the planner: out.u is the holding force at the last valid
/// pose and payload, J_theta^{-T} (G(q) − Delta_hat) (clamped to
/// the force limits when the PID saturates), or zero if no valid sample was seen since reset;
/// every output is finite. The next valid call advances the observer over the whole gap, and
/// an MPC call that fell due during the gap runs then.
///
/// Real-time contract: update() is noexcept and allocation-free (the knot matrices and every
/// component's storage are allocated by the constructor); set_reference(GlobalTrajectory)
/// and the constructor allocate and may throw; reset() throws only for a non-finite state.

#include "excaplan/common.hpp"
#include "excaplan/control/feedback_linearizing_pid.hpp"
#include "excaplan/control/reference_interpolator.hpp"
#include "excaplan/estimation/momentum_observer.hpp"
#include "excaplan/local/local_planner.hpp"
#include "excaplan/local/reference.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/solver/solve_status.hpp"
#include "excaplan/local/global_reference.hpp"
#include "excaplan/trajectory/global_trajectory.hpp"

#include <memory>
#include <ostream>

namespace excaplan {

/// @brief Settings of MotionController (the defaults are ClosedLoopOptions').
struct MotionControllerOptions {
  double dt = 1e-3;       ///< controller period: observer and PID step, s
  double dt_mpc = 0.02;   ///< local-planner period and stage length, s; a whole multiple of dt
  local::LocalPlannerOptions local{};  ///< `local.dt` is ignored: dt_mpc is the stage length
  MomentumObserverOptions observer{};
  FeedbackLinearizingPidOptions controller{};
  /// Feed the observer's estimate to the MPC and the PID (false: both see zero; the observer
  /// still runs).
  bool use_observer = true;
};

/// @brief One measurement, at the start of a control period.
struct ControllerInput {
  double t = 0.0;  ///< time on the reference's clock, s
  Eigen::Vector4d q_theta = Eigen::Vector4d::Zero();     ///< measured joint angles
  Eigen::Vector4d qdot_theta = Eigen::Vector4d::Zero();  ///< measured joint rates
  /// The actuator forces over the period that just ended, [T_U, F_B, F_A, F_K], as the machine
  /// measured them (cylinder pressures; in simulation PlantStepResult::actuator_force()): what
  /// the observer needs. The command is a fallback that makes the observer read a flow-starved
  /// pump as a load. Ignored by the first call after reset().
  Eigen::Vector4d u_applied = Eigen::Vector4d::Zero();
  /// Soil in the bucket, kg, as the machine estimates it (an on-board payload weigher, the dig
  /// plan's volume): the observer, the MPC and the PID then model its weight and inertia.
  /// 0, the paper's nominal model, leaves the whole payload to the observer as a disturbance.
  /// Finite and >= 0.
  double payload_mass = 0.0;
};

/// @brief What update() decided.
struct ControllerOutput {
  Eigen::Vector4d u = Eigen::Vector4d::Zero();  ///< command for the actuators (as ClosedLoop gives Plant::step)
  Eigen::Vector4d disturbance_estimate = Eigen::Vector4d::Zero();  ///< Delta_hat used this call, joint space
  JointReference reference;  ///< joint reference tracked this call
  /// Measured state in cylinder space, [q_L; qdot_L] (what the MPC sees; the last valid one
  /// after invalid input).
  Eigen::Matrix<double, 8, 1> x_L = Eigen::Matrix<double, 8, 1>::Zero();
  bool replanned = false;      ///< the MPC ran this call
  double mpc_solve_time = 0.0; ///< wall-clock s of this call's MPC solve (0 when it did not run)
  /// Status of the last MPC solve (this call's when `replanned`); invalid_input before any.
  solver::Status mpc_status = solver::Status::invalid_input;
  /// The planner's last plan (this call's when `replanned`), or nullptr when the MPC has not
  /// run since construction or reset(). Valid until the next update(), reset() or set_reference().
  const local::LocalPlan* plan = nullptr;
};

/// @brief Outcome of MotionController::update().
enum class ControllerStatus {
  ok,
  replanned_unusable,  ///< the MPC failed this call (invalid input, numerical error): tracking the previous plan
  holding,             ///< no usable plan yet: holding the measured pose at rest (wins over replanned_unusable)
  invalid_input,       ///< non-finite input: holding force at the last valid pose (file comment)
};

inline const char* to_string(ControllerStatus s) noexcept {
  switch (s) {
    case ControllerStatus::ok: return "ok";
    case ControllerStatus::replanned_unusable: return "replanned_unusable";
    case ControllerStatus::holding: return "holding";
    case ControllerStatus::invalid_input: return "invalid_input";
  }
  return "unknown";
}
inline std::ostream& operator<<(std::ostream& os, ControllerStatus s) { return os << to_string(s); }

/// @brief Local MPC + momentum observer + FL-PID behind one update() (file comment).
///
/// Not copyable or movable (the planner keeps pointers into it).
class MotionController {
 public:
  using Options = MotionControllerOptions;

  /// @param model the nominal model of planner, observer and PID (must outlive this)
  /// @throws excaplan::invalid_argument for a dt that is not positive, a dt_mpc that is not a
  ///         whole multiple of it, or options a component rejects.
  explicit MotionController(const Model& model, const Options& options = Options{});
  MotionController(const MotionController&) = delete;
  MotionController& operator=(const MotionController&) = delete;

  /// @brief Tracks `reference` (kept by reference: it must outlive this or be replaced). The
  ///        current plan and the MPC's warm start are kept; before any reference, the MPC
  ///        cannot plan and update() holds still.
  void set_reference(const local::Reference& reference) noexcept;
  /// @brief Tracks a copy of `trajectory`, its t = 0 at planner time t0 (a GlobalReference
  ///        owned here). Allocates.
  void set_reference(const GlobalTrajectory& trajectory, double t0 = 0.0);

  /// @brief Starts afresh at the sample `in` (u_applied ignored): observer at (q, qdot) with
  ///        Delta_hat = 0, PID integral zero, interpolator empty, the next MPC call cold and at
  ///        the next update(). Without a reset, the first update() does it.
  /// @throws excaplan::invalid_argument for a non-finite state.
  void reset(const ControllerInput& in);

  /// @brief One control period (file comment: what it does, in which order, and when).
  ControllerStatus update(const ControllerInput& in, ControllerOutput& out) noexcept;

  const local::LocalPlanner& planner() const noexcept { return planner_; }
  const MomentumObserver& observer() const noexcept { return observer_; }
  const FeedbackLinearizingPid& pid() const noexcept { return pid_; }
  const ReferenceInterpolator& interpolator() const noexcept { return interpolator_; }
  const local::Reference* reference() const noexcept { return reference_; }
  const Options& options() const noexcept { return options_; }
  /// @brief Controller periods per MPC call.
  int mpc_every() const noexcept { return mpc_every_; }

 private:
  /// Before any reference: every sample is NaN, so the MPC rejects it and update() holds.
  class NoReference final : public local::Reference {
   public:
    local::ReferencePoint evaluate(double t) const noexcept override;
  };

  static const Options& checked(const Options& o);
  static local::LocalPlannerOptions planner_options(const Options& o);

  bool valid(const ControllerInput& in, bool needs_u) const noexcept;
  void start(const ControllerInput& in) noexcept;  // reset() on an input known to be finite
  Eigen::Vector4d holding_force(const Eigen::Vector4d& q, const Eigen::Vector4d& delta_hat,
                                double payload_mass) const noexcept;

  const Model* model_;
  Options options_;
  NoReference no_reference_;
  std::unique_ptr<GlobalTrajectory> owned_trajectory_;
  std::unique_ptr<GlobalReference> owned_reference_;
  const local::Reference* reference_ = nullptr;
  local::LocalPlanner planner_;
  MomentumObserver observer_;
  FeedbackLinearizingPid pid_;
  ReferenceInterpolator interpolator_;
  ReferenceInterpolator::States knots_;
  ReferenceInterpolator::Inputs inputs_;
  int mpc_every_ = 1;
  long calls_ = 0;              // update() calls since reset, valid or not
  int skipped_ = 0;             // invalid calls since the last valid one
  bool started_ = false;        // reset() or a first update() happened
  bool observer_pending_ = false;  // the next valid call advances the observer
  bool mpc_due_ = false;        // an MPC call fell due and has not run yet
  bool has_plan_ = false;       // the planner returned a plan since reset
  bool has_valid_ = false;      // a valid sample since reset
  Eigen::Vector4d q_valid_ = Eigen::Vector4d::Zero();  // the last valid sample's pose
  double payload_valid_ = 0.0;                          // and its payload estimate
  Eigen::Matrix<double, 8, 1> x_L_valid_ = Eigen::Matrix<double, 8, 1>::Zero();
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/control/motion_controller.hxx"
#endif
