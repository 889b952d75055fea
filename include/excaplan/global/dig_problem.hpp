#pragma once
/// @file dig_problem.hpp
/// @brief The phase-2 (dig) NLP of section III-A as an nlp::Problem: waypoints L_0 … L_n₂ and
///        the epigraph volume V, cost eq. (4), volume eq. (6) capped by V_cap(θ_n₂) (Fig. 4),
///        the constraints of Fig. 5, a sparse exact Jacobian and the exact Lagrangian Hessian.
///        Design notes and their measurements: docs/global-planner.md.

#include "excaplan/common.hpp"
#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/global/dig_waypoint.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/nlp/problem.hpp"
#include "excaplan/nlp/status.hpp"

#include <Eigen/Core>

#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

namespace excaplan::global {

/// @brief Solver settings the dig planner uses unless told otherwise (tolerances 1e-6; the
///        time limit is a safety net).
inline nlp::Options dig_solver_defaults() {
  nlp::Options o;
  o.max_iterations = 300;
  o.max_time = 2.0;
  o.tolerance = 1e-6;
  o.constraint_tolerance = 1e-6;
  // Adaptive barrier, a smaller and faster-decaying first Hessian perturbation, no iterative
  // refinement: far fewer iterations on both scenarios. No MUMPS scaling: the same iterates,
  // 10-25 % less time (docs/design.md, Solver settings).
  o.ipopt_string_options = {{"mu_strategy", "adaptive"}};
  o.ipopt_integer_options = {{"min_refinement_steps", 0}, {"mumps_scaling", 0}};
  o.ipopt_numeric_options = {{"perturb_dec_fact", 0.05}, {"first_hessian_perturbation", 1e-3}};
  return o;
}

/// @brief Settings of the phase-2 (dig) NLP.
///
/// Cost (eq. 4, normalised): J = w_d · n₂ · Σ_{k=1}^{n₂} ‖L_k − L_{k−1}‖²_W − w_v · V with
/// W = diag(W_diag) in 1/m² and V in m³. With evenly spread steps n₂ Σ‖ΔL‖² equals the squared
/// length of the path in cylinder space, so the plan does not depend on n₂. The defaults make
/// the volume term dominant: filling the bucket is worth more than any cylinder travel the
/// region allows, so once the bucket can be filled the capacity constraint is active and the
/// plan is the shortest filling dig whatever w_v ∈ [1, 100] (see the tests).
struct DigOptions {
  int segments = 20;                            ///< n₂ (the paper: 20 via points)
  double w_d = 0.1;                             ///< weight of the cylinder travel, 1/m²·(W)
  double w_v = 10.0;                            ///< weight of the volume, 1/m³
  Eigen::Vector3d W_diag = Eigen::Vector3d::Ones();  ///< [boom, arm, bucket] travel weights
  double clearance_min = 5.0 * M_PI / 180.0;    ///< α_min, rad (docs/design.md, section III-A)
  /// Largest rake ρ of the bucket bottom (its inclination above the horizontal, heel − tip),
  /// rad; infinity: none (the paper's NLP). Past 90° the heel leads the tip, and the soil's
  /// resistance (the earthmoving equation's factors) grows several times over while it pushes
  /// the bucket away from the cut. The bucket only curls during a dig, so one row bounds the
  /// first waypoint (docs/excavation.md, The pass guard).
  double max_rake = std::numeric_limits<double>::infinity();
  double min_advance = 1e-3;                    ///< x_{k−1} − x_k ≥ this, m ("x decreasing")
  /// Longest tip step |E_k − E_{k−1}|, m (infinity: no such rows, the paper's NLP). The swept
  /// volume and the target rows see the path only at its waypoints; the timed spline between
  /// two waypoints far apart bends away from their chord (16 cm below a grading floor over a
  /// 1.6 m step), so the pass planner bounds the step.
  double max_step = std::numeric_limits<double>::infinity();
  /// The bucket enters from the air: at the first waypoint its heel lies on or above the
  /// surface (false: no such row, the paper's NLP). On ground already cut, a dig that starts at
  /// the foot of a wall can otherwise have its heel inside the wall, a pose no approach reaches;
  /// simulate_excavation plans a pass once more with it when the approach fails.
  bool entry_heel = false;
  bool exact_hessian = true;                    ///< false: Ipopt uses limited-memory BFGS
  /// Heel rows of the NLP per waypoint: the lines of the last heel_lines cut segments (0: all
  /// of them, docs/design.md, section III-A). A positive value relaxes the problem; plan_dig uses
  /// it for screening.
  int heel_lines = 0;
  /// plan_dig first solves with heel_lines = heel_screen (the segments a bucket can be over),
  /// then checks every heel line and re-solves with all of them (from the initial guess) only
  /// if one is violated. The result satisfies the full set either way; 0 disables the
  /// screening (docs/design.md, section III-A and Solver settings).
  int heel_screen = 8;
  nlp::Options solver = dig_solver_defaults();  ///< back-end settings
};

/// @brief Constraint families of the dig NLP, in row order.
enum class DigConstraint : int {
  surface_ends,         ///< z_surf(x_k) − z_k = 0, k ∈ {0, n₂}
  below_surface,        ///< z_surf(x_k) − z_k ≥ 0, k = 1 … n₂−1
  above_target,         ///< z_k − z_target(x_k) ≥ 0, k = 1 … n₂−1
  region,               ///< x_0 ≤ x_max, x_n₂ ≥ x_min (with x decreasing: every x_k inside)
  x_decreasing,         ///< x_k − x_{k−1} ≤ −min_advance, k = 1 … n₂
  theta_nondecreasing,  ///< θ_k − θ_{k−1} ≥ 0, k = 1 … n₂
  theta_max,            ///< θ_n₂ ≤ π (with θ non-decreasing: every θ_k)
  rake_max,             ///< ρ ≤ max_rake at the waypoint of largest rake (no row when max_rake = ∞)
  step_length,          ///< |E_k − E_{k−1}|² ≤ max_step², k = 1 … n₂ (m²; no rows when max_step = ∞)
  clearance,            ///< α_k ≥ α_min (sine product form, m²), k = 0 … n₂−1
  heel,                 ///< H_k on or above the line E_{j−1}E_j (m²), 1 ≤ j ≤ k ≤ n₂
  entry_heel,           ///< H_z,0 − z_surf(H_x,0) ≥ 0 (no row unless DigOptions::entry_heel)
  swept_volume,         ///< V_swept − V ≥ 0
  capacity,             ///< V_cap(θ_n₂) − V ≥ 0
};
inline constexpr int kDigConstraintFamilies = 14;

/// @brief Name of a constraint family, e.g. "clearance".
inline const char* to_string(DigConstraint c) noexcept {
  switch (c) {
    case DigConstraint::surface_ends: return "surface_ends";
    case DigConstraint::below_surface: return "below_surface";
    case DigConstraint::above_target: return "above_target";
    case DigConstraint::region: return "region";
    case DigConstraint::x_decreasing: return "x_decreasing";
    case DigConstraint::theta_nondecreasing: return "theta_nondecreasing";
    case DigConstraint::theta_max: return "theta_max";
    case DigConstraint::rake_max: return "rake_max";
    case DigConstraint::step_length: return "step_length";
    case DigConstraint::clearance: return "clearance";
    case DigConstraint::heel: return "heel";
    case DigConstraint::entry_heel: return "entry_heel";
    case DigConstraint::swept_volume: return "swept_volume";
    case DigConstraint::capacity: return "capacity";
  }
  return "unknown";
}

}  // namespace excaplan::global

