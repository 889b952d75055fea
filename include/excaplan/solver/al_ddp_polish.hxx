#pragma once
/// @file al_ddp_polish.hxx
/// @brief AlDdp's active-set polish (al_ddp.hpp, AlDdpOptions::polish; docs/design.md,
///        Active-set polish): a Newton step on the KKT system of the constraints the merit
///        has active, by a Riccati recursion on the regularised system and proximal
///        refinement of its multipliers.

#include "excaplan/solver/al_ddp.hpp"
#include "excaplan/detail/cholesky.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace excaplan::solver {

template <class Problem>
auto AlDdp<Problem>::polish_factor() noexcept -> bool {
  const double rho = options_.polish_penalty;
  Vxx_ = lxxN_;
  if constexpr (nct > 0) {
    bool any = false;
    for (int i = 0; i < nct; ++i) {
      if (polish_activeN_(i) == 0.0) continue;
      any = true;
      gx_ = cNx_.row(i).transpose();
      Vxx_.noalias() += rho * (gx_ * gx_.transpose());
    }
    if constexpr (terminal_hessian) {
      if (any) {
        wN_ = polish_yN_.cwiseMax(0.0).cwiseProduct(polish_activeN_);
        problem_->terminal_constraint_hessian(xs_[static_cast<std::size_t>(n_)], wN_, hxx_);
        Vxx_ += hxx_;
      }
    }
  }
  for (int k = n_ - 1; k >= 0; --k) {
    const auto s = static_cast<std::size_t>(k);
    const StageDerivatives& st = stages_[s];
    Qxx_ = st.lxx;
    Qux_ = st.lux;
    Quu_ = st.luu;
    add_value_hessian(k, Qxx_, Qux_, Quu_);
    if constexpr (nc > 0) {
      bool any = false;
      for (int i = 0; i < nc; ++i) {
        if (polish_active_[s](i) == 0.0) continue;
        any = true;
        gx_ = st.jac_x.row(i).transpose();
        gu_ = st.jac_u.row(i).transpose();
        Qxx_.noalias() += rho * (gx_ * gx_.transpose());
        Qux_.noalias() += rho * (gu_ * gx_.transpose());
        Quu_.noalias() += rho * (gu_ * gu_.transpose());
      }
      if constexpr (stage_hessian) {
        if (any) {
          w_ = polish_y_[s].cwiseMax(0.0).cwiseProduct(polish_active_[s]);
          stage_curvature(k);
          Qxx_ += hxx_;
          Quu_ += huu_;
          Qux_ += hux_;
        }
      }
    }
    Muu& quu_inv = polish_quu_inv_[s];
    if (!excaplan::detail::spd_inverse<nu>(Quu_, quu_inv)) return false;
    Mux& K = polish_K_[s];
    K.noalias() = -quu_inv.lazyProduct(Qux_);
    Vxx_ = Qxx_;
    Vxx_.noalias() += Qux_.transpose().lazyProduct(K);
    sym_ = Vxx_.transpose();
    Vxx_ = 0.5 * (Vxx_ + sym_);
    if (!std::isfinite(K.sum() + Vxx_.sum())) return false;
  }
  return true;
}

