#pragma once
/// @file cylinder_friction.hpp
/// @brief Steady-state modified LuGre (Stribeck) friction of the four actuators (docs/design.md, Plant), a
///        disturbance of the plant simulator only: planners and the observer never see it.
///
/// Per coordinate j of q_L = [psi, L_B, L_A, L_K] (the swing column is in torque units, N·m
/// and rad/s; the cylinders in N and m/s), with v = qdot_L,j and F = u_j the actuator force:
///
///   F_f(v) = sgn_eps(v) (F_c + (F_s − F_c) e^{−|v/v_s|^n} + mu_L |F|) + sigma_2 v,
///   sgn_eps(v) = tanh(v / eps).
///
/// F_f is the classical friction magnitude law (odd in v, with the sign of v). The force the
/// friction EXERTS ON THE CYLINDER is −F_f(v): it opposes the motion. In joint space it is
/// Delta_friction = J_theta^T (−F_f), because a generalized cylinder force f does the virtual
/// work f·dq_L = f·J_theta dq_theta = (J_theta^T f)·dq_theta.
///
/// The sign is smoothed by tanh(v/eps) so that the plant's right-hand side stays Lipschitz; eps
/// (default 1e-3 m/s, or rad/s for the swing) sets the sharpness of the break-away. The slope at
/// v = 0, (F_s + mu_L |F|)/eps, is stiff for explicit RK4 at 1 ms: the plant takes substeps
/// (slope_bound()) rather than widening eps, so this law holds as written at every speed.

#include "excaplan/common.hpp"

#include <algorithm>
#include <cmath>

namespace excaplan {

/// @brief The data of the friction law, per actuator [swing, boom, arm, bucket]: plant truth
///        (PlantParameters, sim/plant_parameters.hpp; the "friction" section of a machine file).
///        The defaults are the `hx300l_class` machine's (data/hx300l_class.json).
struct Friction {
  Eigen::Vector4d coulomb{3000.0, 2000.0, 2000.0, 1500.0};        ///< F_c, N (swing N·m)
  Eigen::Vector4d static_force{4000.0, 3000.0, 3000.0, 2200.0};   ///< F_s, N (swing N·m); JSON key `static`
  Eigen::Vector4d stribeck_velocity{0.02, 0.01, 0.01, 0.01};      ///< v_s, m/s (swing rad/s)
  double stribeck_exponent = 2.0;                                 ///< n
  Eigen::Vector4d viscous{10000.0, 8000.0, 6000.0, 5000.0};       ///< sigma_2, N/(m/s) (swing N·m/(rad/s))
  double load_coefficient = 0.02;                                 ///< mu_L
};

/// @brief Checks a friction data set: every number finite, F_c, F_s, sigma_2 and mu_L
///        non-negative, v_s and n positive.
/// @throws excaplan::invalid_argument naming the first offending key ("friction.coulomb", …).
void validate(const Friction& f);

/// @brief Settings of CylinderFriction.
struct CylinderFrictionOptions {
  /// Smoothing velocity eps of sgn(v) ≈ tanh(v/eps) per coordinate (m/s; swing rad/s).
  Eigen::Vector4d sign_smoothing = Eigen::Vector4d::Constant(1e-3);
};

/// @brief Steady-state Stribeck/LuGre cylinder friction (docs/design.md, Plant), double only (plant side).
class CylinderFriction {
 public:
  using Options = CylinderFrictionOptions;

  /// @brief Friction of the default machine.
  CylinderFriction();

  /// @brief Friction with the parameters of `Friction` (coulomb F_c, static F_s, Stribeck
  ///        velocity v_s, exponent n, viscous sigma_2, load coefficient mu_L).
  /// @throws excaplan::invalid_argument for negative or non-finite parameters, v_s ≤ 0, n ≤ 0 or
  ///         a smoothing velocity ≤ 0.
  explicit CylinderFriction(const Friction& parameters, const Options& options = Options{});

  /// @brief The friction law F_f(v) of coordinate j (same sign as v; docs/design.md, Plant).
  /// @param v cylinder velocity qdot_L,j (m/s; swing rad/s)
  /// @param actuator_force u_j, enters through mu_L |u_j|
  double magnitude(int j, double v, double actuator_force = 0.0) const noexcept {
    return magnitude(j, v, actuator_force, options_.sign_smoothing(j));
  }