namespace excaplan::detail {

/// @brief Raises unless the dig options make sense.
inline void validate_dig_options(const global::DigOptions& o) {
  if (o.segments < 2 || o.segments > 200)
    raise("dig: DigOptions::segments must lie in [2, 200], got " + std::to_string(o.segments));
  if (!std::isfinite(o.w_d) || !(o.w_d > 0.0)) raise("dig: DigOptions::w_d must be positive and finite");
  if (!std::isfinite(o.w_v) || !(o.w_v > 0.0)) raise("dig: DigOptions::w_v must be positive and finite");
  if (!all_finite(o.W_diag) || !(o.W_diag.array() > 0.0).all())
    raise("dig: DigOptions::W_diag must be positive and finite");
  if (!std::isfinite(o.clearance_min) || !(o.clearance_min >= 0.0 && o.clearance_min < 0.5 * M_PI))
    raise("dig: DigOptions::clearance_min must lie in [0, pi/2) rad");
  if (std::isnan(o.max_rake) || !(o.max_rake > 0.0))
    raise("dig: DigOptions::max_rake must be positive (infinity: no bound)");
  if (!std::isfinite(o.min_advance) || !(o.min_advance >= 0.0))
    raise("dig: DigOptions::min_advance must be non-negative and finite");
  if (std::isnan(o.max_step) || !(o.max_step > 0.0))
    raise("dig: DigOptions::max_step must be positive (infinity: unbounded)");
  if (o.heel_lines < 0) raise("dig: DigOptions::heel_lines must not be negative");
  if (o.heel_screen < 0) raise("dig: DigOptions::heel_screen must not be negative");
}

}  // namespace excaplan::detail

