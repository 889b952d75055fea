#pragma once
/// @file al_ddp.hxx
/// @brief Definitions of AlDdp (al_ddp.hpp). Templates: always included by al_ddp.hpp; in the
///        compiled mode `extern template` keeps the MPC's instantiation in excaplan::compiled.

#include "excaplan/solver/al_ddp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace excaplan::solver {

namespace detail {

/// @brief PHR term of one inequality: mu/2 max(0, c + lambda/mu)^2 - lambda^2/(2 mu).
inline double phr_term(double c, double lambda, double mu) noexcept {
  const double s = std::max(0.0, lambda + mu * c);
  return (s * s - lambda * lambda) / (2.0 * mu);
}

/// @brief Primal-dual stationarity measure of one inequality: |max(c, -lambda/mu)|, the size
///        of the next multiplier change divided by mu. Zero at a KKT point.
inline double phr_residual(double c, double lambda, double mu) noexcept {
  return c >= 0.0 ? c : std::min(-c, lambda / mu);
}

/// @brief Is `candidate` better than `incumbent` in the exact penalty merit
///        J + weight * max(0, v - tol) (v the largest violation; within the tolerance counts
///        as feasible). With weight > ||lambda*||_1 this merit is exact: its minimiser is the
///        constrained optimum, so it trades violation against cost the way the problem does.
inline bool better_iterate(double viol, double cost, double best_viol, double best_cost, double tol,
                           double weight) noexcept {
  const double a = cost + weight * std::max(0.0, viol - tol);
  const double b = best_cost + weight * std::max(0.0, best_viol - tol);
  if (a != b) return a < b;
  return viol < best_viol;
}

/// @brief Inverse of the symmetric n x n matrix `a` through its Cholesky factor; false (and
///        `inv` unspecified) when `a` is not positive definite or not finite. Written out for
///        the small fixed sizes of Q_uu, where Eigen's triangular solves with a matrix
///        right-hand side take the blocked general path.
template <int N>
bool spd_inverse(const Eigen::Matrix<double, N, N>& a, Eigen::Matrix<double, N, N>& inv) noexcept {
  Eigen::Matrix<double, N, N> l = Eigen::Matrix<double, N, N>::Zero();  // L, then L^-1
  for (int j = 0; j < N; ++j) {
    double d = a(j, j);
    for (int k = 0; k < j; ++k) d -= l(j, k) * l(j, k);
    if (!(d > 0.0) || !std::isfinite(d)) return false;
    l(j, j) = std::sqrt(d);
    for (int i = j + 1; i < N; ++i) {
      double v = a(i, j);
      for (int k = 0; k < j; ++k) v -= l(i, k) * l(j, k);
      l(i, j) = v / l(j, j);
    }
  }
  for (int j = 0; j < N; ++j) {  // l <- l^-1 (lower), column by column
    l(j, j) = 1.0 / l(j, j);
    for (int i = j + 1; i < N; ++i) {
      double v = 0.0;
      for (int k = j; k < i; ++k) v -= l(i, k) * l(k, j);
      l(i, j) = v / l(i, i);
    }
  }
  for (int i = 0; i < N; ++i) {  // inv = l^-T l^-1
    for (int j = 0; j <= i; ++j) {
      double v = 0.0;
      for (int k = i; k < N; ++k) v += l(k, i) * l(k, j);
      inv(i, j) = v;
      inv(j, i) = v;
    }
  }
  return true;
}

}  // namespace detail

template <class Problem>
auto AlDdp<Problem>::set_initial_inputs(const Vu& u) noexcept -> bool {
  if (!excaplan::detail::all_finite(u)) return false;
  for (auto& v : us_) v = u;
  gains_valid_ = false;
  return true;
}

template <class Problem>
auto AlDdp<Problem>::shift() noexcept -> void {
  const bool jacobians = options_.jacobian_reuse_tolerance > 0.0;
  for (int k = 0; k + 1 < n_; ++k) {
    const auto i = static_cast<std::size_t>(k);
    xs_[i] = xs_[i + 1];
    us_[i] = us_[i + 1];
    K_[i] = K_[i + 1];
    d_[i] = d_[i + 1];
    cs_[i] = cs_[i + 1];
    lambda_[i] = lambda_[i + 1];
    mu_[i] = mu_[i + 1];
    if (jacobians) {
      jac_x_[i] = jac_x_[i + 1];
      jac_u_[i] = jac_u_[i + 1];
      jac_at_x_[i] = jac_at_x_[i + 1];
      jac_at_u_[i] = jac_at_u_[i + 1];
      jac_valid_[i] = jac_valid_[i + 1];
    }
  }
  xs_[static_cast<std::size_t>(n_ - 1)] = xs_[static_cast<std::size_t>(n_)];
  // The repeated last stage sits at a new point.
  jac_valid_[static_cast<std::size_t>(n_ - 1)] = 0;
}

