#pragma once
/// @file al_ddp.hxx
/// @brief Definitions of AlDdp (al_ddp.hpp). Templates: always included by al_ddp.hpp; in the
///        compiled mode `extern template` keeps the MPC's instantiation in excaplan::compiled.

#include "excaplan/solver/al_ddp.hpp"
#include "excaplan/solver/detail/phr.hpp"
#include "excaplan/detail/cholesky.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace excaplan::solver {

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
      stages_[i].jac_x = stages_[i + 1].jac_x;
      stages_[i].jac_u = stages_[i + 1].jac_u;
      stages_[i].jac_at_x = stages_[i + 1].jac_at_x;
      stages_[i].jac_at_u = stages_[i + 1].jac_at_u;
      stages_[i].jac_valid = stages_[i + 1].jac_valid;
    }
  }
  xs_[static_cast<std::size_t>(n_ - 1)] = xs_[static_cast<std::size_t>(n_)];
  // The repeated last stage sits at a new point.
  stages_[static_cast<std::size_t>(n_ - 1)].jac_valid = false;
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
  rollouts_ = 0;
  if (!excaplan::detail::all_finite(x0) || !inputs_finite()) {
    info = info_;
    info.status = Status::invalid_input;
    info.iterations = 0;
    info.outer_iterations = 0;
    info.rollouts = 0;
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
    info.rollouts = rollouts_;
    info.solve_time = seconds_since(t_start);
    info_ = info;
    return info;
  }
  accept_trial();
  if (prune_stale_multipliers()) {
    merit_ = cost_ + penalty_terms(cs_, cN_);
    double residual = 0.0, violation = 0.0, fixed = 0.0;
    measure(residual, violation, fixed);
    residual_ = residual;
  }
  store_best();
  // Price of violation in the choice of the best iterate: at least the cost of the start, so
  // that the choice does not depend on how the cost is scaled.
  initial_cost_ = std::abs(cost_);
  for (auto& v : prev_violation_) v.setConstant(std::numeric_limits<double>::infinity());
  prev_violationN_.setConstant(std::numeric_limits<double>::infinity());

  Outer outer;
  int iterations = 0;
  int polish_failures = 0;
  polish_steps_ = 0;
  polish_attempts_ = 0;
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
      // Close enough for the active set to be the final one: a Newton step on its KKT system
      // replaces the update and the inner problems the multipliers would need to converge.
      if (options_.polish && polish_failures < options_.polish_failures &&
          violation_ <= options_.polish_violation) {
        if (polish()) {
          if (detail::better_iterate(violation_, cost_, best_violation_, best_cost_, tol, violation_weight()))
            store_best();
          ++outer.count;
          outer.inner = 0;
          continue;
        }
        ++polish_failures;
      }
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
  info.polish_steps = polish_steps_;
  info.polish_attempts = polish_attempts_;
  info.rollouts = rollouts_;
  info.cost = best_cost_;
  fill_violations(info);
  info.solve_time = seconds_since(t_start);
  info_ = info;
  return info;
}

template <class Problem>
auto AlDdp<Problem>::inputs_finite() const noexcept -> bool {
  for (const auto& u : us_)
    if (!excaplan::detail::all_finite(u)) return false;
  return true;
}

