#pragma once
/// @file al_ddp.hpp
/// @brief Constrained augmented-Lagrangian DDP (AL-iLQR), generic over the problem's sizes:
///        the solver of the local planner (docs/design.md, AL-DDP solver).
///
/// Problem: minimise  sum_k l_k(x_k, u_k) + l_N(x_N)
///          subject to x_{k+1} = f_k(x_k, u_k), x_0 given,
///                     c_k(x_k, u_k) <= 0 (k = 0..N-1),  c_N(x_N) <= 0.
///
/// Method: a multiplier and a penalty per inequality in Powell-Hestenes-Rockafellar form, an
/// iLQR (Gauss-Newton) inner loop on that merit, Newton steps on the KKT system of the active
/// set near the end (the active-set polish), and the best iterate returned unless it
/// converged; the details are in docs/design.md, AL-DDP solver.
///
/// The Problem concept (all members const noexcept; Eigen fixed-size types as in DdpTypes):
/// @code
/// struct MyProblem : excaplan::solver::DdpTypes<8, 4, 17, 6> {
///   static constexpr int nx = 8, nu = 4, nc = 17, nct = 6, nfamilies = 5;
///   static constexpr bool linear_time_invariant = true;  // optional: A, B evaluated once
///   void dynamics(int k, const Vx& x, const Vu& u, Vx& x_next) const noexcept;
///   void dynamics_jacobians(int k, const Vx& x, const Vu& u, Mxx& A, Mxu& B) const noexcept;
///   double stage_cost(int k, const Vx& x, const Vu& u) const noexcept;
///   void stage_cost_derivatives(int k, const Vx& x, const Vu& u, Vx& lx, Vu& lu, Mxx& lxx,
///                               Muu& luu, Mux& lux) const noexcept;
///   double terminal_cost(const Vx& x) const noexcept;
///   void terminal_cost_derivatives(const Vx& x, Vx& lx, Mxx& lxx) const noexcept;
///   void stage_constraints(int k, const Vx& x, const Vu& u, Vc& c) const noexcept;
///   void stage_constraint_jacobians(int k, const Vx& x, const Vu& u, Vc& c, Mcx& cx,
///                                   Mcu& cu) const noexcept;
///   void terminal_constraints(const Vx& x, Vct& c) const noexcept;
///   void terminal_constraint_jacobian(const Vx& x, Vct& c, Mctx& cx) const noexcept;
///   int stage_family(int i) const noexcept;     // 0..nfamilies-1, i in 0..nc-1
///   int terminal_family(int i) const noexcept;  // 0..nfamilies-1, i in 0..nct-1
/// };
/// @endcode
/// With nc == 0 (nct == 0) the stage (terminal) constraint members and families may be omitted.
///
/// Optional curvature of the constraints (recommended when constraints are curved and the input
/// weight is small, e.g. a power u'qd or a smoothed flow): Gauss-Newton ignores sum_i w_i
/// d^2 c_i, and the steps then overshoot. When present, these members add it to the model:
/// @code
///   // hxx = sum_i w_i d2c_i/dx2, huu = sum_i w_i d2c_i/du2, hux = sum_i w_i d2c_i/(du dx);
///   // w_i >= 0 (zero for inactive constraints). A positive semidefinite majorant (for instance
///   // the Gershgorin bound of a bilinear term) is better than an indefinite exact Hessian.
///   void stage_constraint_hessian(int k, const Vx& x, const Vu& u, const Vc& w, Mxx& hxx,
///                                 Muu& huu, Mux& hux) const noexcept;
///   void terminal_constraint_hessian(const Vx& x, const Vct& w, Mxx& hxx) const noexcept;
/// @endcode
/// Optional products of the Riccati recursion, for dynamics whose A and B are structured (the
/// double integrator's blocks are multiples of I): the solver forms them densely otherwise.
/// @code
///   // qx += A'vx, qu += B'vx
///   void add_value_gradient(int k, const Vx& vx, Vx& qx, Vu& qu) const noexcept;
///   // qxx += A'vxx A, qux += B'vxx A, quu += B'vxx B, for a symmetric vxx
///   void add_value_hessian(int k, const Mxx& vxx, Mxx& qxx, Mux& qux, Muu& quu) const noexcept;
/// @endcode
/// Conventions the problem must follow:
/// - feasible means c <= 0; scale every constraint to order one: tolerances are absolute on c
///   and all constraints share the initial penalty.
/// - lxx and luu must make the stage cost convex enough that Q_uu is positive definite most of
///   the time (regularisation handles the rest); lux is d^2 l / (du dx), nu x nx.
/// - the cost and constraint derivative functions are only called at points where the value
///   functions were called before (the solver evaluates values in the rollout, derivatives in
///   the backward pass); the `c` output of the Jacobian functions is not used by the solver.