namespace excaplan::global {

/// @brief The phase-2 (dig) NLP (section III-A), swing fixed.
///
/// Variables x = [L_0; …; L_n₂; V] (3(n₂+1) + 1), L_k = [L_B, L_A, L_K] within the strokes
/// (bounds), V ≥ 0. Objective eq. (4) as in DigOptions, offset by the constant w_v V_max. Constraints (rows in DigConstraint
/// order; E_k = [x_k, z_k] the tip, θ_k the bucket angle, H_k the heel of waypoint k):
/// - the tip on the surface at k = 0 and k = n₂, below it and above the target in between;
/// - x_0 ≤ x_max and x_n₂ ≥ x_min; x_k ≤ x_{k−1} − min_advance (digging toward the cabin), so
///   every x_k lies in [x_min, x_max];
/// - θ_k ≥ θ_{k−1} and θ_n₂ ≤ π, so every θ_k ≤ π; with a finite DigOptions::max_rake the
///   bottom's rake at most max_rake, as a bound on θ_0 (or θ_n₂, by the sign of dρ/dθ);
/// - with a finite DigOptions::max_step, |E_k − E_{k−1}|² ≤ max_step², k = 1 … n₂;
/// - clearance, k = 0 … n₂−1: with the backward path direction b_k = −(E_{k+1} − E_k) and the
///   bottom line u_k = H_k − E_k (|u_k| = ℓ fixed by the bucket), the signed clearance angle is
///   α_k = atan2(cross(b_k, u_k), b_k · u_k), positive when H_k lies on the uncut (upper)
///   side. Since cross(b_k, u_k) = cross(u_k, E_{k+1} − E_k) = |b_k| ℓ sin α_k, the row is
///   the smooth product form (m²)
///   cross(H_k − E_k, E_{k+1} − E_k) − ℓ sin α_min |E_{k+1} − E_k| = |b_k| ℓ (sin α_k − sin α_min) ≥ 0,
///   i.e. α_k ∈ [α_min, π − α_min] (α near π, the heel leading the tip, is excluded too);
/// - heel, 1 ≤ j ≤ k ≤ n₂: cross(H_k − E_{j−1}, E_j − E_{j−1}) ≥ 0 (m²): the heel on or
///   above the line of every segment already cut (docs/design.md, section III-A; the current
///   segment alone lets the heel sink into the soil behind a curved cut). As lines, not segments,
///   these rows also keep the cut convex under the bucket. Both families are line_clearance();
/// - with DigOptions::entry_heel, H_z,0 ≥ z_surf(H_x,0): the bucket enters from the air;
/// - V ≤ V_swept = w · (∫_{x_n₂}^{x_0} z_surf dx − Σ ½(z_k + z_{k−1})(x_{k−1} − x_k)) and
///   V ≤ V_cap(θ_n₂): the epigraph of V = min(V_swept, V_cap) (docs/design.md, eq. (4)).
///
/// Derivatives are exact: every row is a smooth function of the per-waypoint features of
/// DigWaypoint (analytic first and second derivatives through the linkage), composed by the
/// chain rule. The Jacobian is sparse (each row touches at most three waypoints, the swept
/// volume all of them); the Hessian of the Lagrangian is the dense lower triangle over the
/// L variables (the heel rows couple every pair of waypoints), V enters linearly.
class DigProblem final : public nlp::Problem {
 public:
  static constexpr int kF = DigWaypoint::kFeatures;

