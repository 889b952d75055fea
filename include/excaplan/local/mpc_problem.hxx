#pragma once
/// @file mpc_problem.hxx
/// @brief Definitions of mpc_problem.hpp: included by it in header-only mode, compiled into
///        excaplan::compiled by src/local/mpc_problem.cpp otherwise.

#include "excaplan/local/mpc_problem.hpp"

#include "excaplan/detail/cholesky.hpp"

namespace excaplan::local {

// The constructor and FL are defined here, not in the class: they instantiate the model's
// templates, which every translation unit including the header would otherwise compile again.
EXCAPLAN_INLINE FlMpcProblem::FlMpcProblem(const CylinderDynamics& dynamics, const Limits& limits, int horizon,
                                           double dt, const MpcWeights& weights, double flow_smoothing,
                                           double model_margin)
    : dyn_(&dynamics), constraints_(limits, flow_smoothing), n_(horizon), dt_(dt) {
  if (horizon < 1) excaplan::detail::raise("FlMpcProblem: horizon must be >= 1");
  if (!(std::isfinite(dt) && dt > 0.0)) excaplan::detail::raise("FlMpcProblem: dt must be > 0");
  if (!(std::isfinite(model_margin) && model_margin >= 0.0))
    excaplan::detail::raise("FlMpcProblem: model_margin must be >= 0");
  set_weights(weights);
  q_lo_ = limits.q_L_min();
  q_hi_ = limits.q_L_max();
  q_lo_.tail<3>().array() -= model_margin;
  q_hi_.tail<3>().array() += model_margin;
  // Every corner of the widened stroke box must give a finite model, or clamping is no guard.
  for (int corner = 0; corner < 8; ++corner) {
    Eigen::Vector4d q = q_lo_;
    for (int j = 0; j < 3; ++j)
      if ((corner >> j) & 1) q(1 + j) = q_hi_(1 + j);
    q(0) = 0.0;
    const Eigen::Vector4d u = dyn_->inverse_dynamics(q, Eigen::Vector4d::Constant(0.1), Eigen::Vector4d::Zero());
    if (!excaplan::detail::all_finite(u))
      excaplan::detail::raise("FlMpcProblem: the model is not finite at the strokes widened by model_margin");
  }
  const auto n = static_cast<std::size_t>(horizon);
  x_ref_.assign(n + 1, Vx::Zero());
  a_ref_.assign(n, Vu::Zero());
  cache_.assign(n, JacobianCache{});
  delta_.setZero();
  x0_.setZero();
  x0_.segment<3>(1) = 0.5 * (limits.cylinder_length_min + limits.cylinder_length_max);
  set_initial_state(x0_);
}

EXCAPLAN_INLINE FlMpcProblem::Vu FlMpcProblem::feedback_linearization(const Vx& x, const Vu& v) const noexcept {
  return dyn_->inverse_dynamics(clamped(x.head<4>()), Eigen::Vector4d(x.tail<4>()), v, payload_) - delta_;
}

EXCAPLAN_INLINE void FlMpcProblem::feedback_linearization_terms(const Vx& x, Eigen::Matrix4d& M, Vu& h) const noexcept {
  const CylinderSpaceTerms<double> t = dyn_->terms(clamped(x.head<4>()), Eigen::Vector4d(x.tail<4>()), payload_);
  M = t.M_L;
  h = t.h_L - delta_;
}

EXCAPLAN_INLINE void double_integrator(double dt, Eigen::Matrix<double, 8, 8>& A, Eigen::Matrix<double, 8, 4>& B) noexcept {
  A.setIdentity();
  A.template topRightCorner<4, 4>().diagonal().setConstant(dt);
  B.setZero();
  B.template topRows<4>().diagonal().setConstant(0.5 * dt * dt);
  B.template bottomRows<4>().diagonal().setConstant(dt);
}

EXCAPLAN_INLINE Eigen::Matrix<double, 8, 8> riccati_cost_to_go(const Eigen::Matrix<double, 8, 8>& A,
                                                       const Eigen::Matrix<double, 8, 4>& B,
                                                       const Eigen::Matrix<double, 8, 8>& Q,
                                                       const Eigen::Matrix4d& R) {
  Eigen::Matrix<double, 8, 8> P = Q;
  for (int it = 0; it < 100000; ++it) {
    // Coefficient-wise products: at 8 x 8 Eigen takes its blocked GEMM path, costly to compile.
    const Eigen::Matrix<double, 8, 8> PA = P.lazyProduct(A);
    const Eigen::Matrix<double, 8, 4> PB = P.lazyProduct(B);
    const Eigen::Matrix4d S = R + B.transpose().lazyProduct(PB);
    const Eigen::Matrix<double, 4, 8> BPA = B.transpose().lazyProduct(PA);
    Eigen::Matrix<double, 4, 8> K;
    if (!excaplan::detail::spd_solve(S, BPA, K)) excaplan::detail::raise("riccati_cost_to_go: R + B'PB is not positive definite");
    const Eigen::Matrix<double, 8, 8> closed = A - B.lazyProduct(K);
    Eigen::Matrix<double, 8, 8> next = Q + A.transpose().lazyProduct(P.lazyProduct(closed));
    next = 0.5 * (next + next.transpose()).eval();
    const double change = (next - P).norm();
    P = next;
    if (change <= 1e-13 * P.norm()) return P;
  }
  excaplan::detail::raise("riccati_cost_to_go: no convergence");
}

EXCAPLAN_INLINE void FlMpcProblem::set_weights(const MpcWeights& w) {
  const auto positive = [](const Eigen::Vector4d& v) { return excaplan::detail::all_finite(v) && (v.array() > 0.0).all(); };
  if (!positive(w.position_scale) || !positive(w.velocity_scale) || !positive(w.acceleration_scale) ||
      !(std::isfinite(w.terminal_scale) && w.terminal_scale >= 0.0) || !(std::isfinite(w.cost_scale) && w.cost_scale > 0.0))
    excaplan::detail::raise("FlMpcProblem: weights must be positive and finite");
  weights_ = w;
  double_integrator(dt_, A_, B_);
  Q_.setZero();
  Q_.diagonal() << w.position_scale.array().square().inverse().matrix(),
      w.velocity_scale.array().square().inverse().matrix();
  R_ = w.acceleration_scale.array().square().inverse().matrix();
  const Mxx P = riccati_cost_to_go(A_, B_, Q_, Eigen::Matrix4d(R_.asDiagonal()));
  Q_ *= w.cost_scale;
  R_ *= w.cost_scale;
  P_ = (w.terminal_scale * w.cost_scale) * P;
  Qd_ = Q_.diagonal();
  // |dv|/|dqdot| of the tracker's own dynamics, sqrt(sigma_v/sigma_q): where the power
  // majorant is tight (stage_constraint_hessian()).
  power_ratio_ = (w.acceleration_scale.array() / w.position_scale.array()).sqrt().mean();
}

// With V = [P S; S' T] in 4 x 4 blocks, A_d = [I hI; 0 I] and B_d = [aI; hI] (a = h^2/2):
// A'VA = [P, hP + S; (hP + S)', h^2 P + h(S + S') + T], B'VA = [aP + hS', a(hP + S) + h(hS' + T)],
// B'VB = a^2 P + ah(S + S') + h^2 T.
EXCAPLAN_INLINE void FlMpcProblem::add_value_hessian(int, const Mxx& vxx, Mxx& qxx, Mux& qux, Muu& quu) const noexcept {
  const double h = dt_, a = 0.5 * dt_ * dt_;
  const auto P = vxx.topLeftCorner<4, 4>();
  const auto S = vxx.topRightCorner<4, 4>();
  const auto T = vxx.bottomRightCorner<4, 4>();
  const Eigen::Matrix4d hPS = h * P + S;
  const Eigen::Matrix4d St = S.transpose();
  const Eigen::Matrix4d SS = S + St;
  qxx.topLeftCorner<4, 4>() += P;
  qxx.topRightCorner<4, 4>() += hPS;
  qxx.bottomLeftCorner<4, 4>() += hPS.transpose();
  qxx.bottomRightCorner<4, 4>() += (h * h) * P + h * SS + T;
  qux.leftCols<4>() += a * P + h * St;
  qux.rightCols<4>() += a * hPS + (h * h) * St + h * T;
  quu += (a * a) * P + (a * h) * SS + (h * h) * T;
}

EXCAPLAN_INLINE void FlMpcProblem::set_initial_state(const Vx& x0) noexcept {
  x0_ = x0;
  const Eigen::Vector4d q = clamped(x0.head<4>());
  const CylinderSpaceTerms<double> t = dyn_->terms(q, Eigen::Vector4d(x0.tail<4>()), payload_);
  M0_ = t.M_L;
  h0_ = t.h_L;
}

EXCAPLAN_INLINE double FlMpcProblem::stage_cost(int k, const Vx& x, const Vu& v) const noexcept {
  const auto s = static_cast<std::size_t>(k);
  const Vx e = x - x_ref_[s];
  const Vu w = v - a_ref_[s];
  return e.dot(Qd_.cwiseProduct(e)) + w.dot(R_.cwiseProduct(w));
}

EXCAPLAN_INLINE void FlMpcProblem::stage_cost_derivatives(int k, const Vx& x, const Vu& v, Vx& lx, Vu& lu, Mxx& lxx, Muu& luu, Mux& lux) const noexcept {
  const auto s = static_cast<std::size_t>(k);
  lx = 2.0 * Qd_.cwiseProduct(x - x_ref_[s]);
  lu = 2.0 * R_.cwiseProduct(v - a_ref_[s]);
  lxx = 2.0 * Q_;
  luu.setZero();
  luu.diagonal() = 2.0 * R_;
  lux.setZero();
}

EXCAPLAN_INLINE void FlMpcProblem::stage_constraint_jacobians(int k, const Vx& x, const Vu& v, Vc& c, Mcx& cx, Mcu& cu) const noexcept {
  constexpr int s0 = ConstraintIndex::state_only_begin;
  cu.setZero();
  cx.topRows<s0>().setZero();
  constraints_.state_values(x, true, c.segment<8>(s0));
  constraints_.state_jacobian(x, cx.middleRows<8>(s0));
  if (k == 0 && x == x0_) {
    // x_0 is fixed: u = h_L(x0) + M_L(x0) v - Delta is affine in v; no x-Jacobian needed.
    const Vu u = h0_ + M0_ * v - delta_;
    constraints_.input_values(x, u, c);
    constraints_.input_jacobians(x, u, Eigen::Matrix<double, 4, 8>::Zero(), M0_, cx, cu);
    cx.topRows<s0>().setZero();
    return;
  }
  const CylinderDynamics::InverseDynamicsJacobian& jac = model_jacobian(k, x, v);
  const Vu u = jac.u - delta_;
  constraints_.input_values(x, u, c);
  constraints_.input_jacobians(x, u, jac.du_dx, jac.du_dv, cx, cu);
}

EXCAPLAN_INLINE void FlMpcProblem::stage_constraint_hessian(int k, const Vx& x, const Vu& v, const Vc& w, Mxx& hxx, Muu& huu, Mux& hux) const noexcept {
  hxx.setZero();
  huu.setZero();
  hux.setZero();
  const Eigen::Vector2d wf = w.segment<2>(ConstraintIndex::flow);
  if (!wf.isZero(0.0)) hxx.diagonal().tail<4>() = constraints_.flow_curvature(x.tail<4>(), wf);
  const double wp = w(ConstraintIndex::power) / constraints_.limits().power_max;
  if (wp > 0.0) {
    const Eigen::Matrix4d& M = (k == 0 && x == x0_) ? M0_ : model_jacobian(k, x, v, false).du_dv;
    const double g = power_ratio_;
    hxx.bottomRightCorner<4, 4>().noalias() += (wp * g) * M;
    huu.noalias() += (wp / g) * M;
    hux.rightCols<4>().noalias() += wp * M;
  }
}

EXCAPLAN_INLINE void FlMpcProblem::terminal_constraint_hessian(const Vx& x, const Vct& w, Mxx& hxx) const noexcept {
  hxx.setZero();
  const Eigen::Vector2d wf = w.segment<2>(ConstraintIndex::terminal_flow);
  if (wf.isZero(0.0)) return;
  hxx.diagonal().tail<4>() = constraints_.flow_curvature(x.tail<4>(), wf);
}

EXCAPLAN_INLINE const CylinderDynamics::InverseDynamicsJacobian& FlMpcProblem::model_jacobian(int k, const Vx& x, const Vu& v, bool count) const noexcept {
  JacobianCache& e = cache_[static_cast<std::size_t>(k)];
  if (e.valid && e.x == x && e.v == v) {
    if (count) ++cache_hits_;
    return e.jac;
  }
  const Eigen::Vector4d q = x.head<4>(), qc = clamped(q);
  dyn_->inverse_dynamics_jacobian(qc, Eigen::Vector4d(x.tail<4>()), v, payload_, e.jac);
  for (int j = 1; j < 4; ++j)
    if (qc(j) != q(j)) e.jac.du_dx.col(j).setZero();  // the clamped model does not move with q_j
  e.x = x;
  e.v = v;
  e.valid = true;
  ++model_jacobians_;
  return e.jac;
}

}  // namespace excaplan::local