#include "excaplan/common.hpp"
#include "excaplan/solver/al_ddp_options.hpp"
#include "excaplan/solver/solve_status.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <limits>
#include <type_traits>
#include <utility>
#include <vector>

namespace excaplan::solver {

/// @brief The fixed-size Eigen types of a problem with the given sizes. A problem class may
///        derive from it to get the aliases it needs for its member signatures.
template <int Nx, int Nu, int Nc, int Nct>
struct DdpTypes {
  using Vx = Eigen::Matrix<double, Nx, 1>;
  using Vu = Eigen::Matrix<double, Nu, 1>;
  using Vc = Eigen::Matrix<double, Nc, 1>;
  using Vct = Eigen::Matrix<double, Nct, 1>;
  using Mxx = Eigen::Matrix<double, Nx, Nx>;
  using Mxu = Eigen::Matrix<double, Nx, Nu>;
  using Mux = Eigen::Matrix<double, Nu, Nx>;
  using Muu = Eigen::Matrix<double, Nu, Nu>;
  using Mcx = Eigen::Matrix<double, Nc, Nx>;
  using Mcu = Eigen::Matrix<double, Nc, Nu>;
  using Mctx = Eigen::Matrix<double, Nct, Nx>;
};

namespace detail {

/// @brief True when Problem declares `static constexpr bool linear_time_invariant = true`.
template <class P, class = void>
struct is_linear_time_invariant : std::false_type {};
template <class P>
struct is_linear_time_invariant<P, std::void_t<decltype(P::linear_time_invariant)>>
    : std::bool_constant<static_cast<bool>(P::linear_time_invariant)> {};

/// @brief True when Problem offers the optional stage_constraint_hessian member.
template <class P, class = void>
struct has_stage_constraint_hessian : std::false_type {};
template <class P>
struct has_stage_constraint_hessian<
    P, std::void_t<decltype(std::declval<const P&>().stage_constraint_hessian(
           0, std::declval<const Eigen::Matrix<double, P::nx, 1>&>(),
           std::declval<const Eigen::Matrix<double, P::nu, 1>&>(),
           std::declval<const Eigen::Matrix<double, P::nc, 1>&>(),
           std::declval<Eigen::Matrix<double, P::nx, P::nx>&>(),
           std::declval<Eigen::Matrix<double, P::nu, P::nu>&>(),
           std::declval<Eigen::Matrix<double, P::nu, P::nx>&>()))>> : std::true_type {};

/// @brief True when Problem offers the optional terminal_constraint_hessian member.
template <class P, class = void>
struct has_terminal_constraint_hessian : std::false_type {};
template <class P>
struct has_terminal_constraint_hessian<
    P, std::void_t<decltype(std::declval<const P&>().terminal_constraint_hessian(
           std::declval<const Eigen::Matrix<double, P::nx, 1>&>(),
           std::declval<const Eigen::Matrix<double, P::nct, 1>&>(),
           std::declval<Eigen::Matrix<double, P::nx, P::nx>&>()))>> : std::true_type {};

/// @brief True when Problem offers both optional Riccati products (add_value_gradient and
///        add_value_hessian).
template <class P, class = void>
struct has_value_products : std::false_type {};
template <class P>
struct has_value_products<
    P, std::void_t<decltype(std::declval<const P&>().add_value_gradient(
                       0, std::declval<const Eigen::Matrix<double, P::nx, 1>&>(),
                       std::declval<Eigen::Matrix<double, P::nx, 1>&>(), std::declval<Eigen::Matrix<double, P::nu, 1>&>())),
                   decltype(std::declval<const P&>().add_value_hessian(
                       0, std::declval<const Eigen::Matrix<double, P::nx, P::nx>&>(),
                       std::declval<Eigen::Matrix<double, P::nx, P::nx>&>(),
                       std::declval<Eigen::Matrix<double, P::nu, P::nx>&>(),
                       std::declval<Eigen::Matrix<double, P::nu, P::nu>&>()))>> : std::true_type {};

/// @brief std::vector with Eigen's aligned allocator, for fixed-size vectorisable types.
template <class T>
using aligned_vector = std::vector<T, Eigen::aligned_allocator<T>>;

}  // namespace detail

/// @brief Augmented-Lagrangian iLQR for `Problem` (see the file comment for the concept).
///
/// The solver keeps a pointer to the problem, which must outlive it; the problem may change
/// its data (references, disturbance estimates) between solves. All storage is allocated by the
/// constructor; solve(), shift(), reset() and the accessors never allocate and never throw.
template <class Problem>
class AlDdp {
 public:
  static constexpr int nx = Problem::nx;
  static constexpr int nu = Problem::nu;
  static constexpr int nc = Problem::nc;
  static constexpr int nct = Problem::nct;
  static constexpr int nfamilies = Problem::nfamilies;
  static constexpr bool lti = detail::is_linear_time_invariant<Problem>::value;
  static constexpr bool stage_hessian = nc > 0 && detail::has_stage_constraint_hessian<Problem>::value;
  static constexpr bool terminal_hessian =
      nct > 0 && detail::has_terminal_constraint_hessian<Problem>::value;
  static constexpr bool value_products = detail::has_value_products<Problem>::value;

