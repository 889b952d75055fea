#pragma once
/// @file transfer_problem_derivatives.hxx
/// @brief Definitions of transfer_problem.hpp, part 2: cost, gradient, Jacobian and Hessian
///        (included by transfer_problem.hpp in header-only mode; compiled by
///        src/global/transfer_problem_derivatives.cpp into excaplan::compiled otherwise).

#include "excaplan/global/transfer_problem.hpp"

#include "excaplan/global/transfer_ground.hpp"
#include "excaplan/model/cylinder_dynamics.hpp"
#include "excaplan/model/linkage.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace excaplan::global {

EXCAPLAN_INLINE bool TransferProblem::objective(const Eigen::Ref<const nlp::VectorXd>& x, double& f) {
  // Through the node cache: inverse_dynamics_jacobian costs less than the templated
  // inverse_dynamics on doubles (docs/design.md, Solver settings) and the gradient reuses it.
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

EXCAPLAN_INLINE bool TransferProblem::gradient(const Eigen::Ref<const nlp::VectorXd>& x,
                                               Eigen::Ref<nlp::VectorXd> grad) {
  return lagrangian_gradient(x, 1.0, nullptr, grad);
}

EXCAPLAN_INLINE bool TransferProblem::jacobian_values(const Eigen::Ref<const nlp::VectorXd>& x,
                                                      Eigen::Ref<nlp::VectorXd> values) {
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

EXCAPLAN_INLINE bool TransferProblem::hessian(const Eigen::Ref<const nlp::VectorXd>& x, double objective_factor,
                                       const Eigen::Ref<const nlp::VectorXd>& lambda, Eigen::Ref<nlp::MatrixXd> hess) {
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

EXCAPLAN_INLINE const TransferProblem::NodeCache& TransferProblem::nodes(const Eigen::Ref<const nlp::VectorXd>& x) {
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

EXCAPLAN_INLINE bool TransferProblem::force_hessian_blocks(const Eigen::Ref<const nlp::VectorXd>& x, double sigma,
                                                    const double* lambda_force, Eigen::Ref<nlp::MatrixXd> hess) {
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
    // Coefficient-wise products throughout: at these fixed sizes Eigen's blocked GEMM path is
    // no faster and costs seconds to compile.
    const Matrix4x12 WJz = ((sigma * T * node_weights_(j)) * weight_).asDiagonal() * Jz;
    Matrix12 H = Jz.transpose().lazyProduct(WJz);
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
    const Eigen::Matrix<double, 12, kVariables - 1> HA = H.lazyProduct(A);
    hess.topLeftCorner<kVariables - 1, kVariables - 1>().noalias() += A.transpose().lazyProduct(HA);
  }
  return hess.allFinite();
}

EXCAPLAN_INLINE bool TransferProblem::lagrangian_gradient(const Eigen::Ref<const nlp::VectorXd>& x, double sigma,
                                                   const double* lambda_force, Eigen::Ref<nlp::VectorXd> grad) {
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

}  // namespace excaplan::global
