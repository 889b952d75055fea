#pragma once
/// @file transfer_problem.hpp
/// @brief Phases 1 and 3 of the global planner (paper section III-B, eqs. (7)–(9)): a
///        degree-8 Bernstein curve in q_L = [ψ, L_B, L_A, L_K] and its duration T that
///        minimise the force integral ∫₀ᵀ ½ uᵀ W_u u dt of the nominal inverse dynamics under
///        box, velocity and boundary conditions, and (phase 3) θ_lo ≤ θ ≤ π on the bucket.
///
/// Decision variables. The boundary conditions of eq. (8) are linear in β once T is given,
/// β₀ = q₀, β₁ = q₀ + T q̇₀/n, β₇ = q_T − T q̇_T/n, β₈ = q_T (n = 8), so they are eliminated:
/// x = [β₂, …, β₆ (column by column), T], 21 variables, and q_L(0), q̇_L(0), q_L(T), q̇_L(T)
/// hold exactly for every x.
///
/// Constraints.
/// - Box limits on β₂…β₆ are variable bounds; those of β₁ and β₇ are bounds on T (β₁ and β₇
///   move with T only). By the convex-hull property the whole curve is then inside the strokes
///   and swing limits.
/// - Velocity limits on the derivative control points, linear in (β, T) (eq. (8) multiplied by
///   T > 0): v_min T ≤ n(β_{k+1} − β_k) ≤ v_max T, two rows per k = 1…6 and coordinate (k = 0
///   and 7 equal T q̇₀ and T q̇_T, checked once at set-up). The hull property again bounds
///   q̇_L(t) for every t. A side whose limit the flow rows below already imply is left out
///   (velocity_row_implied()): on the default machine the pumps cannot drive the swing, the
///   arm, or boom and bucket outwards as fast as their velocity limits, so 12 of the 48 rows
///   remain; that is a fifth fewer rows for Ipopt's linear solver, with the same feasible set.
/// - Beyond eq. (8), optional (TransferOptions::force_limits, off by default): force_fraction · u^l ≤ u ≤ force_fraction · u^u
///   (SPEC §3) at the quadrature nodes, scaled by u_ref.
/// - Phase 3 (eq. (9)): θ_lo ≤ θ(β_k) ≤ θ_hi for the control points that move, and, because θ
///   is nonlinear in q_L so that the control points alone do not bound θ along the curve, the
///   same bounds at `theta_samples` points of the curve.
/// - Beyond eq. (8), on by default (TransferOptions::flow_limits): the pump flows of eq. (10d)
///   within flow_fraction of their limits along the whole curve, so that the local planner,
///   which enforces them, can track the reference. Each flow is a maximum of linear functions
///   of q̇_L (model/pump_flow.hpp), so with d_k = n(β_{k+1} − β_k) the rows
///   (c_σ · d_k) / f_max,i − flow_fraction · T ≤ 0 for every sign pattern σ of the cylinders
///   pump i serves (4 + 8 on the default machine) and k = 1…6 bound the flow everywhere
///   (convex hull again; k = 0 and 7 are T q̇₀ and T q̇_T, checked at set-up). Linear in (β, T).
/// - Beyond eq. (8), when the task has a ground (TransferTask::ground, set by GlobalPlanner):
///   bucket tip and heel at least clearance_margin above the ground (global/transfer_ground.hpp)
///   at `clearance_samples` points of the curve (uniform in s, ends excluded); at the end that
///   touches the ground the margin ramps linearly from 0 over clearance_ramp of s. Without it
///   the carry of the shipped scenarios swung the tip 1.4 m into the ground after the dig.
///
/// Row order: velocity, force, bucket angle (as above), then flow (k by k, pieces in
/// pump_flow_pieces() order), then clearance (sample by sample, tip then heel).
///
/// Cost. J = T ∫₀¹ ½ uᵀ W_u u ds + w_T T with u = ID(q_L, q̇_L, q̈_L; payload) the nominal
/// cylinder-space inverse dynamics (CylinderDynamics::inverse_dynamics), q̇_L = q'(s)/T,
/// q̈_L = q''(s)/T², integrated by Gauss–Legendre quadrature in s. W_u = diag(w_i / u_ref,i²)
/// with u_ref the larger magnitude of each force limit, so the cost is dimensionless and of
/// order one. The optimum in T is finite without a time weight: holding the load against
/// gravity costs ≈ T·½ G^T W G, accelerating it ≈ 1/T³, so J(T) has an interior minimum
/// (checked in tests/global/test_transfer_problem.cpp); w_T (default 0.1 per second) only
/// shortens the slow, nearly-static part of that trade-off: without it the optimum of the
/// shipped scenarios' phase 1 lies at T ≈ 8 s, with it at ≈ 5 s.
///
/// Gradient: exact, by the chain rule through CylinderDynamics::inverse_dynamics_jacobian
/// (du/dq_L, du/dq̇_L, du/dq̈_L = M_L) and the Bernstein basis at the nodes.

#include "excaplan/common.hpp"
#include "excaplan/global/transfer_ground.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/model/pump_flow.hpp"
#include "excaplan/nlp/problem.hpp"
#include "excaplan/nlp/solve.hpp"
#include "excaplan/trajectory/bernstein.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