  static_assert(nx > 0 && nu > 0, "AlDdp: nx and nu must be positive");
  static_assert(nc >= 0 && nct >= 0, "AlDdp: nc and nct must be >= 0");
  static_assert(nfamilies >= 0 && (nc + nct == 0 || nfamilies > 0),
                "AlDdp: constraints need at least one family");

  using Types = DdpTypes<nx, nu, nc, nct>;
  using Vx = typename Types::Vx;
  using Vu = typename Types::Vu;
  using Vc = typename Types::Vc;
  using Vct = typename Types::Vct;
  using Mxx = typename Types::Mxx;
  using Mxu = typename Types::Mxu;
  using Mux = typename Types::Mux;
  using Muu = typename Types::Muu;
  using Mcx = typename Types::Mcx;
  using Mcu = typename Types::Mcu;
  using Mctx = typename Types::Mctx;
  using Options = AlDdpOptions;
  using Result = SolveInfo<nfamilies>;
  /// @brief Called after every line search; must not throw. `user` is the pointer given to
  ///        set_callback().
  using Callback = void (*)(const IterationRecord& record, void* user) noexcept;

  template <class T>
  using Trajectory = detail::aligned_vector<T>;

  /// @brief Allocates every buffer for horizon N. Throws excaplan::invalid_argument when
  ///        horizon < 1, an option is out of range or a constraint family is out of range.
  AlDdp(const Problem& problem, int horizon, const Options& options = Options{})
      : problem_(&problem), n_(horizon), options_(options) {
    if (horizon < 1) excaplan::detail::raise("AlDdp: horizon must be >= 1");
    detail::validate(options_);
    const auto n = static_cast<std::size_t>(horizon);
    xs_.assign(n + 1, Vx::Zero());
    xs_trial_ = xs_;
    xs_best_ = xs_;
    us_.assign(n, Vu::Zero());
    us_trial_ = us_;
    us_best_ = us_;
    d_ = us_;
    K_.assign(n, Mux::Zero());
    cs_.assign(n, Vc::Zero());
    cs_trial_ = cs_;
    cs_best_ = cs_;
    lambda_ = cs_;
    prev_violation_ = cs_;
    slope_ = cs_;
    curvature_ = cs_;
    predicted_ = cs_;
    polish_active_ = cs_;
    polish_y_ = cs_;
    polish_r_ = cs_;
    polish_K_ = K_;
    polish_d_ = d_;
    polish_quu_inv_.assign(n, Muu::Zero());
    polish_activeN_.setZero();
    polish_yN_.setZero();
    polish_rN_.setZero();
    mu_.assign(n, Vc::Constant(options_.initial_penalty));
    stages_.assign(n, StageDerivatives{});
    if constexpr (!lti) {
      As_.assign(n, Mxx::Zero());
      Bs_.assign(n, Mxu::Zero());
    }
    cN_.setZero();
    cN_trial_.setZero();
    cN_best_.setZero();
    lambdaN_.setZero();
    prev_violationN_.setZero();
    slopeN_.setZero();
    curvatureN_.setZero();
    predictedN_.setZero();
    muN_.setConstant(options_.initial_penalty);
    lxN_.setZero();
    lxxN_.setZero();
    cNx_.setZero();
    fixed0_.fill(false);
    if constexpr (nc > 0) {
      for (int i = 0; i < nc; ++i) {
        stage_family_[static_cast<std::size_t>(i)] = problem.stage_family(i);
        if (stage_family_[static_cast<std::size_t>(i)] < 0 ||
            stage_family_[static_cast<std::size_t>(i)] >= nfamilies)
          excaplan::detail::raise("AlDdp: stage_family(" + std::to_string(i) + ") out of range");
      }
    }
    if constexpr (nct > 0) {
      for (int i = 0; i < nct; ++i) {
        terminal_family_[static_cast<std::size_t>(i)] = problem.terminal_family(i);
        if (terminal_family_[static_cast<std::size_t>(i)] < 0 ||
            terminal_family_[static_cast<std::size_t>(i)] >= nfamilies)
          excaplan::detail::raise("AlDdp: terminal_family(" + std::to_string(i) + ") out of range");
      }
    }
    A_.setZero();
    B_.setZero();
    x0_.setZero();
  }