  /// @brief F_f(v) with an explicit smoothing velocity eps (> 0) instead of the option's.
  double magnitude(int j, double v, double actuator_force, double eps) const noexcept {
    const double vs = p_.stribeck_velocity(j);
    const double stribeck = std::exp(-std::pow(std::abs(v / vs), p_.stribeck_exponent));
    const double level = p_.coulomb(j) + (p_.static_force(j) - p_.coulomb(j)) * stribeck +
                         p_.load_coefficient * std::abs(actuator_force);
    return std::tanh(v / eps) * level + p_.viscous(j) * v;
  }

  /// @brief The largest sign-term level max(F_c, F_s) + mu_L |F| of coordinate j: the slope of
  ///        the tanh sign term at v = 0 is at most level/eps.
  double peak_level(int j, double actuator_force) const noexcept {
    return std::max(p_.coulomb(j), p_.static_force(j)) + p_.load_coefficient * std::abs(actuator_force);
  }

  /// @brief An upper bound of |dF_f/dv| of coordinate j over every |v| ≥ v_low, N/(m/s): the
  ///        sign term (level/eps) sech²(v_low/eps), the viscous sigma_2 and the steepest Stribeck
  ///        drop. The plant picks its substep count from it; it never changes the force.
  double slope_bound(int j, double v_low, double actuator_force) const noexcept {
    const double eps = options_.sign_smoothing(j);
    const double c = std::cosh(std::min(std::abs(v_low) / eps, 300.0));
    const double n = p_.stribeck_exponent, vs = p_.stribeck_velocity(j);
    // max over x of |d/dx e^{−x^n}| = n x^{n−1} e^{−x^n}: at x^n = (n − 1)/n for n ≥ 1; for n < 1
    // the tanh factor cuts it off near x = eps/v_s.
    const double g = n >= 1.0 ? n * std::pow((n - 1.0) / n, (n - 1.0) / n) * std::exp(-(n - 1.0) / n)
                              : n * std::pow(eps / vs, n - 1.0);
    return peak_level(j, actuator_force) / (eps * c * c) + p_.viscous(j) +
           std::abs(p_.static_force(j) - p_.coulomb(j)) * g / vs;
  }

  /// @brief The force the friction exerts on the actuators, −F_f(qdot_L) per coordinate
  ///        (opposes the motion), in cylinder space [T_U, F_B, F_A, F_K] units.
  template <typename D1, typename D2>
  Eigen::Vector4d force(const Eigen::MatrixBase<D1>& qdot_L, const Eigen::MatrixBase<D2>& u) const noexcept {
    return force(qdot_L, u, options_.sign_smoothing);
  }

  /// @brief force() with explicit smoothing velocities eps (each > 0).
  template <typename D1, typename D2, typename D3>
  Eigen::Vector4d force(const Eigen::MatrixBase<D1>& qdot_L, const Eigen::MatrixBase<D2>& u,
                        const Eigen::MatrixBase<D3>& eps) const noexcept {
    Eigen::Vector4d f;
    for (int j = 0; j < 4; ++j) f(j) = -magnitude(j, double(qdot_L(j)), double(u(j)), double(eps(j)));
    return f;
  }

  /// @brief Delta_friction = J_theta^T (−F_f(qdot_L)) in joint space, with J_theta the diagonal
  ///        dq_L/dq_theta (`LinkageState::dL_dtheta`) and qdot_L = J_theta qdot_theta.
  template <typename D1, typename D2, typename D3>
  Eigen::Vector4d joint_disturbance(const Eigen::MatrixBase<D1>& dL_dtheta, const Eigen::MatrixBase<D2>& qdot_theta,
                                    const Eigen::MatrixBase<D3>& u) const noexcept {
    const Eigen::Vector4d qdot_L = dL_dtheta.cwiseProduct(qdot_theta);
    return dL_dtheta.cwiseProduct(force(qdot_L, u));
  }

  const Friction& parameters() const noexcept { return p_; }
  const Options& options() const noexcept { return options_; }

 private:
  Friction p_;
  Options options_;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/env/cylinder_friction.hxx"
#endif