template <class Problem>
auto AlDdp<Problem>::polish_sweep() noexcept -> double {
  const double rho = options_.polish_penalty;
  // Backward: the linear terms of the cost and of the active rows' regularised penalty,
  // (y + rho c) grad c, through the gains of polish_factor().
  Vx_ = lxN_;
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i)
      if (polish_activeN_(i) != 0.0) Vx_.noalias() += (polish_yN_(i) + rho * cN_(i)) * cNx_.row(i).transpose();
  }
  for (int k = n_ - 1; k >= 0; --k) {
    const auto s = static_cast<std::size_t>(k);
    const StageDerivatives& st = stages_[s];
    Qx_ = st.lx;
    Qu_ = st.lu;
    add_value_gradient(k, Vx_, Qx_, Qu_);
    if constexpr (nc > 0) {
      for (int i = 0; i < nc; ++i) {
        if (polish_active_[s](i) == 0.0) continue;
        const double weight = polish_y_[s](i) + rho * cs_[s](i);
        Qx_.noalias() += weight * st.jac_x.row(i).transpose();
        Qu_.noalias() += weight * st.jac_u.row(i).transpose();
      }
    }
    polish_d_[s].noalias() = -polish_quu_inv_[s].lazyProduct(Qu_);
    Vx_ = Qx_;
    Vx_.noalias() += polish_K_[s].transpose().lazyProduct(Qu_);
  }
  // Forward: the step, and the linearised constraint values along it.
  double worst = 0.0;
  dx_.setZero();
  for (int k = 0; k < n_; ++k) {
    const auto s = static_cast<std::size_t>(k);
    const StageDerivatives& st = stages_[s];
    const Mxx& A = lti ? A_ : As_[s];
    const Mxu& B = lti ? B_ : Bs_[s];
    const Vx& dx = dx_;
    du_ = polish_d_[s];
    du_.noalias() += polish_K_[s].lazyProduct(dx);
    if constexpr (nc > 0) {
      Vc& r = polish_r_[s];
      r = cs_[s];
      r.noalias() += st.jac_x.lazyProduct(dx);
      r.noalias() += st.jac_u.lazyProduct(du_);
      for (int i = 0; i < nc; ++i)
        if (polish_active_[s](i) != 0.0) worst = std::max(worst, std::abs(r(i)));
    }
    gx_.noalias() = A.lazyProduct(dx);
    gx_.noalias() += B.lazyProduct(du_);
    dx_ = gx_;
  }
  if constexpr (nct > 0) {
    polish_rN_ = cN_;
    polish_rN_.noalias() += cNx_.lazyProduct(dx_);
    for (int i = 0; i < nct; ++i)
      if (polish_activeN_(i) != 0.0) worst = std::max(worst, std::abs(polish_rN_(i)));
  }
  return std::isfinite(worst) ? worst : std::numeric_limits<double>::infinity();
}

template <class Problem>
auto AlDdp<Problem>::polish_refine() noexcept -> double {
  const double rho = options_.polish_penalty;
  const double target = 1e-3 * options_.constraint_tolerance;
  double residual = 0.0;
  double last = std::numeric_limits<double>::infinity();
  for (int round = 0; round < 20; ++round) {
    residual = polish_sweep();
    const auto refine = [&](double active, double r, double& y) {
      if (active != 0.0) y += rho * r;
    };
    if constexpr (nc > 0) {
      for (int k = 0; k < n_; ++k) {
        const auto s = static_cast<std::size_t>(k);
        for (int i = 0; i < nc; ++i) refine(polish_active_[s](i), polish_r_[s](i), polish_y_[s](i));
      }
    }
    if constexpr (nct > 0) {
      for (int i = 0; i < nct; ++i) refine(polish_activeN_(i), polish_rN_(i), polish_yN_(i));
    }
    if (residual <= target || !(residual < 0.5 * last)) break;
    last = residual;
  }
  return residual;
}

