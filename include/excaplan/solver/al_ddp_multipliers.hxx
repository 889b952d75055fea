#pragma once
/// @file al_ddp_multipliers.hxx
/// @brief AlDdp's augmented-Lagrangian bookkeeping (al_ddp.hpp): multiplier and penalty
///        updates, the residual and violation measures, the weight of the best-iterate merit.

#include "excaplan/solver/al_ddp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace excaplan::solver {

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
auto AlDdp<Problem>::prune_stale_multipliers() noexcept -> bool {
  const double margin = options_.stale_multiplier_margin;
  if (!(margin > 0.0)) return false;
  bool pruned = false;
  // The penalty stays: relax_penalties() lets it down over the next solves, and setting it to
  // initial_penalty at once did worse on one of five bench_mpc recordings.
  const auto prune = [&](double c, double& lambda) {
    if (lambda > 0.0 && c < -margin) {
      lambda = 0.0;
      pruned = true;
    }
  };
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) prune(cs_[s](i), lambda_[s](i));
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) prune(cN_(i), lambdaN_(i));
  }
  return pruned;
}

template <class Problem>
auto AlDdp<Problem>::reset_multipliers() noexcept -> void {
  for (auto& l : lambda_) l.setZero();
  lambdaN_.setZero();
}

template <class Problem>
auto AlDdp<Problem>::reset_penalties() noexcept -> void {
  for (auto& m : mu_) m.setConstant(options_.initial_penalty);
  muN_.setConstant(options_.initial_penalty);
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
auto AlDdp<Problem>::find_fixed_constraints() noexcept -> void {
  fixed0_.fill(false);
  if constexpr (nc > 0) {
    problem_->stage_constraint_jacobians(0, x0_, us_[0], c_scratch_, cx_, cu_);
    for (int i = 0; i < nc; ++i) fixed0_[static_cast<std::size_t>(i)] = cu_.row(i).isZero(0.0);
  }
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

}  // namespace excaplan::solver