  /// @throws excaplan::invalid_argument for bad options, a bad terrain (Terrain::check) or a
  ///         swing angle outside its limits. The model must outlive the problem.
  DigProblem(const Model& model, const Terrain& terrain, double swing, const DigOptions& options);

  /// @brief n₂, the number of segments.
  int segments() const noexcept { return n_; }
  /// @brief n₂ + 1.
  int num_waypoints() const noexcept { return N_; }
  /// @brief Index of V in x.
  int volume_index() const noexcept { return 3 * N_; }
  /// @brief First row of a constraint family.
  int row_offset(DigConstraint c) const noexcept { return family_offset_[size_t(c)]; }
  /// @brief Number of rows of a constraint family.
  int row_count(DigConstraint c) const noexcept {
    return family_offset_[size_t(c) + 1] - family_offset_[size_t(c)];
  }
  const Model& model() const noexcept { return model_; }
  const Terrain& terrain() const noexcept { return terrain_; }
  const DigOptions& options() const noexcept { return options_; }
  double swing() const noexcept { return swing_; }
  /// @brief ℓ = |H − T|, the length of the bucket's bottom line (constant).
  double bottom_length() const noexcept { return bottom_length_; }

  /// @brief Sets the starting point (size num_variables()).
  void set_initial_guess(const Eigen::VectorXd& x0) {
    if (x0.size() != num_variables()) excaplan::detail::raise("dig: initial guess has the wrong size");
    x0_ = x0;
  }

  /// @brief Waypoint k of x as [L_B, L_A, L_K].
  static Eigen::Vector3d lengths(const Eigen::Ref<const Eigen::VectorXd>& x, int k) {
    return x.segment<3>(3 * k);
  }

  /// @brief The features of every waypoint at x (false if one cannot be evaluated).
  bool waypoints(const Eigen::Ref<const Eigen::VectorXd>& x, std::vector<DigWaypoint>& out);

  /// @brief V_swept at x, m³ (docs/design.md, eq. (6)).
  double swept_volume(const Eigen::Ref<const Eigen::VectorXd>& x);
  /// @brief V_cap(θ_n₂) at x, m³.
  double capacity(const Eigen::Ref<const Eigen::VectorXd>& x);
  /// @brief n₂ Σ ‖L_k − L_{k−1}‖²_W (the travel term of eq. (4) without w_d), m².
  double travel(const Eigen::Ref<const Eigen::VectorXd>& x) const;

  /// @brief Largest violation of each constraint family at x (bounds excluded); +inf if x
  ///        cannot be evaluated.
  std::array<double, kDigConstraintFamilies> family_violations(const Eigen::Ref<const Eigen::VectorXd>& x);

  // ---- nlp::Problem -------------------------------------------------------------------------

  int num_variables() const override { return 3 * N_ + 1; }
  int num_constraints() const override { return int(rows_.size()); }

  void bounds(Eigen::Ref<Eigen::VectorXd> x_lower, Eigen::Ref<Eigen::VectorXd> x_upper,
              Eigen::Ref<Eigen::VectorXd> g_lower, Eigen::Ref<Eigen::VectorXd> g_upper) const override;

  void initial_guess(Eigen::Ref<Eigen::VectorXd> x0) const override { x0 = x0_; }

  /// f = eq. (4) + w_v V_max: the constant offset puts f near the travel term at a filling
  /// plan, so that relative tolerances (NLopt's ftol_rel) act on what is being optimised
  /// rather than on the −w_v V_max that dominates eq. (4). See cost().
  bool objective(const Eigen::Ref<const Eigen::VectorXd>& x, double& f) override;

  /// @brief Eq. (4): w_d n₂ Σ ‖ΔL‖²_W − w_v V (objective() minus the constant w_v V_max).
  double cost(const Eigen::Ref<const Eigen::VectorXd>& x) const;

  bool gradient(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> grad) override;

  bool constraints(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> g) override;

  int jacobian_nonzeros() const override { return jacobian_nonzeros_; }

