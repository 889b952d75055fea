#pragma once
/// @file transfer_problem.hpp
/// @brief Phases 1 and 3 of the global planner (paper section III-B, eqs. (7)–(9)) as an
///        nlp::Problem: a degree-8 Bernstein curve in q_L and its duration T that minimise the
///        force integral of the nominal inverse dynamics. Decision variables, constraint rows,
///        cost and derivatives: docs/global-planner.md.

#include "excaplan/common.hpp"
#include "excaplan/global/transfer_ground.hpp"
#include "excaplan/global/transfer_options.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/model/pump_flow.hpp"
#include "excaplan/nlp/problem.hpp"
#include "excaplan/trajectory/bernstein.hpp"

#include <Eigen/Core>

#include <vector>

namespace excaplan::global {

namespace detail {

/// @brief Gauss–Legendre nodes and weights on [0, 1] (Newton on P_n from Chebyshev guesses).
void gauss_legendre(int n, Eigen::VectorXd& nodes, Eigen::VectorXd& weights);

}  // namespace detail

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
  TransferProblem(const Model& model, const TransferTask& task, const TransferOptions& options = {});

  // ---- nlp::Problem -----------------------------------------------------------------------

  int num_variables() const override { return kVariables; }
  int num_constraints() const override { return rows_; }

  void bounds(Eigen::Ref<nlp::VectorXd> x_lower, Eigen::Ref<nlp::VectorXd> x_upper,
              Eigen::Ref<nlp::VectorXd> g_lower, Eigen::Ref<nlp::VectorXd> g_upper) const override;

  void initial_guess(Eigen::Ref<nlp::VectorXd> x0) const override { x0 = initial_guess_vector(); }

  bool objective(const Eigen::Ref<const nlp::VectorXd>& x, double& f) override;

  bool gradient(const Eigen::Ref<const nlp::VectorXd>& x, Eigen::Ref<nlp::VectorXd> grad) override;

  bool constraints(const Eigen::Ref<const nlp::VectorXd>& x, Eigen::Ref<nlp::VectorXd> g) override;

  int jacobian_nonzeros() const override { return int(jac_rows_.size()); }

  void jacobian_structure(Eigen::Ref<nlp::VectorXi> rows, Eigen::Ref<nlp::VectorXi> cols) const override;

  bool jacobian_values(const Eigen::Ref<const nlp::VectorXd>& x, Eigen::Ref<nlp::VectorXd> values) override;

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
               const Eigen::Ref<const nlp::VectorXd>& lambda, Eigen::Ref<nlp::MatrixXd> hess) override;

  // ---- helpers ------------------------------------------------------------------------------

  using ControlPoints = TransferCurve::ControlPoints;

  /// @brief All nine control points for a vector x (boundary conditions applied).
  ControlPoints control_points(const Eigen::Ref<const nlp::VectorXd>& x) const;

  /// @brief The curve of a vector x.
  TransferCurve curve(const Eigen::Ref<const nlp::VectorXd>& x) const;

  /// @brief The starting point: a straight line in q_L between the ends with a trapezoid-like
  ///        speed profile (inner control points evenly spaced, β₁ and β₇ from the boundary
  ///        velocities) and the shortest T that keeps its velocity control points within 60 %
  ///        of the velocity (and flow) limits, clamped to the duration bounds.
  nlp::VectorXd initial_guess_vector() const;

  /// @brief ∫₀ᵀ ½ uᵀ W_u u dt by the quadrature, and max_t,i |u_i|/u_ref,i on `samples` points.
  void force_report(const TransferCurve& c, double& force_cost, double& max_ratio, int samples = 200) const;

  /// @brief max_t,i f_i / f_max,i (exact flows) and the smallest clearance of tip and heel
  ///        above the task's ground (+infinity without one) on `samples` + 1 points.
  void flow_and_clearance_report(const TransferCurve& c, double& max_flow_ratio, double& min_clearance,
                                 int samples = 200) const;

  /// @brief θ = θ_B + θ_A + θ_K of q_L.
  double bucket_angle(const Eigen::Vector4d& q) const;

  /// @brief dθ/dq_L (the diagonal of J_L, swing entry zero).
  Eigen::Vector4d bucket_angle_gradient(const Eigen::Vector4d& q) const;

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
  bool velocity_row_implied(int i, bool upper) const;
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

  const NodeCache& nodes(const Eigen::Ref<const nlp::VectorXd>& x);

  // The β₂…β₆ block of ∇²(σ f + Σ λ_r g_r) over the force rows, at fixed T. Per node,
  // φ = σ T w ½ uᵀ W u + λᵀ u/u_ref has ∇²_z φ = J_zᵀ (σ T w W) J_z + S with S = Σ_i g_i ∇²_z u_i,
  // g = ∂φ/∂u. u = M_L(q) q̈ + h_L(q, q̇) is linear in q̈ and quadratic in q̇, so S needs only
  // forward differences of J_zᵀ g in the 4 directions of q (the full Jacobian) and 4 of q̇ (the
  // affine ∂u/∂q̇, exact with a unit step); its q̈ rows and columns follow by symmetry. That is
  // 4 inverse-dynamics Jacobians per node instead of one per variable (21) for differencing
  // the whole gradient.
  bool force_hessian_blocks(const Eigen::Ref<const nlp::VectorXd>& x, double sigma, const double* lambda_force,
                            Eigen::Ref<nlp::MatrixXd> hess);

  // ∇(σ f + Σ λ_r g_r) over the force rows (λ_force: their multipliers, node by node, or null):
  // both are sums over the nodes of a weight vector times du/dx, so they share one chain rule.
  bool lagrangian_gradient(const Eigen::Ref<const nlp::VectorXd>& x, double sigma, const double* lambda_force,
                           Eigen::Ref<nlp::VectorXd> grad);

  void validate() const;

  void add_entry(int row, int col);

  void build_rows();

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

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/transfer_problem.hxx"
#include "excaplan/global/transfer_problem_derivatives.hxx"
#endif

// plan_transfer(), which used to be declared here (after the class: its definitions need it).
#include "excaplan/global/transfer_planner.hpp"