template <class Problem>
auto AlDdp<Problem>::reset() noexcept -> void {
  for (auto& x : xs_) x.setZero();
  for (auto& u : us_) u.setZero();
  for (auto& d : d_) d.setZero();
  for (auto& k : K_) k.setZero();
  for (auto& c : cs_) c.setZero();
  for (auto& l : lambda_) l.setZero();
  reset_penalties();
  cN_.setZero();
  lambdaN_.setZero();
  fixed0_.fill(false);
  gains_valid_ = false;
  invalidate_jacobians();
  info_ = Result{};
}

template <class Problem>
auto AlDdp<Problem>::solve(const Vx& x0) noexcept -> Result {
  const auto t_start = Clock::now();
  Result info{};
  if (!excaplan::detail::all_finite(x0) || !inputs_finite()) {
    info = info_;
    info.status = Status::invalid_input;
    info.iterations = 0;
    info.outer_iterations = 0;
    info.solve_time = seconds_since(t_start);
    info_ = info;
    return info;
  }
  has_deadline_ = options_.max_time > 0.0;
  if (has_deadline_) {
    const double budget = std::min(options_.max_time, 1e6);  // keeps the cast in range
    deadline_ = t_start + std::chrono::duration_cast<Clock::duration>(
                              std::chrono::duration<double>(budget));
  }
  const double tol = options_.constraint_tolerance;
  x0_ = x0;
  reg_ = options_.regularization_initial;
  if constexpr (lti) problem_->dynamics_jacobians(0, x0_, us_[0], A_, B_);
  relax_penalties();
  find_fixed_constraints();
  clear_predictions();

  // Initial rollout: closed loop around the previous solution when its gains are available
  // (warm start after shift()), else open loop; zero inputs as the last resort.
  bool ok = gains_valid_ && rollout(0.0, true);
  if (!ok) ok = rollout(0.0, false);
  if (!ok) {
    for (auto& u : us_) u.setZero();
    ok = rollout(0.0, false);
  }
  if (!ok) {
    // Nothing finite is reachable: leave a finite, constant trajectory behind.
    for (auto& x : xs_) x = x0_;
    for (auto& u : us_) u.setZero();
    for (auto& c : cs_) c.setZero();
    cN_.setZero();
    gains_valid_ = false;
    info.status = Status::numerical_error;
    info.solve_time = seconds_since(t_start);
    info_ = info;
    return info;
  }
  accept_trial();
  store_best();
  // Price of violation in the choice of the best iterate: at least the cost of the start, so
  // that the choice does not depend on how the cost is scaled.
  initial_cost_ = std::abs(cost_);
  for (auto& v : prev_violation_) v.setConstant(std::numeric_limits<double>::infinity());
  prev_violationN_.setConstant(std::numeric_limits<double>::infinity());

  Outer outer;
  int iterations = 0;
  Status status = Status::max_iterations;
  bool converged = false;
  just_updated_ = false;
  for (;;) {
    if (iterations >= options_.max_iterations) {
      status = Status::max_iterations;
      break;
    }
    if (time_up()) {
      status = Status::max_time;
      break;
    }
    const bool check = just_updated_;
    if (!backward_pass(check)) {
      status = Status::numerical_error;
      break;
    }
    ++iterations;
    ++outer.inner;
    const double expected = -(dv1_ + dv2_);
    // Relative to the merit itself: the test does not change when the cost is scaled. At a merit
    // near zero the feed-forward test (in the units of u) decides.
    const double scale = std::abs(merit_);
    const auto stationary = [&](double decrease, double feedforward) {
      return decrease <= options_.cost_tolerance * scale ||
             feedforward <= options_.gradient_tolerance;
    };
    // KKT to tolerance: the Lagrangian is stationary at lambda + mu c, which is (or becomes)
    // lambda, and the residual is within tolerance.
    if (check && stationary(check_decrease_, check_feedforward_) && residual_check_ <= tol) {
      converged = true;
      break;
    }
    const bool at_rest = stationary(expected, max_feedforward_);
    if (at_rest && residual_ <= tol) {
      ++outer.count;
      update_multipliers(false);
      converged = true;
      break;
    }
    // Loose inner tolerance while the multipliers are still off: a step that would hardly move
    // is not worth taking before they move.
    if (at_rest || (residual_ > tol && expected <= options_.intermediate_cost_tolerance * scale)) {
      if (outer_update(true, outer)) {
        status = Status::infeasible;
        break;
      }
      continue;
    }
    const LineSearch ls = line_search();
    if (ls.accepted) {
      accept_trial();
      if (detail::better_iterate(violation_, cost_, best_violation_, best_cost_, tol, violation_weight()))
        store_best();
      reg_ /= options_.regularization_growth;
      if (reg_ < options_.regularization_min) reg_ = 0.0;
    }
    notify(iterations, outer.count, ls.accepted, ls.step, expected);
    if (!ls.accepted) {
      if (ls.out_of_time) {
        status = Status::max_time;
        break;
      }
      reg_ = std::max(reg_ * options_.regularization_growth, options_.regularization_min);
      if (reg_ > options_.regularization_max) {
        // No descent even with a heavily damped step: let the multipliers move instead.
        reg_ = options_.regularization_max;
        if (outer_update(false, outer)) {
          status = Status::infeasible;
          break;
        }
      }
      continue;
    }
    // A full Newton step that kept the active set solved the inner problem (of a quadratic
    // problem exactly): update now rather than one backward pass later; that pass checks
    // the stationarity before the update anyway.
    const bool solved_inner = options_.early_multiplier_update && ls.newton;
    if (solved_inner || outer.inner >= options_.inner_iterations) {
      // Penalties grow only after solved inner problems: raising them because the inner loop
      // ran out of iterations only makes the next one stiffer.
      if (outer_update(solved_inner, outer)) {
        status = Status::infeasible;
        break;
      }
    }
  }

  if (converged) {
    // The converged iterate is the answer (feasible to tolerance, and what the multipliers and
    // gains belong to), even where an earlier one within tolerance had a lower cost.
    status = fixed_violation() > tol ? Status::infeasible : Status::solved;
    store_best();
  } else if (!current_is_best_) {
    restore_best();
  }
  info.status = status;
  info.iterations = iterations;
  info.outer_iterations = outer.count;
  info.cost = best_cost_;
  fill_violations(info);
  info.solve_time = seconds_since(t_start);
  info_ = info;
  return info;
}

