#pragma once
/// @file momentum_observer.hpp
/// @brief Momentum-based disturbance observer, eq. (11) (docs/design.md, eq. (11)):
///
///   Delta_hat = K_E (p − p(0) − ∫_0^t (J_theta^T u + C_theta^T qdot_theta − G_theta + Delta_hat) dtau),
///   p = M_theta qdot_theta.
///
/// Why it works: with Mdot = C + C^T (dynamics.hpp's Christoffel C), eq. (2) gives
/// pdot = J_theta^T u + C^T qdot − G + Delta, so the bracket is ∫ (Delta − Delta_hat) and
/// Delta_hat_dot = K_E (Delta − Delta_hat): a first-order low pass with time constant 1/K_E per
/// joint (K_E diagonal). Delta_L_hat = J_L^T Delta_hat in cylinder space (eq. 3).
///
/// Discretization. update() receives the sample (q_k, qdot_k) at t_k and the force u_{k−1}
/// applied over [t_{k−1}, t_k] (zero-order hold, as Plant::step applies it). The integral is
/// advanced by the trapezoid rule on the samples,
///   I_k = I_{k−1} + dt/2 (b_{k−1} + b_k) + dt/2 (Delta_hat_{k−1} + Delta_hat_k),
///   b_k = J_theta(q_k)^T u_{k−1} + C(q_k, qdot_k)^T qdot_k − G(q_k)  (b_{k−1} also with u_{k−1}),
/// and the implicit Delta_hat_k term is solved in closed form per joint:
///   Delta_hat_k = (1 + K dt/2)^{−1} K (p_k − p_0 − I_{k−1} − dt/2 (b_{k−1} + b_k) − dt/2 Delta_hat_{k−1}).
/// This is the Tustin (bilinear) image of the continuous observer: stable for every K_E dt > 0,
/// and second-order accurate, matching the RK4 plant at the same dt. The estimation error then
/// obeys (e_k − e_{k−1})/dt = −K (e_k + e_{k−1})/2 + (forcing), i.e. the discrete first-order
/// lag with pole (1 − K dt/2)/(1 + K dt/2) ≈ e^{−K dt}.
///
/// Real-time contract: update() is noexcept and allocation-free (fixed-size Eigen only). A
/// non-finite input keeps the previous estimate and state and reports `not_finite`.

#include "excaplan/common.hpp"
#include "excaplan/model/model.hpp"

#include <ostream>

namespace excaplan {

/// @brief Settings of MomentumObserver.
struct MomentumObserverOptions {
  /// Diagonal of K_E, 1/s (time constant 1/K_E per joint).
  Eigen::Vector4d gain = Eigen::Vector4d::Constant(50.0);
};

/// @brief Outcome of MomentumObserver::update().
enum class ObserverStatus {
  ok,
  not_initialized,  ///< update() before reset(): nothing done
  not_finite,       ///< a non-finite input: previous estimate kept
  invalid_time_step ///< dt not finite or not positive: previous estimate kept
};

inline const char* to_string(ObserverStatus s) {
  switch (s) {
    case ObserverStatus::ok: return "ok";
    case ObserverStatus::not_initialized: return "not_initialized";
    case ObserverStatus::not_finite: return "not_finite";
    case ObserverStatus::invalid_time_step: return "invalid_time_step";
  }
  return "unknown";
}
inline std::ostream& operator<<(std::ostream& os, ObserverStatus s) { return os << to_string(s); }

/// @brief The momentum observer of eq. (11), in joint space.
class MomentumObserver {
 public:
  using Options = MomentumObserverOptions;

  /// @param model must outlive the observer
  /// @throws excaplan::invalid_argument unless every gain is finite and positive.
  explicit MomentumObserver(const Model& model, const Options& options = Options{});

  /// @brief Starts the observer at the sample (q0, qdot0): p(0) = M(q0) qdot0, Delta_hat = 0,
  ///        or `initial_estimate` (the integral is offset so that the estimate starts there).
  /// @throws excaplan::invalid_argument for non-finite input.
  void reset(const Eigen::Vector4d& q0, const Eigen::Vector4d& qdot0, double payload_mass = 0.0,
             const Eigen::Vector4d& initial_estimate = Eigen::Vector4d::Zero());

  /// @brief One observer step to the sample (q, qdot) at t_{k−1} + dt, with u the (saturated)
  ///        force applied over the interval (eq. 11, trapezoid/Tustin as in the file comment).
  /// @param payload_mass the payload the observer's model assumes (the nominal model: 0, or an
  ///        estimate); a wrong value shows up in Delta_hat.
  ObserverStatus update(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot, const Eigen::Vector4d& u, double dt,
                        double payload_mass = 0.0) noexcept;

  /// @brief Delta_hat in joint space.
  const Eigen::Vector4d& estimate() const noexcept { return estimate_; }

  /// @brief Delta_L_hat = J_L^T Delta_hat with J_L = diag(dtheta/dL) at q_L (eq. 3).
  Eigen::Vector4d estimate_cylinder(const Eigen::Vector4d& q_L) const noexcept;

  /// @brief Delta_L_hat at the joint angles q_theta (same as estimate_cylinder(g_theta(q_theta))).
  Eigen::Vector4d estimate_cylinder_at_angles(const Eigen::Vector4d& q_theta) const noexcept;

  ObserverStatus status() const noexcept { return status_; }
  bool initialized() const noexcept { return initialized_; }
  const Options& options() const noexcept { return options_; }

 private:
  // At one sample: the momentum p = M qdot, the diagonal of J_theta and C^T qdot − G, so that
  // the known part of pdot is b = J_theta^T u + C^T qdot − G.
  void sample(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot, double payload_mass, Eigen::Vector4d& p,
              Eigen::Vector4d& J, Eigen::Vector4d& cg) const noexcept;

  const Model* model_;
  Options options_;
  Eigen::Vector4d p0_ = Eigen::Vector4d::Zero();
  Eigen::Vector4d integral_ = Eigen::Vector4d::Zero();
  Eigen::Vector4d estimate_ = Eigen::Vector4d::Zero();
  Eigen::Vector4d J_prev_ = Eigen::Vector4d::Zero();   // J_theta diagonal at the previous sample
  Eigen::Vector4d cg_prev_ = Eigen::Vector4d::Zero();  // C^T qdot − G at the previous sample
  bool initialized_ = false;
  ObserverStatus status_ = ObserverStatus::not_initialized;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/estimation/momentum_observer.hxx"
#endif