  // ---- configuration ---------------------------------------------------------------------------

  /// @brief Replaces the settings (validated; throws excaplan::invalid_argument). Penalties
  ///        already stored are kept; reset() applies a new initial_penalty.
  void set_options(const Options& options) {
    detail::validate(options);
    options_ = options;
  }
  /// @brief Current settings.
  const Options& options() const noexcept { return options_; }
  /// @brief Installs (or with nullptr removes) a callback run after every line search.
  void set_callback(Callback callback, void* user = nullptr) noexcept {
    callback_ = callback;
    callback_user_ = user;
  }
  /// @brief The problem being solved.
  const Problem& problem() const noexcept { return *problem_; }
  /// @brief Horizon N (number of inputs; there are N + 1 states).
  int horizon() const noexcept { return n_; }

  // ---- warm start --------------------------------------------------------------------------------

  /// @brief Sets the same input at every stage as the next initial guess (open-loop rollout).
  ///        Returns false and changes nothing when u is not finite.
  bool set_initial_inputs(const Vu& u) noexcept;
  /// @brief Sets the initial input guess from an nu x N matrix (column k = u_k). Throws
  ///        excaplan::invalid_argument on a size mismatch; returns false and changes nothing
  ///        when U is not finite.
  template <class Derived>
  bool set_initial_inputs(const Eigen::MatrixBase<Derived>& U) {
    if (U.rows() != nu || U.cols() != n_) excaplan::detail::raise("AlDdp::set_initial_inputs: U must be nu x N");
    if (!excaplan::detail::all_finite(U)) return false;
    for (int k = 0; k < n_; ++k) us_[static_cast<std::size_t>(k)] = U.col(k);
    gains_valid_ = false;
    return true;
  }
  /// @brief Moves states, inputs, gains, multipliers and penalties one stage forward, repeating
  ///        the last stage: the warm start of the next MPC step. The next solve() starts with a
  ///        closed-loop rollout u_k = u_k + K_k (x_k - x_k^prev) from its new x0 (and relaxes
  ///        the penalties, see AlDdpOptions::penalty_decay).
  void shift() noexcept;
  /// @brief Forgets everything learned: zero inputs, states, gains and multipliers, initial
  ///        penalties, stored Jacobians.
  void reset() noexcept;
  /// @brief Sets every penalty back to initial_penalty, keeping the multipliers: after a solve
  ///        that stopped early, penalties pushed up by its transient must not stiffen the next.
  void reset_penalties() noexcept;
  void reset_multipliers() noexcept;
  /// @brief Forgets the constraint Jacobians kept by the inexact-Jacobian mode
  ///        (AlDdpOptions::jacobian_reuse_tolerance): the next backward pass evaluates all.
  void invalidate_jacobians() noexcept {
    for (auto& stage : stages_) stage.jac_valid = false;
  }