template <class Problem>
auto AlDdp<Problem>::violation_weight() const noexcept -> double {
  // 2 ||lambda||_1 (the exact-penalty threshold with the current multipliers), and never less
  // than the cost of the start.
  double sum = 0.0;
  if constexpr (nc > 0)
    for (const Vc& l : lambda_) sum += l.sum();
  if constexpr (nct > 0) sum += lambdaN_.sum();
  return std::max({2.0 * sum, initial_cost_, std::numeric_limits<double>::min()});
}

template <class Problem>
auto AlDdp<Problem>::reset_penalties() noexcept -> void {
  for (auto& m : mu_) m.setConstant(options_.initial_penalty);
  muN_.setConstant(options_.initial_penalty);
}

template <class Problem>
auto AlDdp<Problem>::inputs_finite() const noexcept -> bool {
  for (const auto& u : us_)
    if (!excaplan::detail::all_finite(u)) return false;
  return true;
}

template <class Problem>
auto AlDdp<Problem>::relax_penalties() noexcept -> void {
  const double decay = options_.penalty_decay, floor = options_.initial_penalty;
  if (decay >= 1.0) return;
  const auto relax = [&](double lambda, double& mu) {
    if (lambda == 0.0) mu = std::max(floor, decay * mu);
  };
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) relax(lambda_[s](i), mu_[s](i));
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) relax(lambdaN_(i), muN_(i));
  }
}

template <class Problem>
auto AlDdp<Problem>::penalty_terms(const Trajectory<Vc>& cs, const Vct& cN) const noexcept -> double {
  double m = 0.0;
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) m += detail::phr_term(cs[s](i), lambda_[s](i), mu_[s](i));
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) m += detail::phr_term(cN(i), lambdaN_(i), muN_(i));
  }
  return m;
}

template <class Problem>
auto AlDdp<Problem>::rollout(double alpha, bool feedback) noexcept -> bool {
  const Problem& p = *problem_;
  double cost = 0.0, pen = 0.0, viol = 0.0, res = 0.0;
  xs_trial_[0] = x0_;
  for (int k = 0; k < n_; ++k) {
    const auto s = static_cast<std::size_t>(k);
    const Vx& x = xs_trial_[s];
    Vu& u = us_trial_[s];
    u = us_[s];
    if (feedback) {
      dx_ = x - xs_[s];
      u.noalias() += K_[s].lazyProduct(dx_);
      if (alpha != 0.0) u += alpha * d_[s];
    }
    if (!excaplan::detail::all_finite(u)) return false;
    p.dynamics(k, x, u, xs_trial_[s + 1]);
    cost += p.stage_cost(k, x, u);
    if constexpr (nc > 0) {
      Vc& c = cs_trial_[s];
      p.stage_constraints(k, x, u, c);
      for (int i = 0; i < nc; ++i) {
        pen += detail::phr_term(c(i), lambda_[s](i), mu_[s](i));
        if (k == 0 && fixed0_[static_cast<std::size_t>(i)]) continue;
        viol = std::max(viol, c(i));
        res = std::max(res, detail::phr_residual(c(i), lambda_[s](i), mu_[s](i)));
      }
    }
    if (!excaplan::detail::all_finite(xs_trial_[s + 1]) || !std::isfinite(cost + pen)) return false;
  }
  const Vx& xN = xs_trial_[static_cast<std::size_t>(n_)];
  cost += p.terminal_cost(xN);
  if constexpr (nct > 0) {
    p.terminal_constraints(xN, cN_trial_);
    for (int i = 0; i < nct; ++i) {
      viol = std::max(viol, cN_trial_(i));
      res = std::max(res, detail::phr_residual(cN_trial_(i), lambdaN_(i), muN_(i)));
      pen += detail::phr_term(cN_trial_(i), lambdaN_(i), muN_(i));
    }
  }
  if (!std::isfinite(cost + pen) || !std::isfinite(viol)) return false;
  trial_cost_ = cost;
  trial_merit_ = cost + pen;
  trial_violation_ = viol;
  trial_residual_ = res;
  return true;
}

