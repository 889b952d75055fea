#pragma once
/// @file al_ddp_line_search.hxx
/// @brief AlDdp's line search (al_ddp.hpp): the piecewise-quadratic model of the merit along
///        the step, its minimiser, and the Armijo fallback.

#include "excaplan/solver/al_ddp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace excaplan::solver {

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
    g += stages_[s].lx.dot(dx_) + stages_[s].lu.dot(du_);
    if constexpr (nc > 0) {
      Vc& sl = slope_[s];
      sl.noalias() = stages_[s].jac_x.lazyProduct(dx_);
      sl.noalias() += stages_[s].jac_u.lazyProduct(du_);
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
    if (rollout(alpha, true) && sufficient(alpha)) {
      r.accepted = true;
      r.step = alpha;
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

}  // namespace excaplan::solver