  // ---- solve -------------------------------------------------------------------------------------

  /// @brief Solves from initial state x0, warm-started from the stored trajectory, multipliers
  ///        and penalties. Never allocates, never throws. Afterwards the stored trajectory is the
  ///        best iterate found (never NaN) and the returned report describes it. When x0 or the
  ///        stored inputs are not finite, returns invalid_input and touches nothing.
  Result solve(const Vx& x0) noexcept;

  // ---- results -----------------------------------------------------------------------------------

  /// @brief Report of the last solve() (default-constructed before the first).
  const Result& info() const noexcept { return info_; }
  /// @brief States x_0..x_N of the stored (best) trajectory.
  const Trajectory<Vx>& states() const noexcept { return xs_; }
  /// @brief Inputs u_0..u_{N-1} of the stored (best) trajectory.
  const Trajectory<Vu>& inputs() const noexcept { return us_; }
  /// @brief x_k, k in 0..N.
  const Vx& state(int k) const noexcept { return xs_[static_cast<std::size_t>(k)]; }
  /// @brief u_k, k in 0..N-1.
  const Vu& input(int k) const noexcept { return us_[static_cast<std::size_t>(k)]; }
  /// @brief Feedback gains K_k (nu x nx) of the last backward pass: near the solution,
  ///        u = u_k + K_k (x - x_k) is the locally optimal policy.
  const Trajectory<Mux>& feedback_gains() const noexcept { return K_; }
  /// @brief K_k, k in 0..N-1.
  const Mux& feedback_gain(int k) const noexcept { return K_[static_cast<std::size_t>(k)]; }
  /// @brief Feed-forward steps d_k of the last backward pass (about zero once converged; the
  ///        open-loop part of the policy is inputs()).
  const Trajectory<Vu>& feedforwards() const noexcept { return d_; }
  /// @brief d_k, k in 0..N-1.
  const Vu& feedforward(int k) const noexcept { return d_[static_cast<std::size_t>(k)]; }
  /// @brief Multipliers lambda_k >= 0 of the stage constraints.
  const Trajectory<Vc>& stage_multipliers() const noexcept { return lambda_; }
  /// @brief Multipliers of the terminal constraints.
  const Vct& terminal_multipliers() const noexcept { return lambdaN_; }
  /// @brief Penalties mu_k of the stage constraints.
  const Trajectory<Vc>& stage_penalties() const noexcept { return mu_; }
  /// @brief Penalties of the terminal constraints.
  const Vct& terminal_penalties() const noexcept { return muN_; }
  /// @brief Stage constraint values c_k of the stored trajectory.
  const Trajectory<Vc>& stage_constraint_values() const noexcept { return cs_; }
  /// @brief Terminal constraint values of the stored trajectory.
  const Vct& terminal_constraint_values() const noexcept { return cN_; }
  /// @brief Constraint Jacobians evaluated, and reused (inexact-Jacobian mode), by backward
  ///        passes since construction (one per stage and pass).
  long jacobian_evaluations() const noexcept { return jacobian_evaluations_; }
  long jacobian_reuses() const noexcept { return jacobian_reuses_; }

 private:
  using Clock = std::chrono::steady_clock;