template <class Problem>
auto AlDdp<Problem>::accept_trial() noexcept -> void {
  xs_.swap(xs_trial_);
  us_.swap(us_trial_);
  cs_.swap(cs_trial_);
  std::swap(cN_, cN_trial_);
  cost_ = trial_cost_;
  merit_ = trial_merit_;
  violation_ = trial_violation_;
  residual_ = trial_residual_;
  current_is_best_ = false;
  derivatives_current_ = false;
  just_updated_ = false;
}

template <class Problem>
auto AlDdp<Problem>::store_best() noexcept -> void {
  std::copy(xs_.begin(), xs_.end(), xs_best_.begin());
  std::copy(us_.begin(), us_.end(), us_best_.begin());
  std::copy(cs_.begin(), cs_.end(), cs_best_.begin());
  cN_best_ = cN_;
  best_cost_ = cost_;
  best_violation_ = violation_;
  current_is_best_ = true;
}

template <class Problem>
auto AlDdp<Problem>::restore_best() noexcept -> void {
  std::copy(xs_best_.begin(), xs_best_.end(), xs_.begin());
  std::copy(us_best_.begin(), us_best_.end(), us_.begin());
  std::copy(cs_best_.begin(), cs_best_.end(), cs_.begin());
  cN_ = cN_best_;
  cost_ = best_cost_;
  violation_ = best_violation_;
  current_is_best_ = true;
}

template <class Problem>
auto AlDdp<Problem>::find_fixed_constraints() noexcept -> void {
  fixed0_.fill(false);
  if constexpr (nc > 0) {
    problem_->stage_constraint_jacobians(0, x0_, us_[0], c_scratch_, cx_, cu_);
    for (int i = 0; i < nc; ++i) fixed0_[static_cast<std::size_t>(i)] = cu_.row(i).isZero(0.0);
  }
}

template <class Problem>
auto AlDdp<Problem>::stage_jacobians(int k, const Vx& x, const Vu& u) noexcept -> void {
  const auto s = static_cast<std::size_t>(k);
  const double reuse = options_.jacobian_reuse_tolerance;
  if (reuse > 0.0 && jac_valid_[s] != 0 && (x - jac_at_x_[s]).cwiseAbs().maxCoeff() <= reuse &&
      (u - jac_at_u_[s]).cwiseAbs().maxCoeff() <= reuse) {
    ++jacobian_reuses_;
    return;
  }
  problem_->stage_constraint_jacobians(k, x, u, c_scratch_, jac_x_[s], jac_u_[s]);
  ++jacobian_evaluations_;
  if (reuse > 0.0) {
    jac_at_x_[s] = x;
    jac_at_u_[s] = u;
    jac_valid_[s] = 1;
  }
}