template <class Problem>
auto AlDdp<Problem>::polish() noexcept -> bool {
  const double tol = options_.constraint_tolerance;
  ++polish_attempts_;
  // The merit's active set, with the multipliers the next update would give.
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i) {
        const double y = lambda_[s](i) + mu_[s](i) * cs_[s](i);
        const bool active = y > 0.0 && !(k == 0 && fixed0_[static_cast<std::size_t>(i)]);
        polish_active_[s](i) = active ? 1.0 : 0.0;
        polish_y_[s](i) = active ? y : 0.0;
      }
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i) {
      const double y = lambdaN_(i) + muN_(i) * cN_(i);
      polish_activeN_(i) = y > 0.0 ? 1.0 : 0.0;
      polish_yN_(i) = std::max(y, 0.0);
    }
  }
  // A Newton step needs the Jacobians of the point itself: the inexact-Jacobian mode's stored
  // ones are off by up to its tolerance times the curvature, which near a smoothed kink is
  // more than the constraint tolerance.
  const auto refresh = [&] {
    if constexpr (nc > 0) {
      if (!(options_.jacobian_reuse_tolerance > 0.0)) return;
      for (int k = 0; k < n_; ++k) {
        const auto s = static_cast<std::size_t>(k);
        StageDerivatives& st = stages_[s];
        if (polish_active_[s].isZero(0.0) || (st.jac_at_x == xs_[s] && st.jac_at_u == us_[s])) continue;
        problem_->stage_constraint_jacobians(k, xs_[s], us_[s], c_scratch_, st.jac_x, st.jac_u);
        ++jacobian_evaluations_;
        st.jac_at_x = xs_[s];
        st.jac_at_u = us_[s];
        st.jac_valid = true;
      }
    }
  };
  // Each pass: factorise, refine the multipliers of the equality-constrained problem to well
  // within the tolerance (y <- y + rho r converges at 1/(1 + rho s) per mode, s the mode's
  // eigenvalue in A H^-1 A'), then let rows enter or leave.
  for (int change = 0;; ++change) {
    if (time_up()) return false;  // the solve's wall-clock budget bounds the polish too
    refresh();
    if (!polish_factor()) return false;
    const double residual = polish_refine();
    // Rows the linearisation cannot satisfy together: not a Newton step of this active set.
    if (!(residual <= tol)) return false;
    // Rows the step runs into enter first; rows whose multiplier pulls leave only once none
    // enters (leaving and entering together cycles on a stretch of stages at one limit).
    bool changed = false;
    for (int pass = 0; pass < 2 && !changed; ++pass) {
      const auto revise = [&](bool fixed, double r, double& active, double& y) {
        if (pass == 0 && active == 0.0 && !fixed && r > tol) {
          active = 1.0;
          y = 0.0;
          changed = true;
        } else if (pass == 1 && active != 0.0 && y < 0.0) {
          active = 0.0;
          y = 0.0;
          changed = true;
        }
      };
      if constexpr (nc > 0) {
        for (int k = 0; k < n_; ++k) {
          const auto s = static_cast<std::size_t>(k);
          for (int i = 0; i < nc; ++i)
            revise(k == 0 && fixed0_[static_cast<std::size_t>(i)], polish_r_[s](i), polish_active_[s](i),
                   polish_y_[s](i));
        }
      }
      if constexpr (nct > 0) {
        for (int i = 0; i < nct; ++i) revise(false, polish_rN_(i), polish_activeN_(i), polish_yN_(i));
      }
    }
    if (!changed) break;
    if (change >= options_.polish_active_set_changes) return false;
  }
  // The nonlinear rollout along the step, with the Riccati gains of the KKT system. Where the
  // constraints' curvature carries the full step off them (a smoothed kink crossed, for
  // instance), shorter steps keep the linearisation valid; the next polish goes on from there.
  double step = 1.0;
  for (int cut = 0;; ++cut) {
    K_.swap(polish_K_);
    d_.swap(polish_d_);
    const bool finite = rollout(step, true);
    K_.swap(polish_K_);
    d_.swap(polish_d_);
    if (finite && trial_violation_ <= std::max(tol, violation_)) break;
    if (cut >= 3) return false;
    step *= 0.25;
  }
  accept_trial();
  const double cap = options_.multiplier_max;
  if constexpr (nc > 0) {
    for (int k = 0; k < n_; ++k) {
      const auto s = static_cast<std::size_t>(k);
      for (int i = 0; i < nc; ++i)
        lambda_[s](i) = polish_active_[s](i) != 0.0 ? std::clamp(polish_y_[s](i), 0.0, cap) : 0.0;
    }
  }
  if constexpr (nct > 0) {
    for (int i = 0; i < nct; ++i)
      lambdaN_(i) = polish_activeN_(i) != 0.0 ? std::clamp(polish_yN_(i), 0.0, cap) : 0.0;
  }
  merit_ = cost_ + penalty_terms(cs_, cN_);
  double residual = 0.0, violation = 0.0, fixed = 0.0;
  measure(residual, violation, fixed);
  residual_ = residual;
  // The next backward pass tests stationarity of the Lagrangian with these multipliers.
  residual_check_ = residual;
  just_updated_ = true;
  ++polish_steps_;
  return true;
}

}  // namespace excaplan::solver