template <class Problem>
auto AlDdp<Problem>::rollout(double alpha, bool feedback) noexcept -> bool {
  const Problem& p = *problem_;
  ++rollouts_;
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
auto AlDdp<Problem>::stage_jacobians(int k, const Vx& x, const Vu& u) noexcept -> void {
  const auto s = static_cast<std::size_t>(k);
  const double reuse = options_.jacobian_reuse_tolerance;
  if (reuse > 0.0 && stages_[s].jac_valid && (x - stages_[s].jac_at_x).cwiseAbs().maxCoeff() <= reuse &&
      (u - stages_[s].jac_at_u).cwiseAbs().maxCoeff() <= reuse) {
    ++jacobian_reuses_;
    return;
  }
  problem_->stage_constraint_jacobians(k, x, u, c_scratch_, stages_[s].jac_x, stages_[s].jac_u);
  ++jacobian_evaluations_;
  if (reuse > 0.0) {
    stages_[s].jac_at_x = x;
    stages_[s].jac_at_u = u;
    stages_[s].jac_valid = true;
  }
}

template <class Problem>
auto AlDdp<Problem>::stage_curvature(int k) noexcept -> void {
  if constexpr (stage_hessian) {
    const auto s = static_cast<std::size_t>(k);
    const StageDerivatives& st = stages_[s];
    // The curvature belongs to the point of the Jacobian (the problem may rely on it).
    if (options_.jacobian_reuse_tolerance > 0.0 && st.jac_valid)
      problem_->stage_constraint_hessian(k, st.jac_at_x, st.jac_at_u, w_, hxx_, huu_, hux_);
    else
      problem_->stage_constraint_hessian(k, xs_[s], us_[s], w_, hxx_, huu_, hux_);
  }
}

template <class Problem>
auto AlDdp<Problem>::add_value_gradient(int k, const Vx& vx, Vx& qx, Vu& qu) noexcept -> void {
  if constexpr (value_products) {
    problem_->add_value_gradient(k, vx, qx, qu);
  } else {
    const auto s = static_cast<std::size_t>(k);
    const Mxx& A = lti ? A_ : As_[s];
    const Mxu& B = lti ? B_ : Bs_[s];
    // Small fixed sizes: coefficient-based products (Eigen sends 8 x 8 ones to its blocked
    // GEMM, which costs more than the arithmetic here).
    qx.noalias() += A.transpose().lazyProduct(vx);
    qu.noalias() += B.transpose().lazyProduct(vx);
  }
}

template <class Problem>
auto AlDdp<Problem>::add_value_hessian(int k, Mxx& qxx, Mux& qux, Muu& quu) noexcept -> void {
  if constexpr (value_products) {
    problem_->add_value_hessian(k, Vxx_, qxx, qux, quu);
  } else {
    const auto s = static_cast<std::size_t>(k);
    const Mxx& A = lti ? A_ : As_[s];
    const Mxu& B = lti ? B_ : Bs_[s];
    VA_.noalias() = Vxx_.lazyProduct(A);
    VB_.noalias() = Vxx_.lazyProduct(B);
    qxx.noalias() += A.transpose().lazyProduct(VA_);
    qux.noalias() += B.transpose().lazyProduct(VA_);
    quu.noalias() += B.transpose().lazyProduct(VB_);
  }
}

template <class Problem>
auto AlDdp<Problem>::backward_pass(bool check) noexcept -> bool {
  const Problem& p = *problem_;
  const double margin = options_.active_set_margin;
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
      p.stage_cost_derivatives(k, x, u, stages_[s].lx, stages_[s].lu, stages_[s].lxx, stages_[s].luu, stages_[s].lux);
      if constexpr (nc > 0) stage_jacobians(k, x, u);
    }
    Qx_ = stages_[s].lx;
    Qu_ = stages_[s].lu;
    add_value_gradient(k, Vx_, Qx_, Qu_);
    Qxx_ = stages_[s].lxx;
    Qux_ = stages_[s].lux;
    Quu_ = stages_[s].luu;
    add_value_hessian(k, Qxx_, Qux_, Quu_);
    if (check) {
      Qx_check_ = stages_[s].lx;
      Qu_check_ = stages_[s].lu;
      add_value_gradient(k, Vx_check_, Qx_check_, Qu_check_);
    }
    if constexpr (nc > 0) {
      const Mcx& cx = stages_[s].jac_x;
      const Mcu& cu = stages_[s].jac_u;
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
          stage_curvature(k);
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
      if (excaplan::detail::spd_inverse<nu>(Quu_reg_, Quu_inv_)) break;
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

#include "excaplan/solver/al_ddp_line_search.hxx"
#include "excaplan/solver/al_ddp_multipliers.hxx"
#include "excaplan/solver/al_ddp_polish.hxx"