template <class Problem>
auto AlDdp<Problem>::backward_pass(bool check) noexcept -> bool {
  const Problem& p = *problem_;
  const double margin = options_.active_set_margin;
  const bool reuse = options_.jacobian_reuse_tolerance > 0.0;
  // Derivatives are evaluated once per point: a pass after a multiplier update or a failed
  // line search reuses them.
  const bool evaluate = !derivatives_current_;
  const Vx& xN = xs_[static_cast<std::size_t>(n_)];
  if (evaluate) {
    p.terminal_cost_derivatives(xN, lxN_, lxxN_);
    if constexpr (nct > 0) p.terminal_constraint_jacobian(xN, cN_scratch_, cNx_);
  }
  Vx_ = lxN_;
  Vxx_ = lxxN_;
  if (check) Vx_check_ = lxN_;
  if constexpr (nct > 0) {
    bool any = false;
    for (int i = 0; i < nct; ++i) {
      const double s = lambdaN_(i) + muN_(i) * cN_(i);
      wN_(i) = std::max(s, 0.0);
      if (check && lambdaN_(i) > 0.0) Vx_check_.noalias() += lambdaN_(i) * cNx_.row(i).transpose();
      const bool predicted = predictedN_(i) != 0.0;
      if (s <= -muN_(i) * margin && !predicted) continue;
      any = any || s > 0.0;
      gx_ = cNx_.row(i).transpose();
      if (s > 0.0 || predicted) Vx_.noalias() += s * gx_;
      Vxx_.noalias() += muN_(i) * (gx_ * gx_.transpose());
    }
    if constexpr (terminal_hessian) {
      if (any) {
        p.terminal_constraint_hessian(xN, wN_, hxx_);
        Vxx_ += hxx_;
      }
    }
  }
  dv1_ = 0.0;
  dv2_ = 0.0;
  max_feedforward_ = 0.0;
  double check1 = 0.0, check2 = 0.0, check_feedforward = 0.0;
  double reg_used = reg_;
  for (int k = n_ - 1; k >= 0; --k) {
    const auto s = static_cast<std::size_t>(k);
    const Vx& x = xs_[s];
    const Vu& u = us_[s];
    if (evaluate) {
      if constexpr (!lti) p.dynamics_jacobians(k, x, u, As_[s], Bs_[s]);
      p.stage_cost_derivatives(k, x, u, lx_[s], lu_[s], lxx_[s], luu_[s], lux_[s]);
      if constexpr (nc > 0) stage_jacobians(k, x, u);
    }
    const Mxx& A = lti ? A_ : As_[s];
    const Mxu& B = lti ? B_ : Bs_[s];
    // Small fixed sizes: coefficient-based products (Eigen sends 8 x 8 ones to its blocked
    // GEMM, which costs more than the arithmetic here).
    Qx_ = lx_[s];
    Qu_ = lu_[s];
    Qx_.noalias() += A.transpose().lazyProduct(Vx_);
    Qu_.noalias() += B.transpose().lazyProduct(Vx_);
    VA_.noalias() = Vxx_.lazyProduct(A);
    VB_.noalias() = Vxx_.lazyProduct(B);
    Qxx_ = lxx_[s];
    Qux_ = lux_[s];
    Quu_ = luu_[s];
    Qxx_.noalias() += A.transpose().lazyProduct(VA_);
    Qux_.noalias() += B.transpose().lazyProduct(VA_);
    Quu_.noalias() += B.transpose().lazyProduct(VB_);
    if (check) {
      Qx_check_ = lx_[s];
      Qu_check_ = lu_[s];
      Qx_check_.noalias() += A.transpose().lazyProduct(Vx_check_);
      Qu_check_.noalias() += B.transpose().lazyProduct(Vx_check_);
    }
    if constexpr (nc > 0) {
      const Mcx& cx = jac_x_[s];
      const Mcu& cu = jac_u_[s];
      const Vc& c = cs_[s];
      bool any = false;
      for (int i = 0; i < nc; ++i) {
        const double mu = mu_[s](i);
        const double lambda = lambda_[s](i);
        const double sg = lambda + mu * c(i);
        if constexpr (stage_hessian) w_(i) = std::max(sg, 0.0);
        if (check && lambda > 0.0) {
          Qx_check_.noalias() += lambda * cx.row(i).transpose();
          Qu_check_.noalias() += lambda * cu.row(i).transpose();
        }
        // Curvature also for constraints within active_set_margin of their kink: with a large
        // penalty the model would otherwise see them as free and step far across.
        const bool predicted = predicted_[s](i) != 0.0;
        if (sg <= -mu * margin && !predicted) continue;  // inactive: no gradient, no curvature
        any = any || sg > 0.0;
        gx_ = cx.row(i).transpose();
        gu_ = cu.row(i).transpose();
        // A constraint the last step ran into is modelled as active although it is not yet:
        // its term pulls c to the kink from below instead of letting the next step run into
        // it again (and the next constraint along the horizon after it).
        if (sg > 0.0 || predicted) {
          Qx_.noalias() += sg * gx_;
          Qu_.noalias() += sg * gu_;
        }
        Qxx_.noalias() += mu * (gx_ * gx_.transpose());
        Qux_.noalias() += mu * (gu_ * gx_.transpose());
        Quu_.noalias() += mu * (gu_ * gu_.transpose());
      }
      if constexpr (stage_hessian) {
        if (any) {
          // The curvature belongs to the point of the Jacobian (the problem may rely on it).
          if (reuse && jac_valid_[s] != 0)
            p.stage_constraint_hessian(k, jac_at_x_[s], jac_at_u_[s], w_, hxx_, huu_, hux_);
          else
            p.stage_constraint_hessian(k, x, u, w_, hxx_, huu_, hux_);
          Qxx_ += hxx_;
          Quu_ += huu_;
          Qux_ += hux_;
        }
      }
      (void)any;
    }
    // Levenberg: grow the regularisation locally until Q_uu + reg I is positive definite.
    double reg = reg_;
    for (;;) {
      Quu_reg_ = Quu_;
      if (reg > 0.0) Quu_reg_.diagonal().array() += reg;
      if (detail::spd_inverse<nu>(Quu_reg_, Quu_inv_)) break;
      reg = std::max(reg * options_.regularization_growth, options_.regularization_min);
      if (reg > options_.regularization_max || !std::isfinite(Quu_.sum())) return false;
    }
    reg_used = std::max(reg_used, reg);
    Mux& K = K_[s];
    Vu& d = d_[s];
    K.noalias() = -Quu_inv_.lazyProduct(Qux_);
    d.noalias() = -Quu_inv_.lazyProduct(Qu_);
    if (!std::isfinite(K.sum() + d.sum())) return false;
    max_feedforward_ = std::max(max_feedforward_, d.cwiseAbs().maxCoeff());
    dv1_ += d.dot(Qu_);
    dv2_ += 0.5 * d.dot(Quu_.lazyProduct(d));
    // Value function of the policy u = u + d + K dx, valid for any regularisation:
    // Vxx = Qxx + Qux' K - reg K'K,  Vx = Qx + Qux' d - reg K'd  (as Q_uu_reg K = -Q_ux).
    Vx_ = Qx_;
    Vx_.noalias() += Qux_.transpose().lazyProduct(d);
    Vxx_ = Qxx_;
    Vxx_.noalias() += Qux_.transpose().lazyProduct(K);
    if (reg > 0.0) {
      Vx_.noalias() -= reg * K.transpose().lazyProduct(d);
      Vxx_.noalias() -= reg * K.transpose().lazyProduct(K);
    }
    sym_ = Vxx_.transpose();
    Vxx_ = 0.5 * (Vxx_ + sym_);
    if (check) {
      du_.noalias() = -Quu_inv_.lazyProduct(Qu_check_);
      check_feedforward = std::max(check_feedforward, du_.cwiseAbs().maxCoeff());
      check1 += du_.dot(Qu_check_);
      check2 += 0.5 * du_.dot(Quu_.lazyProduct(du_));
      Vx_check_ = Qx_check_;
      Vx_check_.noalias() += Qux_.transpose().lazyProduct(du_);
      if (reg > 0.0) Vx_check_.noalias() -= reg * K.transpose().lazyProduct(du_);
    }
  }
  reg_ = reg_used;
  bp_regularization_ = reg_used;
  gains_valid_ = true;
  derivatives_current_ = true;
  if (check) {
    check_decrease_ = -(check1 + check2);
    check_feedforward_ = check_feedforward;
  } else {
    check_decrease_ = -(dv1_ + dv2_);
    check_feedforward_ = max_feedforward_;
  }
  return std::isfinite(dv1_ + dv2_) && std::isfinite(check_decrease_);
}