  void jacobian_structure(Eigen::Ref<Eigen::VectorXi> rows, Eigen::Ref<Eigen::VectorXi> cols) const override;

  bool jacobian_values(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> values) override;

  bool has_hessian() const override { return options_.exact_hessian; }

  /// Lower triangle of the L block (column by column); V has no second derivatives.
  int hessian_nonzeros() const override {
    const int m = 3 * N_;
    return m * (m + 1) / 2;
  }

  void hessian_structure(Eigen::Ref<Eigen::VectorXi> rows, Eigen::Ref<Eigen::VectorXi> cols) const override;

  bool hessian_values(const Eigen::Ref<const Eigen::VectorXd>& x, double objective_factor,
                      const Eigen::Ref<const Eigen::VectorXd>& lambda,
                      Eigen::Ref<Eigen::VectorXd> values) override;

 private:
  struct RowInfo {
    DigConstraint family;
    int k = 0, j = 0;        // waypoint / segment indices as documented per family
    int num_waypoints = 0;   // distinct waypoints in the row (swept: all)
    int waypoint[3] = {0, 0, 0};
    bool uses_volume = false;
    int nonzero_offset = 0;
  };

  // A row as a function of at most six waypoint features.
  struct RowTerms {
    double value = 0.0;
    int slots = 0;
    std::array<int, 6> waypoint{};
    std::array<int, 6> feature{};
    Eigen::Matrix<double, 6, 1> gradient = Eigen::Matrix<double, 6, 1>::Zero();
    Eigen::Matrix<double, 6, 6> hessian = Eigen::Matrix<double, 6, 6>::Zero();
    double volume_coefficient = 0.0;
    void start(int order) {
      slots = 0;
      volume_coefficient = 0.0;
      if (order >= 1) gradient.setZero();
      if (order >= 2) hessian.setZero();
    }
    int add(int k, int f) {
      waypoint[size_t(slots)] = k;
      feature[size_t(slots)] = f;
      return slots++;
    }
  };

  int row_waypoint(int r, int i) const {
    const RowInfo& info = rows_[size_t(r)];
    return info.family == DigConstraint::swept_volume ? i : info.waypoint[i];
  }

  void build_rows();

  // Re-evaluates the waypoints when x changed (back ends call f, g, ∇g, ∇²L at the same x).
  bool update(const Eigen::Ref<const Eigen::VectorXd>& x);

  // Value (order 0), gradient (1) and Hessian (2) of row r in terms of waypoint features.
  void evaluate_row(int r, int order, const Eigen::Ref<const Eigen::VectorXd>& x, RowTerms& t) const;

  // λ ∇²(w A(x, z)) scattered into hy_ and λ ∇(w A) into ybar_.
  void add_swept_hessian(double lambda);

  const Model& model_;
  Terrain terrain_;
  double swing_ = 0.0;
  DigOptions options_;
  int n_ = 0, N_ = 0;
  double bottom_length_ = 1.0;
  double clearance_distance_ = 0.0;  // ℓ sin α_min
  // ρ = ρ_a + s (θ − θ_a) with s = ±1 (the bottom line is fixed in the bucket): max_rake as a
  // bound on θ, a lower one on θ_0 when s < 0, an upper one on θ_n₂ when s > 0.
  double rake_slope_ = -1.0, rake_theta_ = 0.0;
  double travel_scale_ = 1.0;  // w_d n₂
  double volume_max_ = 0.0;    // V_max, the objective's offset
  std::vector<RowInfo> rows_;
  std::array<int, kDigConstraintFamilies + 1> family_offset_{};
  int jacobian_nonzeros_ = 0;
  Eigen::VectorXd x0_;

  std::vector<DigWaypoint> waypoints_;
  Eigen::VectorXd cached_x_;
  bool cache_valid_ = false, cache_ok_ = false;
  Eigen::VectorXd xs_, zs_, gx_, gz_;
  Eigen::MatrixXd hy_;  // ∇²_Y of Σ λ_i g_i, features of all waypoints
  Eigen::VectorXd ybar_;
  Eigen::MatrixXd hl_;  // ∇²_L of the Lagrangian (lower blocks)
};

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/dig_problem.hxx"
#endif