  /// What the backward pass evaluates at stage k, kept for the line-search model and the
  /// inexact-Jacobian mode (ALTRO's knot-point data, for the derivatives). The policy,
  /// multipliers and penalties stay in trajectories of their own, which the rollouts stream
  /// through (docs/design.md, AL-DDP solver).
  struct StageDerivatives {
    Vx lx = Vx::Zero();  // cost gradient and Hessian
    Vu lu = Vu::Zero();
    Mxx lxx = Mxx::Zero();
    Muu luu = Muu::Zero();
    Mux lux = Mux::Zero();
    Mcx jac_x = Mcx::Zero();  // constraint Jacobians
    Mcu jac_u = Mcu::Zero();
    Vx jac_at_x = Vx::Zero();  // where they were evaluated (inexact-Jacobian mode)
    Vu jac_at_u = Vu::Zero();
    bool jac_valid = false;
  };

  /// Bookkeeping of the multiplier updates of one solve.
  struct Outer {
    int count = 0;  // multiplier updates
    int inner = 0;  // backward passes since the last one
    int stall = 0;  // consecutive updates without progress at penalty_max
    double last_violation = std::numeric_limits<double>::infinity();
  };

  /// Outcome of one line search.
  struct LineSearch {
    bool accepted = false;
    bool out_of_time = false;
    bool newton = false;  // full step, no constraint changed activity along it
    double step = 0.0;
  };

  static double seconds_since(Clock::time_point t) noexcept {
    return std::chrono::duration<double>(Clock::now() - t).count();
  }
  bool time_up() const noexcept { return has_deadline_ && Clock::now() >= deadline_; }

  bool inputs_finite() const noexcept;

  /// Weight of the violation in the merit that picks the best iterate (detail::better_iterate).
  double violation_weight() const noexcept;

  /// Penalties of inactive constraints (lambda = 0) relax toward initial_penalty: a penalty
  /// raised during a transient is only a wall for the steps once its constraint let go, and
  /// the constraints that are active keep theirs (their multipliers converge faster with it).
  void relax_penalties() noexcept;

  /// Multipliers of constraints that the start of a solve satisfies by more than
  /// AlDdpOptions::stale_multiplier_margin become zero; true when any did.
  bool prune_stale_multipliers() noexcept;

  /// Sum of PHR terms of the given constraint values with the current multipliers.
  double penalty_terms(const Trajectory<Vc>& cs, const Vct& cN) const noexcept;

  /// Forward pass into the trial buffers: u_k = u_k + alpha d_k + K_k (x_k^new - x_k) when
  /// `feedback`, else u_k = u_k. Evaluates cost, merit and violation; false if non-finite.
  bool rollout(double alpha, bool feedback) noexcept;

  /// The trial trajectory becomes the current one (buffer swaps, no copies).
  void accept_trial() noexcept;

  void store_best() noexcept;

  void restore_best() noexcept;

  /// Marks the stage-0 constraints that no input can change (zero Jacobian in u_0 at x0): they
  /// are reported but kept out of the multiplier updates, the convergence test and the choice
  /// of the best iterate, so that a violation fixed by x0 does not stall the rest.
  void find_fixed_constraints() noexcept;

  /// Constraint Jacobians of stage k at the current point into stages_[k].jac_x, stages_[k].jac_u (evaluated,
  /// or kept from a nearby point in the inexact-Jacobian mode); then the optional curvature
  /// with weights w at the point the Jacobian belongs to.
  void stage_jacobians(int k, const Vx& x, const Vu& u) noexcept;

  /// The problem's constraint curvature with weights w_ at stage k into hxx_, huu_, hux_,
  /// taken where stage k's Jacobian was (stage_hessian problems only).
  void stage_curvature(int k) noexcept;

  /// The products of stage k's Riccati step: qx += A'vx, qu += B'vx, and qxx += A'Vxx_ A,
  /// qux += B'Vxx_ A, quu += B'Vxx_ B (the problem's own when it has them, else dense).
  void add_value_gradient(int k, const Vx& vx, Vx& qx, Vu& qu) noexcept;
  void add_value_hessian(int k, Mxx& qxx, Mux& qux, Muu& quu) noexcept;