template <class Problem>
auto AlDdp<Problem>::model_slope(double a, double& slope, double& curvature) const noexcept -> void {
  slope = cost_slope_ + 2.0 * cost_curvature_ * a;
  curvature = 2.0 * cost_curvature_;
  const auto add = [&](double c0, double g, double q, double lambda, double mu) {
    const double t = lambda + mu * (c0 + a * (g + a * q));
    if (t <= 0.0) return;
    const double dc = g + 2.0 * a * q;
    slope += t * dc;
    curvature += mu * dc * dc + 2.0 * t * q;
  };
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i)
        add(cs_[s](i), slope_[s](i), curvature_[s](i), lambda_[s](i), mu_[s](i));
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) add(cN_(i), slopeN_(i), curvatureN_(i), lambdaN_(i), muN_(i));
  }
}

template <class Problem>
auto AlDdp<Problem>::fit_model() noexcept -> double {
  double g = 0.0;
  for (int k = 0; k < n_; ++k) {
    const auto s = static_cast<std::size_t>(k);
    dx_ = xs_trial_[s] - xs_[s];
    du_ = us_trial_[s] - us_[s];
    g += lx_[s].dot(dx_) + lu_[s].dot(du_);
    if constexpr (nc > 0) {
      Vc& sl = slope_[s];
      sl.noalias() = jac_x_[s].lazyProduct(dx_);
      sl.noalias() += jac_u_[s].lazyProduct(du_);
      curvature_[s] = cs_trial_[s] - cs_[s] - sl;
    }
  }
  dx_ = xs_trial_[static_cast<std::size_t>(n_)] - xs_[static_cast<std::size_t>(n_)];
  g += lxN_.dot(dx_);
  if constexpr (nct > 0) {
    slopeN_.noalias() = cNx_.lazyProduct(dx_);
    curvatureN_ = cN_trial_ - cN_ - slopeN_;
  }
  cost_slope_ = g;
  cost_curvature_ = trial_cost_ - cost_ - g;
  double slope = 0.0, curvature = 0.0;
  model_slope(0.0, slope, curvature);
  return slope;
}

template <class Problem>
auto AlDdp<Problem>::activity_changed() const noexcept -> bool {
  const double margin = options_.active_set_margin;
  const auto changed = [&](double c0, double c1, double lambda, double mu, bool predicted) {
    const double t0 = lambda + mu * c0, t1 = lambda + mu * c1, band = mu * margin;
    return (t1 > 0.0 && t0 <= -band && !predicted) || ((t0 > 0.0 || predicted) && t1 <= -band);
  };
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) {
        if (k == 0 && fixed0_[static_cast<std::size_t>(i)]) continue;
        if (changed(cs_[s](i), cs_trial_[s](i), lambda_[s](i), mu_[s](i), predicted_[s](i) != 0.0))
          return true;
      }
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i)
      if (changed(cN_(i), cN_trial_(i), lambdaN_(i), muN_(i), predictedN_(i) != 0.0)) return true;
  }
  return false;
}