namespace excaplan::global {

/// @brief The curve type of phases 1 and 3: q_L(t), degree 8 (9 control points, eq. (7)).
using TransferCurve = BernsteinCurved<4, 8>;

namespace detail {

/// @brief Gauss–Legendre nodes and weights on [0, 1] (Newton on P_n from Chebyshev guesses).
inline void gauss_legendre(int n, Eigen::VectorXd& nodes, Eigen::VectorXd& weights) {
  nodes.resize(n);
  weights.resize(n);
  for (int i = 0; i < n; ++i) {
    double x = std::cos(M_PI * (double(i) + 0.75) / (double(n) + 0.5));
    double dp = 1.0;
    for (int it = 0; it < 100; ++it) {
      double p0 = 1.0, p1 = x;
      for (int k = 2; k <= n; ++k) {
        const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / double(k);
        p0 = p1;
        p1 = p2;
      }
      if (n == 1) p0 = 1.0;
      dp = double(n) * (x * p1 - p0) / (x * x - 1.0);
      const double dx = p1 / dp;
      x -= dx;
      if (std::abs(dx) < 1e-15) break;
    }
    nodes(n - 1 - i) = 0.5 * (x + 1.0);
    weights(n - 1 - i) = 1.0 / ((1.0 - x * x) * dp * dp);  // 2/((1−x²)P'²), halved for [0, 1]
  }
}

inline nlp::Options transfer_solver_defaults() {
  nlp::Options o;
  o.tolerance = 1e-7;
  o.max_iterations = 300;
  o.constraint_tolerance = 1e-7;
  // Ipopt's monotone barrier update stalled at a worse local point on the phase-1 case of the
  // tests (J 0.854 against 0.831 with the adaptive rule and NLopt), in as many iterations.
  o.ipopt_string_options.emplace_back("mu_strategy", "adaptive");
  // The probing oracle (Mehrotra's rule) needs one affine-scaling solve per iteration where the
  // default quality function needs several; measured: 16–19 instead of 19–24 iterations on
  // the SPEC §8 transfers, the same optima, ≈ 10 % less time.
  o.ipopt_string_options.emplace_back("mu_oracle", "probing");
  o.ipopt_string_options.emplace_back("fixed_mu_oracle", "probing");
  // With the flow and clearance rows (≈ 120–160 rows) MUMPS dominates a transfer's time;
  // skipping the default iterative-refinement step saved ≈ 10 % (as for the dig), same iterates.
  o.ipopt_integer_options.emplace_back("min_refinement_steps", 0);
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
  /// Beyond eq. (8): force_fraction · u^l ≤ u ≤ force_fraction · u^u (SPEC §3) at the
  /// quadrature nodes, so that the reference is one the actuators can follow. Off by default,
  /// as in the paper (the local planner enforces the force limits): on the shallow scenario
  /// the carry then asks for up to 1.17 × a force limit; with it on, 0.905 × at 2× the Ipopt
  /// time of that phase (32 against 13 iterations; whole plan 126 against 63 ms CPU).
  bool force_limits = false;
  /// Fraction of the force limits the transfer may use (the local planner needs the rest to
  /// reject disturbances).
  double force_fraction = 0.9;
  /// Beyond eq. (8): the pump flows (eq. (10d)) within flow_fraction of their limits along
  /// the whole curve (see the file comment). On by default: the local planner enforces them,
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

/// @brief The NLP of eq. (8) (and (9)) for one transfer, in the form nlp::solve takes.
class TransferProblem final : public nlp::Problem {
 public:
  static constexpr int kDegree = 8;
  static constexpr int kFree = kDegree - 3;         ///< β₂ … β₆
  static constexpr int kVariables = 4 * kFree + 1;  ///< + T
  static constexpr int kT = 4 * kFree;              ///< index of T in x

  /// @throws excaplan::invalid_argument for non-finite or out-of-limit boundary values,
  ///         boundary velocities outside the limits, a boundary θ outside eq. (9)'s bounds,
  ///         or bad options.
  TransferProblem(const Model& model, const TransferTask& task, const TransferOptions& options = {})
      : model_(model), task_(task), options_(options) {
    validate();
    const Limits& lim = model.limits();
    q_min_ = lim.q_L_min();
    q_max_ = lim.q_L_max();
    v_min_ = options.velocity_fraction * lim.velocity_min;
    v_max_ = options.velocity_fraction * lim.velocity_max;
    for (int i = 0; i < 4; ++i) {
      const double ref = std::max(std::abs(lim.force_min(i)), std::abs(lim.force_max(i)));
      u_ref_(i) = ref;
      weight_(i) = options.force_weight(i) / (ref * ref);
    }
    flow_max_ = lim.pump_flow_max;
    if (options.flow_limits) flow_pieces_ = pump_flow_pieces(lim);
    detail::gauss_legendre(options.quadrature_nodes, nodes_, node_weights_);
    const int nq = options.quadrature_nodes;
    b0_.resize(9, nq);
    b1_.resize(9, nq);
    b2_.resize(9, nq);
    for (int j = 0; j < nq; ++j) {
      b0_.col(j) = TransferCurve::basis(nodes_(j));
      b1_.col(j) = TransferCurve::basis_d_ds(nodes_(j));
      b2_.col(j) = TransferCurve::basis_d2_ds2(nodes_(j));
    }
    // Duration bounds, including the box limits of β₁ = q₀ + T q̇₀/n and β₇ = q_T − T q̇_T/n.
    t_lo_ = options.min_duration;
    t_hi_ = options.max_duration;
    for (int i = 0; i < 4; ++i) {
      const double a = task.qdot_start(i) / kDegree, b = -task.qdot_end(i) / kDegree;
      if (a > 0.0) t_hi_ = std::min(t_hi_, (q_max_(i) - task.q_start(i)) / a);
      if (a < 0.0) t_hi_ = std::min(t_hi_, (q_min_(i) - task.q_start(i)) / a);
      if (b > 0.0) t_hi_ = std::min(t_hi_, (q_max_(i) - task.q_end(i)) / b);
      if (b < 0.0) t_hi_ = std::min(t_hi_, (q_min_(i) - task.q_end(i)) / b);
    }
    if (!(t_hi_ > t_lo_))
      excaplan::detail::raise("transfer: the boundary velocities leave the strokes within the "
                              "minimum duration (T_max = " + std::to_string(t_hi_) + " s)");
    build_rows();
  }

  // ---- nlp::Problem -----------------------------------------------------------------------

  int num_variables() const override { return kVariables; }
  int num_constraints() const override { return rows_; }

  void bounds(Eigen::Ref<nlp::VectorXd> x_lower, Eigen::Ref<nlp::VectorXd> x_upper,
              Eigen::Ref<nlp::VectorXd> g_lower, Eigen::Ref<nlp::VectorXd> g_upper) const override {
    for (int k = 0; k < kFree; ++k) {
      x_lower.segment<4>(4 * k) = q_min_;
      x_upper.segment<4>(4 * k) = q_max_;
    }
    x_lower(kT) = t_lo_;
    x_upper(kT) = t_hi_;
    // Velocity rows: upper rows n Δβ − v_max T ≤ 0, lower rows n Δβ − v_min T ≥ 0.
    for (int r = 0; r < velocity_rows_; ++r) {
      const bool upper = velocity_sides_[std::size_t(r) % velocity_sides_.size()].upper;
      g_lower(r) = upper ? -nlp::infinity : 0.0;
      g_upper(r) = upper ? 0.0 : nlp::infinity;
    }
    const Limits& lim = model_.limits();
    for (int r = velocity_rows_; r < velocity_rows_ + force_rows_; ++r) {
      const int i = (r - velocity_rows_) % 4;
      g_lower(r) = options_.force_fraction * lim.force_min(i) / u_ref_(i);
      g_upper(r) = options_.force_fraction * lim.force_max(i) / u_ref_(i);
    }
    const int theta_end = velocity_rows_ + force_rows_ + int(theta_rows_.size());
    for (int r = velocity_rows_ + force_rows_; r < theta_end; ++r) {
      g_lower(r) = task_.theta_min;
      g_upper(r) = task_.theta_max;
    }
    for (int r = theta_end; r < theta_end + flow_rows_; ++r) {
      g_lower(r) = -nlp::infinity;
      g_upper(r) = 0.0;
    }
    int r = theta_end + flow_rows_;
    for (const ClearanceRow& row : clearance_rows_) {
      for (int p = 0; p < 2; ++p, ++r) {
        g_lower(r) = row.margin;
        g_upper(r) = nlp::infinity;
      }
    }
  }

  void initial_guess(Eigen::Ref<nlp::VectorXd> x0) const override { x0 = initial_guess_vector(); }

  bool objective(const Eigen::Ref<const nlp::VectorXd>& x, double& f) override {
    // Through the node cache: inverse_dynamics_jacobian costs less than the templated
    // inverse_dynamics on doubles (2.1 µs against 3.7 µs) and the gradient reuses it.
    const NodeCache& c = nodes(x);
    double sum = 0.0;
    for (int j = 0; j < options_.quadrature_nodes; ++j) {
      const Eigen::Vector4d& u = c.jac[std::size_t(j)].u;
      sum += node_weights_(j) * 0.5 * u.dot(weight_.cwiseProduct(u));
    }
    const double T = x(kT);
    f = T * sum + options_.time_weight * T;
    return std::isfinite(f);
  }

  bool gradient(const Eigen::Ref<const nlp::VectorXd>& x, Eigen::Ref<nlp::VectorXd> grad) override {
    return lagrangian_gradient(x, 1.0, nullptr, grad);
  }

  bool constraints(const Eigen::Ref<const nlp::VectorXd>& x, Eigen::Ref<nlp::VectorXd> g) override {
    const ControlPoints beta = control_points(x);
    const double T = x(kT);
    int r = 0;
    for (int k = 1; k <= kDegree - 2; ++k) {
      for (const VelocitySide& side : velocity_sides_) {
        const int i = side.coordinate;
        g(r++) = kDegree * (beta(i, k + 1) - beta(i, k)) - (side.upper ? v_max_(i) : v_min_(i)) * T;
      }
    }
    if (force_rows_ > 0) {
      const NodeCache& c = nodes(x);
      for (int j = 0; j < options_.quadrature_nodes; ++j)
        for (int i = 0; i < 4; ++i) g(r++) = c.jac[std::size_t(j)].u(i) / u_ref_(i);
    }
    for (const ThetaRow& row : theta_rows_) g(r++) = bucket_angle(beta * row.basis);
    for (int k = 1; k <= kDegree - 2; ++k) {
      const Eigen::Vector4d d = kDegree * (beta.col(k + 1) - beta.col(k));
      for (const PumpFlowPiece& piece : flow_pieces_)
        g(r++) = piece.coefficients.dot(d) / flow_max_(piece.pump) - options_.flow_fraction * T;
    }
    GroundClearance c;
    for (const ClearanceRow& row : clearance_rows_) {
      for (BucketPoint p : {BucketPoint::tip, BucketPoint::heel}) {
        if (!task_.ground.clearance(model_, beta * row.basis, p, 0, c)) return false;
        g(r++) = c.value;
      }
    }
    return g.allFinite();
  }

  int jacobian_nonzeros() const override { return int(jac_rows_.size()); }

  void jacobian_structure(Eigen::Ref<nlp::VectorXi> rows, Eigen::Ref<nlp::VectorXi> cols) const override {
    for (std::size_t e = 0; e < jac_rows_.size(); ++e) {
      rows(Eigen::Index(e)) = jac_rows_[e];
      cols(Eigen::Index(e)) = jac_cols_[e];
    }
  }

  bool jacobian_values(const Eigen::Ref<const nlp::VectorXd>& x, Eigen::Ref<nlp::VectorXd> values) override {
    const ControlPoints beta = control_points(x);
    int e = 0;
    // Velocity rows, in the order of build_rows().
    for (int k = 1; k <= kDegree - 2; ++k) {
      for (const VelocitySide& side : velocity_sides_) {
        const int i = side.coordinate;
        // d/dT of n(β_{k+1} − β_k) − v T, with dβ₁/dT = q̇₀/n and dβ₇/dT = −q̇_T/n.
        double dT = -(side.upper ? v_max_(i) : v_min_(i));
        if (k == 1) dT -= task_.qdot_start(i);
        if (k + 1 == kDegree - 1) dT -= task_.qdot_end(i);
        if (k + 1 <= kDegree - 2) values(e++) = kDegree;   // β_{k+1} free
        if (k >= 2) values(e++) = -kDegree;                // β_k free
        values(e++) = dT;
      }
    }
    if (force_rows_ > 0) {
      const NodeCache& c = nodes(x);
      const double T = x(kT);
      for (int j = 0; j < options_.quadrature_nodes; ++j) {
        const CylinderDynamics::InverseDynamicsJacobian& J = c.jac[std::size_t(j)];
        // du/dβ_k = du/dq b_k + du/dq̇ b'_k/T + M_L b''_k/T² (4 × 4 per control point).
        const auto block = [&](int k) -> Eigen::Matrix4d {
          return J.du_dx.leftCols<4>() * b0_(k, j) + J.du_dx.rightCols<4>() * (b1_(k, j) / T) +
                 J.du_dv * (b2_(k, j) / (T * T));
        };
        Eigen::Vector4d dT = -(J.du_dx.rightCols<4>() * c.qd[std::size_t(j)] + 2.0 * J.du_dv * c.qdd[std::size_t(j)]) / T;
        dT += (block(1) * task_.qdot_start - block(kDegree - 1) * task_.qdot_end) / kDegree;
        Eigen::Matrix4d blocks[kFree];
        for (int k = 0; k < kFree; ++k) blocks[k] = block(k + 2);
        for (int i = 0; i < 4; ++i) {
          for (int k = 0; k < kFree; ++k)
            for (int l = 0; l < 4; ++l) values(e++) = blocks[k](i, l) / u_ref_(i);
          values(e++) = dT(i) / u_ref_(i);
        }
      }
    }
    for (const ThetaRow& row : theta_rows_) {
      const Eigen::Vector4d q = beta * row.basis;
      const Eigen::Vector4d dtheta = bucket_angle_gradient(q);
      for (int k = 2; k <= kDegree - 2; ++k) {
        if (row.basis(k) == 0.0) continue;
        for (int i = 1; i < 4; ++i) values(e++) = dtheta(i) * row.basis(k);
      }
      const Eigen::Vector4d dq_dT = (row.basis(1) * task_.qdot_start - row.basis(kDegree - 1) * task_.qdot_end) / kDegree;
      values(e++) = dtheta.dot(dq_dT);
    }
    // Flow rows, in the order of build_rows(): constant.
    for (int k = 1; k <= kDegree - 2; ++k) {
      for (const PumpFlowPiece& piece : flow_pieces_) {
        const Eigen::Vector4d w = piece.coefficients / flow_max_(piece.pump);
        double dT = -options_.flow_fraction;
        if (k == 1) dT -= w.dot(task_.qdot_start);
        if (k + 1 == kDegree - 1) dT -= w.dot(task_.qdot_end);
        for (int i = 0; i < 4; ++i) {
          if (w(i) == 0.0) continue;
          if (k + 1 <= kDegree - 2) values(e++) = kDegree * w(i);
          if (k >= 2) values(e++) = -kDegree * w(i);
        }
        values(e++) = dT;
      }
    }
    GroundClearance c;
    for (const ClearanceRow& row : clearance_rows_) {
      const Eigen::Vector4d q = beta * row.basis;
      const Eigen::Vector4d dq_dT = (row.basis(1) * task_.qdot_start - row.basis(kDegree - 1) * task_.qdot_end) / kDegree;
      for (BucketPoint p : {BucketPoint::tip, BucketPoint::heel}) {
        if (!task_.ground.clearance(model_, q, p, 1, c)) return false;
        for (int k = 2; k <= kDegree - 2; ++k)
          for (int i = 0; i < 4; ++i) values(e++) = c.gradient(i) * row.basis(k);
        values(e++) = c.gradient.dot(dq_dT);
      }
    }
    return values.allFinite();
  }

  /// @brief Ipopt gets the Hessian of the Lagrangian (below) unless TransferOptions::hessian
  ///        is false (then limited-memory BFGS); NLopt never asks for it.
  bool has_hessian() const override { return options_.hessian; }

  /// @brief ∇²(σ f + λᵀ g). Objective and force rows: node by node in z = (q, q̇, q̈)
  ///        (force_hessian_blocks(), then mapped onto β₂…β₆, which z is linear in at fixed T),
  ///        and the T row and column by a forward difference of the exact gradient. The
  ///        bucket-angle rows analytically (θ = Σ θ_i(L_i) with L_i linear in x, so
  ///        ∇²θ = Σ θ_i''(L_i) a_i a_iᵀ), the clearance rows through ∇²_q of the ground
  ///        distance; velocity and flow rows are linear. Newton steps cut Ipopt's iterations
  ///        from ≈ 50 (L-BFGS) to ≈ 15.
  bool hessian(const Eigen::Ref<const nlp::VectorXd>& x, double objective_factor,
               const Eigen::Ref<const nlp::VectorXd>& lambda, Eigen::Ref<nlp::MatrixXd> hess) override {
    hess.setZero();
    const double* lambda_force = force_rows_ > 0 ? lambda.data() + velocity_rows_ : nullptr;
    bool force_active = false;
    for (int r = 0; r < force_rows_; ++r) force_active = force_active || lambda(velocity_rows_ + r) != 0.0;
    if (objective_factor != 0.0 || force_active) {
      if (!force_hessian_blocks(x, objective_factor, lambda_force, hess)) return false;
      // T column: ∂/∂T of the gradient; z depends on T non-linearly (1/T, 1/T², β₁ and β₇).
      nlp::VectorXd xp = x, g0(kVariables), g1(kVariables);
      if (!lagrangian_gradient(x, objective_factor, lambda_force, g0)) return false;
      const double h = 1.5e-8 * std::max(1.0, std::abs(x(kT)));
      xp(kT) = x(kT) + h;
      if (!lagrangian_gradient(xp, objective_factor, lambda_force, g1)) return false;
      const nlp::VectorXd column = (g1 - g0) / (xp(kT) - x(kT));
      hess.col(kT) = column;
      hess.row(kT) = column.transpose();
    }
    const ControlPoints beta = control_points(x);
    int r = velocity_rows_ + force_rows_;
    for (const ThetaRow& row : theta_rows_) {
      const double l = lambda(r++);
      if (l == 0.0) continue;
      const Eigen::Vector4d q = beta * row.basis;
      const LinkageState<double> s = model_.linkage().evaluate_lengths(q);
      const Eigen::Vector4d d2 = s.d2theta_dL2();
      const Eigen::Vector4d dq_dT =
          (row.basis(1) * task_.qdot_start - row.basis(kDegree - 1) * task_.qdot_end) / kDegree;
      for (int i = 1; i < 4; ++i) {
        nlp::VectorXd a = nlp::VectorXd::Zero(kVariables);  // ∂L_i/∂x
        for (int k = 2; k <= kDegree - 2; ++k) a(4 * (k - 2) + i) = row.basis(k);
        a(kT) = dq_dT(i);
        hess.noalias() += (l * d2(i)) * (a * a.transpose());
      }
    }
    r += flow_rows_;  // linear
    // Clearance rows: h(q) with q = A x + const, so ∇²h = A ∇²_q h Aᵀ.
    GroundClearance c;
    for (const ClearanceRow& row : clearance_rows_) {
      const Eigen::Vector4d q = beta * row.basis;
      Eigen::Matrix<double, kVariables, 4> A = Eigen::Matrix<double, kVariables, 4>::Zero();
      for (int k = 2; k <= kDegree - 2; ++k) A.block<4, 4>(4 * (k - 2), 0).diagonal().setConstant(row.basis(k));
      A.row(kT) = ((row.basis(1) * task_.qdot_start - row.basis(kDegree - 1) * task_.qdot_end) / kDegree).transpose();
      for (BucketPoint p : {BucketPoint::tip, BucketPoint::heel}) {
        const double l = lambda(r++);
        if (l == 0.0) continue;
        if (!task_.ground.clearance(model_, q, p, 2, c)) return false;
        hess.noalias() += l * (A * c.hessian * A.transpose());
      }
    }
    return hess.allFinite();
  }

  // ---- helpers ------------------------------------------------------------------------------

  using ControlPoints = TransferCurve::ControlPoints;

  /// @brief All nine control points for a vector x (boundary conditions applied).
  ControlPoints control_points(const Eigen::Ref<const nlp::VectorXd>& x) const {
    const double T = x(kT);
    ControlPoints beta;
    beta.col(0) = task_.q_start;
    beta.col(1) = task_.q_start + T * task_.qdot_start / kDegree;
    for (int k = 0; k < kFree; ++k) beta.col(k + 2) = x.segment<4>(4 * k);
    beta.col(kDegree - 1) = task_.q_end - T * task_.qdot_end / kDegree;
    beta.col(kDegree) = task_.q_end;
    return beta;
  }

  /// @brief The curve of a vector x.
  TransferCurve curve(const Eigen::Ref<const nlp::VectorXd>& x) const {
    return TransferCurve(control_points(x), x(kT));
  }

  /// @brief The starting point: a straight line in q_L between the ends with a trapezoid-like
  ///        speed profile (inner control points evenly spaced, β₁ and β₇ from the boundary
  ///        velocities) and the shortest T that keeps its velocity control points within 60 %
  ///        of the velocity (and flow) limits, clamped to the duration bounds.
  nlp::VectorXd initial_guess_vector() const {
    const Eigen::Vector4d delta = task_.q_end - task_.q_start;
    nlp::VectorXd x(kVariables);
    for (int k = 0; k < kFree; ++k) {
      const double w = double(k + 1) / double(kDegree - 2);  // β_k at (k − 1)/6 of the way
      x.segment<4>(4 * k) = (task_.q_start + w * delta).cwiseMax(q_min_).cwiseMin(q_max_);
    }
    // n(β_{k+1} − β_k) depends on T through β₁ and β₇ only: a few fixed-point passes.
    double T = t_lo_;
    for (int pass = 0; pass < 3; ++pass) {
      x(kT) = T;
      const ControlPoints beta = control_points(x);
      double need = t_lo_;
      for (int k = 0; k < kDegree; ++k) {
        for (int i = 0; i < 4; ++i) {
          const double d = kDegree * (beta(i, k + 1) - beta(i, k));  // velocity point × T
          const double lim = d > 0.0 ? v_max_(i) : -v_min_(i);
          need = std::max(need, std::abs(d) / (0.6 * lim));
        }
        // Flows are positively homogeneous: f(d) / f_max = T × the flow ratio of the velocity.
        if (options_.flow_limits)
          need = std::max(need, pump_flow_ratio(model_.limits(), kDegree * (beta.col(k + 1) - beta.col(k))) /
                                    (0.6 * options_.flow_fraction));
      }
      T = std::clamp(need, t_lo_, t_hi_);
    }
    x(kT) = T;
    return x;
  }

  /// @brief ∫₀ᵀ ½ uᵀ W_u u dt by the quadrature, and max_t,i |u_i|/u_ref,i on `samples` points.
  void force_report(const TransferCurve& c, double& force_cost, double& max_ratio, int samples = 200) const {
    const double T = c.duration();
    double sum = 0.0;
    for (int j = 0; j < options_.quadrature_nodes; ++j) {
      const double t = nodes_(j) * T;
      const Eigen::Vector4d u = model_.cylinder_dynamics().inverse_dynamics(
          c.position(t), c.velocity(t), c.acceleration(t), task_.payload_mass);
      sum += node_weights_(j) * 0.5 * u.dot(weight_.cwiseProduct(u));
    }
    force_cost = T * sum;
    max_ratio = 0.0;
    for (int j = 0; j <= samples; ++j) {
      const double t = T * double(j) / double(samples);
      const Eigen::Vector4d u = model_.cylinder_dynamics().inverse_dynamics(
          c.position(t), c.velocity(t), c.acceleration(t), task_.payload_mass);
      max_ratio = std::max(max_ratio, u.cwiseQuotient(u_ref_).cwiseAbs().maxCoeff());
    }
  }

  /// @brief max_t,i f_i / f_max,i (exact flows) and the smallest clearance of tip and heel
  ///        above the task's ground (+infinity without one) on `samples` + 1 points.
  void flow_and_clearance_report(const TransferCurve& c, double& max_flow_ratio, double& min_clearance,
                                 int samples = 200) const {
    const double T = c.duration();
    max_flow_ratio = 0.0;
    min_clearance = std::numeric_limits<double>::infinity();
    GroundClearance g;
    for (int j = 0; j <= samples; ++j) {
      const double t = T * double(j) / double(samples);
      max_flow_ratio = std::max(max_flow_ratio, pump_flow_ratio(model_.limits(), c.velocity(t)));
      if (!task_.ground.enabled) continue;
      for (BucketPoint p : {BucketPoint::tip, BucketPoint::heel})
        if (task_.ground.clearance(model_, c.position(t), p, 0, g)) min_clearance = std::min(min_clearance, g.value);
    }
  }

  /// @brief θ = θ_B + θ_A + θ_K of q_L.
  double bucket_angle(const Eigen::Vector4d& q) const {
    const Eigen::Vector4d th = model_.joint_angles(q);
    return th(1) + th(2) + th(3);
  }

  /// @brief dθ/dq_L (the diagonal of J_L, swing entry zero).
  Eigen::Vector4d bucket_angle_gradient(const Eigen::Vector4d& q) const {
    Eigen::Vector4d d = model_.linkage().evaluate_lengths(q).dtheta_dL();
    d(0) = 0.0;
    return d;
  }

  const TransferTask& task() const noexcept { return task_; }
  const TransferOptions& options() const noexcept { return options_; }
  double duration_min() const noexcept { return t_lo_; }
  double duration_max() const noexcept { return t_hi_; }
  /// @brief The diagonal of W_u.
  const Eigen::Vector4d& force_weights() const noexcept { return weight_; }
  /// @brief u_ref,i = max(|u^l_i|, |u^u_i|).
  const Eigen::Vector4d& force_reference() const noexcept { return u_ref_; }
  /// @brief Number of velocity rows (the first rows of g: for k = 1…6, the coordinate sides
  ///        not implied by the flow rows); the force rows (node by node, four each) and then
  ///        the bucket-angle rows follow.
  int velocity_rows() const noexcept { return velocity_rows_; }
  int force_rows() const noexcept { return force_rows_; }
  int theta_rows() const noexcept { return int(theta_rows_.size()); }
  /// @brief Number of pump-flow rows (after the bucket-angle rows) and clearance rows (last).
  int flow_rows() const noexcept { return flow_rows_; }
  int clearance_rows() const noexcept { return 2 * int(clearance_rows_.size()); }

 private:
  struct ThetaRow {
    TransferCurve::Basis basis;  ///< q_L at the row = β · basis
  };
  struct VelocitySide {
    int coordinate = 0;
    bool upper = true;  ///< n Δβ ≤ v_max T; false: n Δβ ≥ v_min T
  };

  // True when the flow rows bound coordinate i on that side at least as tightly as its
  // velocity limit: a pump serving i with area a on that side allows at most
  // flow_fraction f_max / a (every other term of its flow row is non-negative on the
  // pattern that matches the signs).
  bool velocity_row_implied(int i, bool upper) const {
    if (!options_.flow_limits) return false;
    const Limits& lim = model_.limits();
    const double limit = upper ? v_max_(i) : -v_min_(i);
    for (int pump = 0; pump < 2; ++pump) {
      const double area = upper ? lim.pump_area_extend(pump, i) : lim.pump_area_retract(pump, i);
      if (area > 0.0 && options_.flow_fraction * flow_max_(pump) / area <= limit) return true;
    }
    return false;
  }
  struct ClearanceRow {
    TransferCurve::Basis basis;  ///< q_L at the row = β · basis
    double margin = 0.0;         ///< the clearance asked for there, m
  };

  // Per-node inverse dynamics and its Jacobians at one x (shared by gradient, constraints and
  // Jacobian, which the back ends call at the same point).
  struct NodeCache {
    nlp::VectorXd x;
    std::vector<CylinderDynamics::InverseDynamicsJacobian> jac;
    std::vector<Eigen::Vector4d> qd, qdd;
  };

  const NodeCache& nodes(const Eigen::Ref<const nlp::VectorXd>& x) {
    if (cache_.x.size() == x.size() && cache_.x == x) return cache_;
    const ControlPoints beta = control_points(x);
    const double T = x(kT);
    const std::size_t nq = std::size_t(options_.quadrature_nodes);
    cache_.jac.resize(nq);
    cache_.qd.resize(nq);
    cache_.qdd.resize(nq);
    for (std::size_t j = 0; j < nq; ++j) {
      const Eigen::Index c = Eigen::Index(j);
      const Eigen::Vector4d q = beta * b0_.col(c);
      cache_.qd[j] = beta * b1_.col(c) / T;
      cache_.qdd[j] = beta * b2_.col(c) / (T * T);
      model_.cylinder_dynamics().inverse_dynamics_jacobian(q, cache_.qd[j], cache_.qdd[j], task_.payload_mass,
                                                           cache_.jac[j]);
    }
    cache_.x = x;
    return cache_;
  }

  // The β₂…β₆ block of ∇²(σ f + Σ λ_r g_r) over the force rows, at fixed T. Per node,
  // φ = σ T w ½ uᵀ W u + λᵀ u/u_ref has ∇²_z φ = J_zᵀ (σ T w W) J_z + S with S = Σ_i g_i ∇²_z u_i,
  // g = ∂φ/∂u. u = M_L(q) q̈ + h_L(q, q̇) is linear in q̈ and quadratic in q̇, so S needs only
  // forward differences of J_zᵀ g in the 4 directions of q (the full Jacobian) and 4 of q̇ (the
  // affine ∂u/∂q̇, exact with a unit step); its q̈ rows and columns follow by symmetry. That is
  // 4 inverse-dynamics Jacobians per node instead of one per variable (21) for differencing
  // the whole gradient.
  bool force_hessian_blocks(const Eigen::Ref<const nlp::VectorXd>& x, double sigma, const double* lambda_force,
                            Eigen::Ref<nlp::MatrixXd> hess) {
    using Matrix12 = Eigen::Matrix<double, 12, 12>;
    using Matrix4x12 = Eigen::Matrix<double, 4, 12>;
    const NodeCache& c = nodes(x);
    const ControlPoints beta = control_points(x);
    const double T = x(kT);
    const CylinderDynamics& dyn = model_.cylinder_dynamics();
    const auto jz = [](const CylinderDynamics::InverseDynamicsJacobian& J) {
      Matrix4x12 out;
      out << J.du_dx, J.du_dv;
      return out;
    };
    Eigen::Matrix<double, 12, kVariables - 1> A = Eigen::Matrix<double, 12, kVariables - 1>::Zero();
    CylinderDynamics::InverseDynamicsJacobian Jp;
    Eigen::Matrix4d M_unused;
    for (int j = 0; j < options_.quadrature_nodes; ++j) {
      const std::size_t jj = std::size_t(j);
      const CylinderDynamics::InverseDynamicsJacobian& J = c.jac[jj];
      const Eigen::Vector4d q = beta * b0_.col(j);
      Eigen::Vector4d g = (sigma * T * node_weights_(j)) * weight_.cwiseProduct(J.u);
      if (lambda_force) g += Eigen::Map<const Eigen::Vector4d>(lambda_force + 4 * j).cwiseQuotient(u_ref_);
      const Matrix4x12 Jz = jz(J);
      Matrix12 H = Jz.transpose() * ((sigma * T * node_weights_(j)) * weight_).asDiagonal() * Jz;
      const Eigen::Matrix<double, 12, 1> base = Jz.transpose() * g;
      Matrix12 S = Matrix12::Zero();
      for (int a = 0; a < 4; ++a) {
        Eigen::Vector4d qp = q;
        const double h = 1.5e-8 * std::max(1.0, std::abs(q(a)));
        qp(a) += h;
        dyn.inverse_dynamics_jacobian(qp, c.qd[jj], c.qdd[jj], task_.payload_mass, Jp);
        S.col(a) = (jz(Jp).transpose() * g - base) / (qp(a) - q(a));
      }
      const Eigen::Matrix4d V = J.du_dx.rightCols<4>();
      for (int a = 0; a < 4; ++a) {
        Eigen::Vector4d qdp = c.qd[jj];
        qdp(a) += 1.0;
        S.block<4, 1>(4, 4 + a) = (dyn.velocity_jacobian(q, qdp, task_.payload_mass, M_unused) - V).transpose() * g;
      }
      S.block<4, 4>(0, 0) = 0.5 * (S.block<4, 4>(0, 0) + S.block<4, 4>(0, 0).transpose()).eval();
      S.block<4, 4>(4, 4) = 0.5 * (S.block<4, 4>(4, 4) + S.block<4, 4>(4, 4).transpose()).eval();
      S.block<4, 4>(0, 4) = S.block<4, 4>(4, 0).transpose();
      S.block<4, 4>(0, 8) = S.block<4, 4>(8, 0).transpose();
      H += S;
      for (int k = 0; k < kFree; ++k) {
        A.block<4, 4>(0, 4 * k).diagonal().setConstant(b0_(k + 2, j));
        A.block<4, 4>(4, 4 * k).diagonal().setConstant(b1_(k + 2, j) / T);
        A.block<4, 4>(8, 4 * k).diagonal().setConstant(b2_(k + 2, j) / (T * T));
      }
      hess.topLeftCorner<kVariables - 1, kVariables - 1>().noalias() += A.transpose() * H * A;
    }
    return hess.allFinite();
  }

  // ∇(σ f + Σ λ_r g_r) over the force rows (λ_force: their multipliers, node by node, or null):
  // both are sums over the nodes of a weight vector times du/dx, so they share one chain rule.
  bool lagrangian_gradient(const Eigen::Ref<const nlp::VectorXd>& x, double sigma, const double* lambda_force,
                           Eigen::Ref<nlp::VectorXd> grad) {
    const NodeCache& c = nodes(x);
    const double T = x(kT);
    ControlPoints G = ControlPoints::Zero();  // d/dβ_k at fixed T, all nine control points
    double dT = 0.0, sum = 0.0;
    for (int j = 0; j < options_.quadrature_nodes; ++j) {
      const CylinderDynamics::InverseDynamicsJacobian& J = c.jac[std::size_t(j)];
      const Eigen::Vector4d& u = J.u;
      sum += node_weights_(j) * 0.5 * u.dot(weight_.cwiseProduct(u));
      Eigen::Vector4d g = (sigma * T * node_weights_(j)) * weight_.cwiseProduct(u);
      if (lambda_force) g += Eigen::Map<const Eigen::Vector4d>(lambda_force + 4 * j).cwiseQuotient(u_ref_);
      const Eigen::Vector4d a = J.du_dx.leftCols<4>().transpose() * g;
      const Eigen::Vector4d b = J.du_dx.rightCols<4>().transpose() * g;
      const Eigen::Vector4d d = J.du_dv.transpose() * g;
      for (int k = 0; k <= kDegree; ++k)
        G.col(k) += b0_(k, j) * a + (b1_(k, j) / T) * b + (b2_(k, j) / (T * T)) * d;
      // ∂q̇/∂T = −q̇/T and ∂q̈/∂T = −2q̈/T at fixed β.
      dT -= (b.dot(c.qd[std::size_t(j)]) + 2.0 * d.dot(c.qdd[std::size_t(j)])) / T;
    }
    dT += sigma * (sum + options_.time_weight);
    // β₁ and β₇ move with T.
    dT += G.col(1).dot(task_.qdot_start) / kDegree - G.col(kDegree - 1).dot(task_.qdot_end) / kDegree;
    for (int k = 0; k < kFree; ++k) grad.segment<4>(4 * k) = G.col(k + 2);
    grad(kT) = dT;
    return grad.allFinite();
  }

  void validate() const {
    const TransferTask& t = task_;
    const auto finite = [](const Eigen::Vector4d& v) { return v.allFinite(); };
    if (!finite(t.q_start) || !finite(t.qdot_start) || !finite(t.q_end) || !finite(t.qdot_end) ||
        !std::isfinite(t.payload_mass) || !std::isfinite(t.theta_min) || !std::isfinite(t.theta_max))
      excaplan::detail::raise("transfer: boundary values must be finite");
    if (t.payload_mass < 0.0) excaplan::detail::raise("transfer: the payload mass must not be negative");
    const TransferOptions& o = options_;
    if (o.quadrature_nodes < 2 || o.quadrature_nodes > 64)
      excaplan::detail::raise("transfer: quadrature_nodes must lie in [2, 64]");
    if (!o.force_weight.allFinite() || (o.force_weight.array() < 0.0).any() || !(o.force_weight.sum() > 0.0))
      excaplan::detail::raise("transfer: force_weight must be non-negative, finite and not all zero");
    if (!std::isfinite(o.time_weight) || o.time_weight < 0.0)
      excaplan::detail::raise("transfer: time_weight must be finite and non-negative");
    if (!(o.force_fraction > 0.0 && o.force_fraction <= 1.0))
      excaplan::detail::raise("transfer: force_fraction must lie in (0, 1]");
    if (!(o.velocity_fraction > 0.0 && o.velocity_fraction <= 1.0))
      excaplan::detail::raise("transfer: velocity_fraction must lie in (0, 1]");
    if (o.theta_samples < 0 || o.theta_samples > 200)
      excaplan::detail::raise("transfer: theta_samples must lie in [0, 200]");
    if (!(o.flow_fraction > 0.0 && o.flow_fraction <= 1.0))
      excaplan::detail::raise("transfer: flow_fraction must lie in (0, 1]");
    if (o.clearance_samples < 0 || o.clearance_samples > 200)
      excaplan::detail::raise("transfer: clearance_samples must lie in [0, 200]");
    if (!(o.clearance_margin >= 0.0 && std::isfinite(o.clearance_margin)))
      excaplan::detail::raise("transfer: clearance_margin must be finite and non-negative");
    if (!(o.clearance_ramp > 0.0 && o.clearance_ramp <= 1.0))
      excaplan::detail::raise("transfer: clearance_ramp must lie in (0, 1]");
    if (t.ground.enabled) {
      t.ground.terrain.check();
      if (!(t.ground.trench_half_width > 0.0 && std::isfinite(t.ground.trench_half_width)))
        excaplan::detail::raise("transfer: the ground's trench_half_width must be finite and positive");
      for (std::size_t k = 0; k < t.ground.trench.size(); ++k) {
        if (!t.ground.trench[k].allFinite()) excaplan::detail::raise("transfer: the ground's trench must be finite");
        if (k > 0 && !(t.ground.trench[k](0) < t.ground.trench[k - 1](0)))
          excaplan::detail::raise("transfer: the ground's trench must have decreasing x");
      }
    }
    if (!(o.min_duration > 0.0 && o.min_duration < o.max_duration && std::isfinite(o.max_duration)))
      excaplan::detail::raise("transfer: need 0 < min_duration < max_duration < infinity");
    const Linkage& linkage = model_.linkage();
    if (linkage.check_lengths(t.q_start, 1e-9) != LinkageStatus::ok)
      excaplan::detail::raise("transfer: the start q_L is outside the strokes or swing limits");
    if (linkage.check_lengths(t.q_end, 1e-9) != LinkageStatus::ok)
      excaplan::detail::raise("transfer: the end q_L is outside the strokes or swing limits");
    const Limits& lim = model_.limits();
    const double tol = 1e-9;
    const Eigen::Vector4d vmin = o.velocity_fraction * lim.velocity_min, vmax = o.velocity_fraction * lim.velocity_max;
    for (int i = 0; i < 4; ++i) {
      if (t.qdot_start(i) < vmin(i) - tol || t.qdot_start(i) > vmax(i) + tol)
        excaplan::detail::raise("transfer: the start velocity exceeds the velocity limits (coordinate " +
                                std::to_string(i) + ")");
      if (t.qdot_end(i) < vmin(i) - tol || t.qdot_end(i) > vmax(i) + tol)
        excaplan::detail::raise("transfer: the end velocity exceeds the velocity limits (coordinate " +
                                std::to_string(i) + ")");
    }
    if (o.flow_limits) {
      // The curve's first and last derivative control points are T q̇₀ and T q̇_T.
      const double bound = o.flow_fraction * (1.0 + 1e-9);
      if (pump_flow_ratio(lim, t.qdot_start) > bound)
        excaplan::detail::raise("transfer: the start velocity exceeds flow_fraction of the pump flow limits");
      if (pump_flow_ratio(lim, t.qdot_end) > bound)
        excaplan::detail::raise("transfer: the end velocity exceeds flow_fraction of the pump flow limits");
    }
    if (t.bound_bucket_angle) {
      if (!(t.theta_min < t.theta_max))
        excaplan::detail::raise("transfer: theta_min must be below theta_max");
      const double th0 = bucket_angle(t.q_start), th1 = bucket_angle(t.q_end), eps = 1e-7;
      if (th0 < t.theta_min - eps || th0 > t.theta_max + eps)
        excaplan::detail::raise("transfer: the start bucket angle " + std::to_string(th0) +
                                " violates eq. (9)'s bounds");
      if (th1 < t.theta_min - eps || th1 > t.theta_max + eps)
        excaplan::detail::raise("transfer: the end bucket angle " + std::to_string(th1) +
                                " violates eq. (9)'s bounds");
    }
  }

  void add_entry(int row, int col) {
    jac_rows_.push_back(row);
    jac_cols_.push_back(col);
  }

  void build_rows() {
    int r = 0;
    for (int i = 0; i < 4; ++i)
      for (bool upper : {true, false})
        if (!velocity_row_implied(i, upper)) velocity_sides_.push_back({i, upper});
    for (int k = 1; k <= kDegree - 2; ++k) {
      for (const VelocitySide& side : velocity_sides_) {
        const int i = side.coordinate;
        if (k + 1 <= kDegree - 2) add_entry(r, 4 * (k + 1 - 2) + i);
        if (k >= 2) add_entry(r, 4 * (k - 2) + i);
        add_entry(r, kT);
        ++r;
      }
    }
    velocity_rows_ = r;
    if (options_.force_limits) {
      for (int j = 0; j < options_.quadrature_nodes; ++j)
        for (int i = 0; i < 4; ++i, ++r)
          for (int col = 0; col < kVariables; ++col) add_entry(r, col);
      force_rows_ = r - velocity_rows_;
    }
    if (task_.bound_bucket_angle) {
      // θ(β_k) for the control points that move (eq. (9)): β₂…β₆ always, β₁ and β₇ only when
      // the pitch part of their boundary velocity is non-zero (otherwise they equal the fixed
      // end points and the row would be constant).
      const auto moves = [](const Eigen::Vector4d& v) { return v.tail<3>().cwiseAbs().maxCoeff() > 0.0; };
      for (int k = 1; k <= kDegree - 1; ++k) {
        if ((k == 1 && !moves(task_.qdot_start)) || (k == kDegree - 1 && !moves(task_.qdot_end))) continue;
        ThetaRow row;
        row.basis.setZero();
        row.basis(k) = 1.0;
        theta_rows_.push_back(row);
      }
      // Uniform samples: where the bound is active along an arc, the curve dips between two
      // samples by ≈ θ'' δ²/8 (δ the spacing): measured 1.7e-3 rad with 16 samples, 5e-4 with
      // the default 32, 1.3e-4 with 64 (tests/global/test_transfer_problem.cpp).
      for (int m = 1; m <= options_.theta_samples; ++m) {
        ThetaRow row;
        row.basis = TransferCurve::basis(double(m) / double(options_.theta_samples + 1));
        theta_rows_.push_back(row);
      }
      for (const ThetaRow& row : theta_rows_) {
        for (int k = 2; k <= kDegree - 2; ++k) {
          if (row.basis(k) == 0.0) continue;
          for (int i = 1; i < 4; ++i) add_entry(r, 4 * (k - 2) + i);
        }
        add_entry(r, kT);
        ++r;
      }
    }
    const int flow_begin = r;
    for (int k = 1; k <= kDegree - 2; ++k) {
      for (const PumpFlowPiece& piece : flow_pieces_) {
        for (int i = 0; i < 4; ++i) {
          if (piece.coefficients(i) == 0.0) continue;
          if (k + 1 <= kDegree - 2) add_entry(r, 4 * (k + 1 - 2) + i);
          if (k >= 2) add_entry(r, 4 * (k - 2) + i);
        }
        add_entry(r, kT);
        ++r;
      }
    }
    flow_rows_ = r - flow_begin;
    if (task_.ground.enabled) {
      const int n = options_.clearance_samples;
      for (int m = 1; m <= n; ++m) {
        ClearanceRow row;
        const double s = double(m) / double(n + 1);
        row.basis = TransferCurve::basis(s);
        const double from_contact = task_.ground.contact == GroundContact::start ? s
                                    : task_.ground.contact == GroundContact::end ? 1.0 - s
                                                                                 : 1.0;
        row.margin = options_.clearance_margin * std::min(1.0, from_contact / options_.clearance_ramp);
        clearance_rows_.push_back(row);
        for (int p = 0; p < 2; ++p, ++r) {
          for (int k = 2; k <= kDegree - 2; ++k)
            for (int i = 0; i < 4; ++i) add_entry(r, 4 * (k - 2) + i);
          add_entry(r, kT);
        }
      }
    }
    rows_ = r;
  }

  const Model& model_;
  TransferTask task_;
  TransferOptions options_;
  Eigen::Vector4d q_min_, q_max_, v_min_, v_max_;
  Eigen::Vector4d weight_ = Eigen::Vector4d::Zero(), u_ref_ = Eigen::Vector4d::Ones();
  Eigen::VectorXd nodes_, node_weights_;
  Eigen::Matrix<double, 9, Eigen::Dynamic> b0_, b1_, b2_;
  double t_lo_ = 0.0, t_hi_ = 0.0;
  int rows_ = 0, velocity_rows_ = 0, force_rows_ = 0, flow_rows_ = 0;
  Eigen::Vector2d flow_max_ = Eigen::Vector2d::Ones();
  std::vector<PumpFlowPiece> flow_pieces_;
  NodeCache cache_;
  std::vector<VelocitySide> velocity_sides_;
  std::vector<ThetaRow> theta_rows_;
  std::vector<ClearanceRow> clearance_rows_;
  std::vector<int> jac_rows_, jac_cols_;
};

/// @brief Solves one transfer (phase 1 or 3) with the chosen back end. Bad inputs throw
///        excaplan::invalid_argument (from TransferProblem); a failing solve never throws and
///        comes back as a status with the last iterate.
inline TransferPlan plan_transfer(const Model& model, const TransferTask& task, nlp::Backend backend,
                                  const TransferOptions& options = {}) {
  TransferProblem problem(model, task, options);
  TransferPlan plan;
  const nlp::Result r = nlp::solve(problem, backend, options.solver);
  plan.status = r.status;
  plan.message = r.message;
  plan.solve_time = r.solve_time;
  plan.iterations = r.iterations;
  plan.constraint_violation = r.max_violation();
  nlp::VectorXd x = r.x.size() == TransferProblem::kVariables ? r.x : problem.initial_guess_vector();
  x(TransferProblem::kT) = std::clamp(x(TransferProblem::kT), problem.duration_min(), problem.duration_max());
  if (!x.allFinite()) x = problem.initial_guess_vector();
  plan.curve = problem.curve(x);
  plan.duration = x(TransferProblem::kT);
  problem.objective(x, plan.objective);
  problem.force_report(plan.curve, plan.force_cost, plan.max_force_ratio);
  problem.flow_and_clearance_report(plan.curve, plan.max_flow_ratio, plan.min_clearance);
  return plan;
}

}  // namespace excaplan::global
