#pragma once
/// @file feedback_linearizing_pid.hpp
/// @brief The motion controller of the paper (section V-A): a feedback-linearizing PID
///        (docs/design.md, FL-PID)
///
///   u = J_theta^{−T} (h_theta − Delta_hat + M_theta u_PID),
///   u_PID = qddot_d + K_D edot + K_P e + K_I ∫ e dt,   e = q_theta,d − q_theta.
///
/// Applied to eq. (2) it leaves qddot = u_PID + M^{−1}(Delta − Delta_hat): a decoupled linear
/// error dynamics per joint, driven only by the observer's estimation error. The PID acts on the
/// joint-space error (the desired trajectory in cylinder space is mapped by
/// ReferenceInterpolator); J_theta is diagonal, so J_theta^{−T} is a per-joint division.
///
/// Anti-windup: the integral is clamped so that |K_I ∫e| ≤ integral_limit (an acceleration,
/// rad/s²), and it is frozen on an axis whose command saturates at the force limits when the new
/// increment would push that command further into saturation (conditional integration; the
/// sign of du_j / d(∫e_j) is that of M_jj K_I / (dL_j/dtheta_j), i.e. of dL_j/dtheta_j).
///
/// Pump flows (`limit_flow`): a command whose velocity one control period ahead,
/// qdot + dt u_PID, would ask a pump for more than f_max is cut back to the speeds the pump can
/// deliver, shared as a load-sensing pump shares its flow (every cylinder it feeds gets the
/// same fraction of its speed; docs/design.md, FL-PID). Without it, the tracking feedback on
/// top of a plan that runs a pump at its limit demands more oil than there is: the machine's
/// pumps then stop the cylinders with the full force of the actuators, the observer reads that
/// as a load larger than the actuators can hold, and the MPC stops moving the joint. The
/// integral is frozen on a cut axis.
///
/// compute() is noexcept and allocation-free. A non-finite input holds the previous command
/// and reports `not_finite` (the integral is left untouched).

#include "excaplan/common.hpp"
#include "excaplan/control/reference_interpolator.hpp"
#include "excaplan/model/model.hpp"

#include <array>
#include <ostream>

namespace excaplan {

/// @brief Gains and limits of FeedbackLinearizingPid. The defaults place the three closed-loop
///        poles of every joint at −10 rad/s ((s + 10)³ = s³ + 30 s² + 300 s + 1000).
struct FeedbackLinearizingPidOptions {
  Eigen::Vector4d kp = Eigen::Vector4d::Constant(300.0);   ///< 1/s²
  Eigen::Vector4d kd = Eigen::Vector4d::Constant(30.0);    ///< 1/s
  Eigen::Vector4d ki = Eigen::Vector4d::Constant(1000.0);  ///< 1/s³
  /// Bound on |K_I ∫e| per joint, rad/s².
  Eigen::Vector4d integral_limit = Eigen::Vector4d::Constant(5.0);
  /// Clamp the command to limits.force_min/max (else only report saturation).
  bool saturate = true;
  /// With `saturate`: the other axes' forces are those that keep their commanded accelerations
  /// while the saturated ones deliver their limits (the inertia couples them: a boom at its
  /// limit otherwise drives the swing between its own limits).
  bool decouple_saturation = true;
  /// Keep the commanded speeds within the pump flows (file comment).
  bool limit_flow = true;
};

/// @brief Outcome of FeedbackLinearizingPid::compute().
enum class ControlStatus { ok, not_finite };

inline const char* to_string(ControlStatus s) {
  switch (s) {
    case ControlStatus::ok: return "ok";
    case ControlStatus::not_finite: return "not_finite";
  }
  return "unknown";
}
inline std::ostream& operator<<(std::ostream& os, ControlStatus s) { return os << to_string(s); }

/// @brief The command and its parts.
struct ControlOutput {
  ControlStatus status = ControlStatus::ok;
  Eigen::Vector4d u = Eigen::Vector4d::Zero();      ///< [T_U, F_B, F_A, F_K] (saturated if `saturate`)
  Eigen::Vector4d u_pid = Eigen::Vector4d::Zero();  ///< commanded joint acceleration, rad/s²
  Eigen::Vector4d error = Eigen::Vector4d::Zero();  ///< e = q_d − q, rad
  std::array<bool, 4> saturated_axes{{false, false, false, false}};
  bool saturated = false;
  bool flow_limited = false;  ///< `limit_flow` cut the command (some pump was over-demanded)
  bool ok() const noexcept { return status == ControlStatus::ok; }
};

/// @brief Feedback-linearizing PID of section V-A.
class FeedbackLinearizingPid {
 public:
  using Options = FeedbackLinearizingPidOptions;

  /// @param model must outlive the controller
  /// @throws excaplan::invalid_argument for negative or non-finite gains or limits.
  explicit FeedbackLinearizingPid(const Model& model, const Options& options = Options{});

  /// @brief Zeroes the integral and the held command.
  void reset() noexcept {
    integral_.setZero();
    last_ = ControlOutput{};
  }

  /// @brief The command for the measured state (q, qdot), the reference, the observer's
  ///        Delta_hat (joint space; zero without an observer), over a control period dt.
  /// @param payload_mass the payload the controller's model assumes (nominal: 0)
  ControlOutput compute(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot, const JointReference& ref,
                        const Eigen::Vector4d& disturbance_estimate, double dt, double payload_mass = 0.0) noexcept;

  /// @brief ∫ e dt per joint, rad·s.
  const Eigen::Vector4d& integral() const noexcept { return integral_; }
  /// @brief The last command (held when an input is not finite).
  const ControlOutput& last_output() const noexcept { return last_; }
  const Options& options() const noexcept { return options_; }

 private:
  // u = J_theta^{-T} (h − Delta_hat + M u_PID), J_theta diagonal.
  static Eigen::Vector4d command(const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& J,
                                 const Eigen::Vector4d& delta_hat, const Eigen::Vector4d& u_pid) noexcept;

  void clamp_integral(Eigen::Vector4d& integral) const noexcept;

  // `decouple_saturation`: u with the axes beyond a limit at it and the others' forces chosen
  // for their commanded accelerations `a` (joint space), repeated while one more saturates.
  void decouple(const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& J,
                const Eigen::Vector4d& delta_hat, const Eigen::Vector4d& a, Eigen::Vector4d& u) const noexcept;

  // Per-joint fraction of the speeds qdot_next (joint space) that the pumps can deliver; all ones
  // when no pump is over-demanded.
  Eigen::Vector4d pump_share(const Eigen::Vector4d& J, const Eigen::Vector4d& qdot_next) const noexcept;

  const Model* model_;
  Options options_;
  Eigen::Vector4d integral_ = Eigen::Vector4d::Zero();
  ControlOutput last_;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/control/feedback_linearizing_pid.hxx"
#endif