template <class Problem>
auto AlDdp<Problem>::predict_activity() noexcept -> void {
  const double margin = options_.active_set_margin;
  const auto predict = [&](double c0, double g, double q, double lambda, double mu) {
    const double t0 = lambda + mu * c0, t1 = lambda + mu * (c0 + g + q);
    return t0 <= -mu * margin && t1 > 0.0 ? 1.0 : 0.0;
  };
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i)
        predicted_[s](i) = predict(cs_[s](i), slope_[s](i), curvature_[s](i), lambda_[s](i), mu_[s](i));
    }
    for (int i = 0; i < nc; ++i)
      if (fixed0_[static_cast<std::size_t>(i)]) predicted_[0](i) = 0.0;
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i)
      predictedN_(i) = predict(cN_(i), slopeN_(i), curvatureN_(i), lambdaN_(i), muN_(i));
  }
}

template <class Problem>
auto AlDdp<Problem>::model_minimiser(double lo, double f_lo, double hi, double f_hi) const noexcept -> double {
  double slope = f_lo, curvature = 0.0;
  model_slope(lo, slope, curvature);
  const double f0 = std::abs(f_lo);
  double a = curvature > 0.0 ? lo - f_lo / curvature : 0.5 * (lo + hi);
  for (int it = 0; it < 40; ++it) {
    if (!(a > lo && a < hi)) a = lo - f_lo * (hi - lo) / (f_hi - f_lo);  // secant
    if (!(a > lo && a < hi)) a = 0.5 * (lo + hi);
    model_slope(a, slope, curvature);
    if (std::abs(slope) <= 1e-12 * f0) return a;
    if (slope < 0.0) {
      lo = a;
      f_lo = slope;
    } else {
      hi = a;
      f_hi = slope;
    }
    if (hi - lo <= 1e-12 * hi) break;
    const double next = curvature > 0.0 ? a - slope / curvature : -1.0;
    // Newton jumps that do not halve the bracket fall back to bisection.
    a = next > lo && next < hi && std::abs(next - a) < 0.5 * (hi - lo) ? next : 0.5 * (lo + hi);
  }
  return lo > 0.0 ? lo : hi;
}

template <class Problem>
auto AlDdp<Problem>::line_search() noexcept -> LineSearch {
  LineSearch r;
  const bool full = rollout(1.0, true);
  clear_predictions();
  double slope0 = 0.0;  // merit slope at 0, when the model is used
  bool use_model = false;
  if (full && lti && options_.exact_line_search) {
    slope0 = fit_model();
    use_model = slope0 < 0.0 && std::isfinite(slope0);
  }
  const auto sufficient = [&](double a) {
    const double predicted = use_model ? a * slope0 : a * dv1_ + a * a * dv2_;
    return trial_merit_ - merit_ <= options_.armijo * predicted;
  };
  double alpha = 1.0;
  if (use_model) {
    double d1 = 0.0, h1 = 0.0;
    model_slope(1.0, d1, h1);
    if (d1 > 0.0) {
      alpha = model_minimiser(0.0, slope0, 1.0, d1);
      if (alpha < 1.0) predict_activity();
    } else if (options_.max_step > 1.0 && d1 < -0.1 * std::abs(slope0)) {
      // Still descending at the full step (a curvature majorant, a constraint that let go):
      // bracket the minimiser by doubling, up to max_step. A slope below a tenth of the
      // initial one promises less than 1 % more decrease: not worth a rollout.
      double lo = 1.0, f_lo = d1, hi = 1.0;
      alpha = 1.0;
      while (hi < options_.max_step) {
        hi = std::min(2.0 * hi, options_.max_step);
        double f_hi = 0.0, h_hi = 0.0;
        model_slope(hi, f_hi, h_hi);
        if (f_hi > 0.0) {
          alpha = model_minimiser(lo, f_lo, hi, f_hi);
          break;
        }
        lo = hi;
        f_lo = f_hi;
        alpha = hi;
      }
    }
  }
  if (full && alpha > 1.0) {
    const bool changed = activity_changed();
    if (rollout(alpha, true) && sufficient(alpha)) {
      r.accepted = true;
      r.step = alpha;
      (void)changed;
      return r;
    }
    alpha = 1.0;
    if (!rollout(1.0, true)) alpha = options_.backtracking;
  }
  if (full && alpha >= 1.0) {
    if (sufficient(1.0)) {
      r.accepted = true;
      r.step = 1.0;
      r.newton = !activity_changed();
      return r;
    }
    alpha = options_.backtracking;
  } else if (!full) {
    alpha = options_.backtracking;
  } else {
    // The model's minimiser: a kink that matters, or the curvature of a newly active term.
    if (rollout(alpha, true) && sufficient(alpha)) {
      r.accepted = true;
      r.step = alpha;
      return r;
    }
    alpha *= options_.backtracking;
  }
  while (alpha >= options_.min_step) {
    if (time_up()) {
      r.out_of_time = true;
      break;
    }
    if (rollout(alpha, true) && sufficient(alpha)) {
      r.accepted = true;
      break;
    }
    alpha *= options_.backtracking;
  }
  r.step = alpha;
  return r;
}

