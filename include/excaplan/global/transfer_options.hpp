#pragma once
/// @file transfer_options.hpp
/// @brief The plain data of a transfer (phase 1 or 3, paper section III-B): its settings
///        (TransferOptions), what it must do (TransferTask) and its result (TransferPlan). The
///        NLP is global/transfer_problem.hpp; its design is in docs/global-planner.md.

#include "excaplan/common.hpp"
#include "excaplan/global/transfer_ground.hpp"
#include "excaplan/nlp/status.hpp"
#include "excaplan/trajectory/bernstein.hpp"

#include <Eigen/Core>

#include <cmath>
#include <limits>
#include <string>

namespace excaplan::global {

/// @brief The curve type of phases 1 and 3: q_L(t), degree 8 (9 control points, eq. (7)).
using TransferCurve = BernsteinCurved<4, 8>;

namespace detail {

/// @brief The solver settings of TransferOptions::solver unless told otherwise.
inline nlp::Options transfer_solver_defaults() {
  nlp::Options o;
  o.tolerance = 1e-7;
  o.max_iterations = 300;
  o.constraint_tolerance = 1e-7;
  // Adaptive barrier (the monotone one stalled at a worse local point), the probing oracle (one
  // affine-scaling solve per iteration), no iterative refinement and no MUMPS scaling (MUMPS
  // dominates): docs/design.md, Solver settings.
  o.ipopt_string_options.emplace_back("mu_strategy", "adaptive");
  o.ipopt_string_options.emplace_back("mu_oracle", "probing");
  o.ipopt_string_options.emplace_back("fixed_mu_oracle", "probing");
  o.ipopt_integer_options.emplace_back("min_refinement_steps", 0);
  o.ipopt_integer_options.emplace_back("mumps_scaling", 0);
  return o;
}

}  // namespace detail

/// @brief Settings of a transfer (phase 1 or 3) problem.
struct TransferOptions {
  /// Gauss–Legendre nodes of the force integral over s ∈ [0, 1] (exact for polynomials of
  /// degree 2·nodes − 1; u² of a degree-8 curve is far smoother than that needs).
  int quadrature_nodes = 12;
  /// Relative force weights; W_u = diag(force_weight_i / u_ref,i²), u_ref,i = max(|u^l_i|, |u^u_i|).
  Eigen::Vector4d force_weight = Eigen::Vector4d::Ones();
  /// w_T, cost per second of duration (dimensionless like the force term, whose static part
  /// is ≈ 0.05–0.1 per second on the default machine).
  double time_weight = 0.1;
  /// Fraction of the velocity limits (velocity_min/max) the curve may use.
  double velocity_fraction = 1.0;
  /// Beyond eq. (8): force_fraction · u^l ≤ u ≤ force_fraction · u^u (eq. (10a)) at the
  /// quadrature nodes, so that the reference is one the actuators can follow. Off by default,
  /// as in the paper (the local planner enforces the force limits); on, it doubles that
  /// phase's solve time (docs/design.md, Solver settings).
  bool force_limits = false;
  /// Fraction of the force limits the transfer may use (the local planner needs the rest to
  /// reject disturbances).
  double force_fraction = 0.9;
  /// Beyond eq. (8): the pump flows (eq. (10d)) within flow_fraction of their limits along
  /// the whole curve (docs/global-planner.md). On by default: the local planner enforces them,
  /// and a reference faster than the pumps is one it falls behind.
  bool flow_limits = true;
  /// Fraction of the pump flow limits the transfer may use: the local planner's smoothed flow
  /// (local/constraints.hpp) overstates the flow by up to 0.7 % of f_max near rest, and it
  /// needs room to catch up with tracking errors.
  double flow_fraction = 0.9;
  /// Points of the curve (uniform in s, ends excluded) where tip and heel keep their
  /// clearance from the task's ground (when it has one). Between samples the curve may dip
  /// below the sampled clearance by a few millimetres (tests/global/test_transfer_problem.cpp).
  int clearance_samples = 16;
  /// Further samples between the contact end and its nearest uniform sample (none without a
  /// contact end): the curve arrives there at the dig's speed and can cut the top of a wall
  /// beside the dig's start. Pass planning on cut ground uses 3 (sim/excavation.hpp).
  int clearance_contact_samples = 0;
  /// Clearance of tip and heel above the ground, m (room for tracking errors of the MPC).
  double clearance_margin = 0.1;
  /// At the end that touches the ground, the margin grows linearly from 0 over this part of
  /// s ∈ [0, 1].
  double clearance_ramp = 0.25;
  /// Phase 3: points of the curve (uniform in s, ends excluded) where θ is bounded besides
  /// the control points.
  int theta_samples = 32;
  /// Bounds of the duration T, s.
  double min_duration = 0.5;
  double max_duration = 30.0;
  /// Give Ipopt the Hessian of the Lagrangian (objective part by differences of the exact
  /// gradient); false: limited-memory BFGS.
  bool hessian = true;
  /// NLP settings (tolerance 1e-7, 300 iterations).
  nlp::Options solver = detail::transfer_solver_defaults();
};

/// @brief What one transfer must do: boundary conditions of eq. (8), payload, and eq. (9).
struct TransferTask {
  Eigen::Vector4d q_start = Eigen::Vector4d::Zero();     ///< q_L(0)
  Eigen::Vector4d qdot_start = Eigen::Vector4d::Zero();  ///< q̇_L(0)
  Eigen::Vector4d q_end = Eigen::Vector4d::Zero();       ///< q_L(T)
  Eigen::Vector4d qdot_end = Eigen::Vector4d::Zero();    ///< q̇_L(T)
  double payload_mass = 0.0;                             ///< soil in the bucket, kg (phase 3)
  bool bound_bucket_angle = false;                       ///< eq. (9) (phase 3)
  double theta_min = 0.0;                                ///< θ_lo of eq. (9), rad
  double theta_max = M_PI;                               ///< θ_hi of eq. (9), rad
  TransferGround ground;                                 ///< ground clearance (off unless enabled)
};

/// @brief Result of one transfer solve.
struct TransferPlan {
  nlp::Status status = nlp::Status::backend_error;
  std::string message;
  TransferCurve curve;             ///< the final iterate (meaningful when status is a success)
  double duration = 0.0;           ///< T, s
  double objective = 0.0;          ///< J (force integral + time term)
  double force_cost = 0.0;         ///< ∫ ½ uᵀ W_u u dt alone
  double max_force_ratio = 0.0;    ///< max_t,i |u_i| / u_ref,i on a dense sampling (diagnostic)
  double max_flow_ratio = 0.0;     ///< max_t,i f_i / f_max,i on a dense sampling (diagnostic)
  /// min_t of the tip's and heel's clearance above the task's ground on a dense sampling, m
  /// (diagnostic; +infinity without a ground; 0 at a contact end).
  double min_clearance = std::numeric_limits<double>::infinity();
  double constraint_violation = 0.0;
  double solve_time = 0.0;         ///< wall-clock seconds of the NLP solve
  int iterations = 0;
  bool success() const noexcept { return nlp::is_success(status); }
};

}  // namespace excaplan::global