  /// Gauss-Newton backward pass on the merit around the current trajectory. Fills K_, d_, the
  /// predicted decrease terms, and keeps the gradients of the cost and the constraint Jacobians
  /// for the line search. False when Q_uu cannot be made positive definite within
  /// regularization_max or the derivatives are not finite.
  ///
  /// With `check`, a second gradient runs through the same recursion: that of the Lagrangian
  /// with the current multipliers, grad J + sum lambda grad c. Right after a multiplier update
  /// at this point it is the merit's gradient before the update, so its predicted decrease
  /// (check_decrease_) tells whether the point was stationary before the update, without a
  /// backward pass spent on asking.
  bool backward_pass(bool check) noexcept;

  /// Slope m'(a) and curvature m''(a) of the line-search model of the merit (see line_search).
  void model_slope(double a, double& slope, double& curvature) const noexcept;

  /// Fits the line-search model to the full step in the trial buffers: per term (cost, each
  /// constraint) the quadratic in the step length with the current value and slope at 0 and
  /// the trial value at 1. Returns the merit's slope at 0 (exact for LTI dynamics).
  double fit_model() noexcept;

  /// Whether the step in the trial buffers moved a constraint across its kink (active to
  /// inactive or back): a full step that did not solved the inner problem of a QP exactly.
  bool activity_changed() const noexcept;

  /// After a step cut short by the model: marks the constraints that the full step would have
  /// made active although the backward pass left them out, for the next backward pass.
  void predict_activity() noexcept;
  void clear_predictions() noexcept {
    for (auto& p : predicted_) p.setZero();
    predictedN_.setZero();
  }

  /// Minimiser of the model in (lo, hi), from its slopes f_lo < 0 and f_hi > 0 there:
  /// safeguarded Newton on the piecewise-smooth, mostly increasing slope (finite for
  /// piecewise-linear ones).
  double model_minimiser(double lo, double f_lo, double hi, double f_hi) const noexcept;

  /// Step along the last backward pass: the full step, or the minimiser of the merit model
  /// (exact_line_search, LTI) in (0, max_step], checked by Armijo; Armijo backtracking
  /// otherwise and as fallback.
  LineSearch line_search() noexcept;

  /// lambda <- lambda + mu c (with penalty growth when `penalties`), infeasibility watch, and the
  /// merit and residual of the current point under the new multipliers. True when the problem
  /// is declared infeasible.
  bool outer_update(bool penalties, Outer& outer) noexcept;

  /// Violation of the stage-0 constraints fixed by x0.
  double fixed_violation() const noexcept;

  /// Maximum PHR residual and violation over the constraints the inputs can change, and the
  /// violation of the stage-0 constraints fixed by x0.
  void measure(double& residual, double& violation, double& fixed) const noexcept;

  /// lambda <- clamp(lambda + mu c, 0, multiplier_max); with `penalties`, raise mu of the
  /// violated constraints whose violation did not fall below violation_decrease times their
  /// violation at the previous penalty update. Returns whether every violated constraint now
  /// sits at penalty_max (with `penalties` only).
  bool update_multipliers(bool penalties) noexcept;

  void fill_violations(Result& info) const noexcept;

  void notify(int iteration, int outer, bool accepted, double step, double expected) noexcept;

  /// Active-set polish (AlDdpOptions::polish) from the current point, whose derivatives the
  /// last backward pass evaluated: the Newton step of the KKT system of the constraints the
  /// merit has active, with its multipliers. Taken (and the multipliers replaced) when the
  /// rollout along it does not raise the violation; true then.
  bool polish() noexcept;
  /// Riccati factorisation of the polish's regularised KKT system on the current active set
  /// (gains and Q_uu^-1 per stage). False when a Q_uu is not positive definite.
  bool polish_factor() noexcept;
  /// Linear sweep on that factorisation: feed-forwards from the multipliers polish_y_, the
  /// linear rollout of the step, and the linearised constraint values along it (polish_r_).
  /// Returns the largest linearised |c| over the active rows.
  double polish_sweep() noexcept;
  /// Proximal refinement of the multipliers on the current factorisation, y <- y + rho r,
  /// until the active rows are met to well within the tolerance. Returns the last residual.
  double polish_refine() noexcept;

  // ---- model and settings
  const Problem* problem_;
  int n_;
  Options options_;
  Callback callback_ = nullptr;
  void* callback_user_ = nullptr;
  std::array<int, static_cast<std::size_t>(nc)> stage_family_{};
  std::array<int, static_cast<std::size_t>(nct)> terminal_family_{};