template <class Problem>
auto AlDdp<Problem>::outer_update(bool penalties, Outer& outer) noexcept -> bool {
  const double tol = options_.constraint_tolerance;
  ++outer.count;
  outer.inner = 0;
  double residual = 0.0, violation = 0.0, fixed = 0.0;
  measure(residual, violation, fixed);
  residual_check_ = residual;
  just_updated_ = true;
  const bool at_max = update_multipliers(penalties);
  bool infeasible = false;
  if (penalties && violation > tol && best_violation_ > tol && at_max &&
      violation > 0.99 * outer.last_violation) {
    infeasible = ++outer.stall >= options_.infeasible_stall_updates;
  } else {
    outer.stall = 0;
  }
  outer.last_violation = violation;
  merit_ = cost_ + penalty_terms(cs_, cN_);
  residual_ = 0.0;
  measure(residual_, violation, fixed);
  return infeasible;
}

template <class Problem>
auto AlDdp<Problem>::fixed_violation() const noexcept -> double {
  double residual = 0.0, violation = 0.0, fixed = 0.0;
  measure(residual, violation, fixed);
  return fixed;
}

template <class Problem>
auto AlDdp<Problem>::measure(double& residual, double& violation, double& fixed) const noexcept -> void {
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) {
        const double c = cs_[s](i);
        if (k == 0 && fixed0_[static_cast<std::size_t>(i)]) {
          fixed = std::max(fixed, c);
          continue;
        }
        violation = std::max(violation, c);
        residual = std::max(residual, detail::phr_residual(c, lambda_[s](i), mu_[s](i)));
      }
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) {
      violation = std::max(violation, cN_(i));
      residual = std::max(residual, detail::phr_residual(cN_(i), lambdaN_(i), muN_(i)));
    }
  }
}

template <class Problem>
auto AlDdp<Problem>::update_multipliers(bool penalties) noexcept -> bool {
  const double tol = options_.constraint_tolerance;
  bool all_at_max = true;
  const auto update = [&](double c, double& lambda, double& mu, double& prev) {
    const double r = std::max(c, 0.0);
    lambda = std::clamp(lambda + mu * c, 0.0, options_.multiplier_max);
    if (!penalties) return;
    const double v = std::max(c, 0.0);
    if (r > tol && r > options_.violation_decrease * prev)
      mu = std::min(mu * options_.penalty_growth, options_.penalty_max);
    if (v > tol && mu < options_.penalty_max) all_at_max = false;
    prev = r;
  };
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) {
        if (k == 0 && fixed0_[static_cast<std::size_t>(i)]) {
          lambda_[s](i) = 0.0;  // nothing can move it: keep it out of the merit's slope
          continue;
        }
        update(cs_[s](i), lambda_[s](i), mu_[s](i), prev_violation_[s](i));
      }
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) update(cN_(i), lambdaN_(i), muN_(i), prev_violationN_(i));
  }
  return all_at_max;
}

template <class Problem>
auto AlDdp<Problem>::fill_violations(Result& info) const noexcept -> void {
  info.family_violation.fill(0.0);
  double total = 0.0, fixed = 0.0;
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) {
        const double v = std::max(cs_[s](i), 0.0);
        auto& f = info.family_violation[static_cast<std::size_t>(
            stage_family_[static_cast<std::size_t>(i)])];
        f = std::max(f, v);
        total = std::max(total, v);
        if (k == 0 && fixed0_[static_cast<std::size_t>(i)]) fixed = std::max(fixed, v);
      }
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) {
      const double v = std::max(cN_(i), 0.0);
      auto& f = info.family_violation[static_cast<std::size_t>(
          terminal_family_[static_cast<std::size_t>(i)])];
      f = std::max(f, v);
      total = std::max(total, v);
    }
  }
  info.max_violation = total;
  info.fixed_violation = fixed;
}

template <class Problem>
auto AlDdp<Problem>::notify(int iteration, int outer, bool accepted, double step, double expected) noexcept -> void {
  if (callback_ == nullptr) return;
  IterationRecord r;
  r.iteration = iteration;
  r.outer = outer;
  r.accepted = accepted;
  r.step = step;
  r.merit = merit_;
  r.cost = cost_;
  r.violation = violation_;
  r.expected_decrease = expected;
  r.regularization = reg_;
  callback_(r, callback_user_);
}

}  // namespace excaplan::solver