  // ---- trajectories: current, trial (line search), best
  Trajectory<Vx> xs_, xs_trial_, xs_best_;
  Trajectory<Vu> us_, us_trial_, us_best_;
  Trajectory<Vc> cs_, cs_trial_, cs_best_;
  Vct cN_, cN_trial_, cN_best_;
  Trajectory<Mux> K_;
  Trajectory<Vu> d_;
  bool gains_valid_ = false;
  bool current_is_best_ = false;

  // ---- augmented Lagrangian
  Trajectory<Vc> lambda_, mu_, prev_violation_;
  Vct lambdaN_, muN_, prev_violationN_;
  std::array<bool, static_cast<std::size_t>(nc)> fixed0_{};

  // ---- derivatives of the last backward pass (line-search model, inexact-Jacobian mode)
  Trajectory<StageDerivatives> stages_;
  Trajectory<Mxx> As_;  // As_, Bs_: dynamics Jacobians of problems that are not LTI
  Trajectory<Mxu> Bs_;
  Vx lxN_;
  Mxx lxxN_;
  bool derivatives_current_ = false;  // stages_ belong to the current trajectory
  // Set by a multiplier update, cleared by a step: the next backward pass checks stationarity
  // with the gradient before the update, and residual_check_ is the residual before it.
  bool just_updated_ = false;
  double residual_check_ = 0.0, check_decrease_ = 0.0, check_feedforward_ = 0.0;
  Mctx cNx_;
  long jacobian_evaluations_ = 0, jacobian_reuses_ = 0;

  // ---- line-search model: constraint slope and curvature along the step, same for the cost
  Trajectory<Vc> slope_, curvature_;
  Vct slopeN_, curvatureN_;
  Trajectory<Vc> predicted_;  // 1 where the last cut step ran into an unmodelled constraint
  Vct predictedN_;
  double cost_slope_ = 0.0, cost_curvature_ = 0.0;

  // ---- active-set polish: active rows (1/0), multipliers, linearised constraint values along
  // the step; the Riccati gains, Q_uu^-1 and feed-forwards of its KKT system
  Trajectory<Vc> polish_active_, polish_y_, polish_r_;
  Vct polish_activeN_, polish_yN_, polish_rN_;
  Trajectory<Mux> polish_K_;
  Trajectory<Vu> polish_d_;
  Trajectory<Muu> polish_quu_inv_;
  int polish_steps_ = 0, polish_attempts_ = 0, rollouts_ = 0;

  // ---- iterate values
  Vx x0_;
  double cost_ = 0.0, merit_ = 0.0, violation_ = 0.0;
  double trial_cost_ = 0.0, trial_merit_ = 0.0, trial_violation_ = 0.0, trial_residual_ = 0.0;
  double residual_ = 0.0;  // max PHR residual |max(c, -lambda/mu)| of the current iterate
  double best_cost_ = 0.0, best_violation_ = 0.0, initial_cost_ = 0.0;
  double reg_ = 0.0, dv1_ = 0.0, dv2_ = 0.0, max_feedforward_ = 0.0;
  double bp_regularization_ = 0.0;  // largest regularisation the last backward pass used
  bool has_deadline_ = false;
  Clock::time_point deadline_{};
  Result info_{};

  // ---- backward-pass workspace (members keep the stack small and alignment guaranteed)
  Mxx A_, VA_, Qxx_, Vxx_, sym_;
  Mxu B_, VB_;
  Mux Qux_;
  Muu Quu_, Quu_reg_, Quu_inv_;
  Vx Vx_, Qx_, gx_, dx_, Vx_check_, Qx_check_;
  Vu Qu_, gu_, du_, Qu_check_;
  Vc c_scratch_, w_;
  Vct wN_;
  Mxx hxx_;
  Muu huu_;
  Mux hux_;
  Mcx cx_;
  Mcu cu_;
  Vct cN_scratch_;
};

}  // namespace excaplan::solver

#include "excaplan/solver/al_ddp.hxx"
