#pragma once
/// @file transfer_problem.hxx
/// @brief Definitions of transfer_problem.hpp (included by it in header-only mode; compiled by
///        src/global/transfer_problem.cpp into excaplan::compiled otherwise).

#include "excaplan/global/transfer_problem.hpp"

#include "excaplan/global/transfer_ground.hpp"
#include "excaplan/model/pump_flow.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

namespace excaplan::global::detail {

EXCAPLAN_INLINE void gauss_legendre(int n, Eigen::VectorXd& nodes, Eigen::VectorXd& weights) {
  nodes.resize(n);
  weights.resize(n);
  for (int i = 0; i < n; ++i) {
    double x = std::cos(M_PI * (double(i) + 0.75) / (double(n) + 0.5));
    double dp = 1.0;
    for (int it = 0; it < 100; ++it) {
      double p0 = 1.0, p1 = x;
      for (int k = 2; k <= n; ++k) {
        const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / double(k);
        p0 = p1;
        p1 = p2;
      }
      if (n == 1) p0 = 1.0;
      dp = double(n) * (x * p1 - p0) / (x * x - 1.0);
      const double dx = p1 / dp;
      x -= dx;
      if (std::abs(dx) < 1e-15) break;
    }
    nodes(n - 1 - i) = 0.5 * (x + 1.0);
    weights(n - 1 - i) = 1.0 / ((1.0 - x * x) * dp * dp);  // 2/((1−x²)P'²), halved for [0, 1]
  }
}

}  // namespace excaplan::global::detail

namespace excaplan::global {

EXCAPLAN_INLINE TransferProblem::TransferProblem(const Model& model, const TransferTask& task,
                                                 const TransferOptions& options)
    : model_(model), task_(task), options_(options) {
  validate();
  const Limits& lim = model.limits();
  q_min_ = lim.q_L_min();
  q_max_ = lim.q_L_max();
  v_min_ = options.velocity_fraction * lim.velocity_min;
  v_max_ = options.velocity_fraction * lim.velocity_max;
  for (int i = 0; i < 4; ++i) {
    const double ref = std::max(std::abs(lim.force_min(i)), std::abs(lim.force_max(i)));
    u_ref_(i) = ref;
    weight_(i) = options.force_weight(i) / (ref * ref);
  }
  flow_max_ = lim.pump_flow_max;
  if (options.flow_limits) flow_pieces_ = pump_flow_pieces(lim);
  detail::gauss_legendre(options.quadrature_nodes, nodes_, node_weights_);
  const int nq = options.quadrature_nodes;
  b0_.resize(9, nq);
  b1_.resize(9, nq);
  b2_.resize(9, nq);
  for (int j = 0; j < nq; ++j) {
    b0_.col(j) = TransferCurve::basis(nodes_(j));
    b1_.col(j) = TransferCurve::basis_d_ds(nodes_(j));
    b2_.col(j) = TransferCurve::basis_d2_ds2(nodes_(j));
  }
  // Duration bounds, including the box limits of β₁ = q₀ + T q̇₀/n and β₇ = q_T − T q̇_T/n.
  t_lo_ = options.min_duration;
  t_hi_ = options.max_duration;
  for (int i = 0; i < 4; ++i) {
    const double a = task.qdot_start(i) / kDegree, b = -task.qdot_end(i) / kDegree;
    if (a > 0.0) t_hi_ = std::min(t_hi_, (q_max_(i) - task.q_start(i)) / a);
    if (a < 0.0) t_hi_ = std::min(t_hi_, (q_min_(i) - task.q_start(i)) / a);
    if (b > 0.0) t_hi_ = std::min(t_hi_, (q_max_(i) - task.q_end(i)) / b);
    if (b < 0.0) t_hi_ = std::min(t_hi_, (q_min_(i) - task.q_end(i)) / b);
  }
  if (!(t_hi_ > t_lo_))
    excaplan::detail::raise("transfer: the boundary velocities leave the strokes within the "
                            "minimum duration (T_max = " + std::to_string(t_hi_) + " s)");
  build_rows();
}

EXCAPLAN_INLINE void TransferProblem::bounds(Eigen::Ref<nlp::VectorXd> x_lower, Eigen::Ref<nlp::VectorXd> x_upper,
                                             Eigen::Ref<nlp::VectorXd> g_lower,
                                             Eigen::Ref<nlp::VectorXd> g_upper) const {
  for (int k = 0; k < kFree; ++k) {
    x_lower.segment<4>(4 * k) = q_min_;
    x_upper.segment<4>(4 * k) = q_max_;
  }
  x_lower(kT) = t_lo_;
  x_upper(kT) = t_hi_;
  // Velocity rows: upper rows n Δβ − v_max T ≤ 0, lower rows n Δβ − v_min T ≥ 0.
  for (int r = 0; r < velocity_rows_; ++r) {
    const bool upper = velocity_sides_[std::size_t(r) % velocity_sides_.size()].upper;
    g_lower(r) = upper ? -nlp::infinity : 0.0;
    g_upper(r) = upper ? 0.0 : nlp::infinity;
  }
  const Limits& lim = model_.limits();
  for (int r = velocity_rows_; r < velocity_rows_ + force_rows_; ++r) {
    const int i = (r - velocity_rows_) % 4;
    g_lower(r) = options_.force_fraction * lim.force_min(i) / u_ref_(i);
    g_upper(r) = options_.force_fraction * lim.force_max(i) / u_ref_(i);
  }
  const int theta_end = velocity_rows_ + force_rows_ + int(theta_rows_.size());
  for (int r = velocity_rows_ + force_rows_; r < theta_end; ++r) {
    g_lower(r) = task_.theta_min;
    g_upper(r) = task_.theta_max;
  }
  for (int r = theta_end; r < theta_end + flow_rows_; ++r) {
    g_lower(r) = -nlp::infinity;
    g_upper(r) = 0.0;
  }
  int r = theta_end + flow_rows_;
  for (const ClearanceRow& row : clearance_rows_) {
    for (int p = 0; p < 2; ++p, ++r) {
      g_lower(r) = row.margin;
      g_upper(r) = nlp::infinity;
    }
  }
}

EXCAPLAN_INLINE bool TransferProblem::constraints(const Eigen::Ref<const nlp::VectorXd>& x,
                                                  Eigen::Ref<nlp::VectorXd> g) {
  const ControlPoints beta = control_points(x);
  const double T = x(kT);
  int r = 0;
  for (int k = 1; k <= kDegree - 2; ++k) {
    for (const VelocitySide& side : velocity_sides_) {
      const int i = side.coordinate;
      g(r++) = kDegree * (beta(i, k + 1) - beta(i, k)) - (side.upper ? v_max_(i) : v_min_(i)) * T;
    }
  }
  if (force_rows_ > 0) {
    const NodeCache& c = nodes(x);
    for (int j = 0; j < options_.quadrature_nodes; ++j)
      for (int i = 0; i < 4; ++i) g(r++) = c.jac[std::size_t(j)].u(i) / u_ref_(i);
  }
  for (const ThetaRow& row : theta_rows_) g(r++) = bucket_angle(beta * row.basis);
  for (int k = 1; k <= kDegree - 2; ++k) {
    const Eigen::Vector4d d = kDegree * (beta.col(k + 1) - beta.col(k));
    for (const PumpFlowPiece& piece : flow_pieces_)
      g(r++) = piece.coefficients.dot(d) / flow_max_(piece.pump) - options_.flow_fraction * T;
  }
  GroundClearance c;
  for (const ClearanceRow& row : clearance_rows_) {
    for (BucketPoint p : {BucketPoint::tip, BucketPoint::heel}) {
      if (!task_.ground.clearance(model_, beta * row.basis, p, 0, c)) return false;
      g(r++) = c.value;
    }
  }
  return g.allFinite();
}

EXCAPLAN_INLINE void TransferProblem::jacobian_structure(Eigen::Ref<nlp::VectorXi> rows,
                                                         Eigen::Ref<nlp::VectorXi> cols) const {
  for (std::size_t e = 0; e < jac_rows_.size(); ++e) {
    rows(Eigen::Index(e)) = jac_rows_[e];
    cols(Eigen::Index(e)) = jac_cols_[e];
  }
}

EXCAPLAN_INLINE TransferProblem::ControlPoints TransferProblem::control_points(
    const Eigen::Ref<const nlp::VectorXd>& x) const {
  const double T = x(kT);
  ControlPoints beta;
  beta.col(0) = task_.q_start;
  beta.col(1) = task_.q_start + T * task_.qdot_start / kDegree;
  for (int k = 0; k < kFree; ++k) beta.col(k + 2) = x.segment<4>(4 * k);
  beta.col(kDegree - 1) = task_.q_end - T * task_.qdot_end / kDegree;
  beta.col(kDegree) = task_.q_end;
  return beta;
}

EXCAPLAN_INLINE TransferCurve TransferProblem::curve(const Eigen::Ref<const nlp::VectorXd>& x) const {
  return TransferCurve(control_points(x), x(kT));
}

EXCAPLAN_INLINE nlp::VectorXd TransferProblem::initial_guess_vector() const {
  const Eigen::Vector4d delta = task_.q_end - task_.q_start;
  nlp::VectorXd x(kVariables);
  for (int k = 0; k < kFree; ++k) {
    const double w = double(k + 1) / double(kDegree - 2);  // β_k at (k − 1)/6 of the way
    x.segment<4>(4 * k) = (task_.q_start + w * delta).cwiseMax(q_min_).cwiseMin(q_max_);
  }
  // n(β_{k+1} − β_k) depends on T through β₁ and β₇ only: a few fixed-point passes.
  double T = t_lo_;
  for (int pass = 0; pass < 3; ++pass) {
    x(kT) = T;
    const ControlPoints beta = control_points(x);
    double need = t_lo_;
    for (int k = 0; k < kDegree; ++k) {
      for (int i = 0; i < 4; ++i) {
        const double d = kDegree * (beta(i, k + 1) - beta(i, k));  // velocity point × T
        const double lim = d > 0.0 ? v_max_(i) : -v_min_(i);
        need = std::max(need, std::abs(d) / (0.6 * lim));
      }
      // Flows are positively homogeneous: f(d) / f_max = T × the flow ratio of the velocity.
      if (options_.flow_limits)
        need = std::max(need, pump_flow_ratio(model_.limits(), kDegree * (beta.col(k + 1) - beta.col(k))) /
                                  (0.6 * options_.flow_fraction));
    }
    T = std::clamp(need, t_lo_, t_hi_);
  }
  x(kT) = T;
  return x;
}

EXCAPLAN_INLINE void TransferProblem::force_report(const TransferCurve& c, double& force_cost, double& max_ratio,
                                           int samples) const {
  const double T = c.duration();
  double sum = 0.0;
  for (int j = 0; j < options_.quadrature_nodes; ++j) {
    const double t = nodes_(j) * T;
    const Eigen::Vector4d u = model_.cylinder_dynamics().inverse_dynamics(
        c.position(t), c.velocity(t), c.acceleration(t), task_.payload_mass);
    sum += node_weights_(j) * 0.5 * u.dot(weight_.cwiseProduct(u));
  }
  force_cost = T * sum;
  max_ratio = 0.0;
  for (int j = 0; j <= samples; ++j) {
    const double t = T * double(j) / double(samples);
    const Eigen::Vector4d u = model_.cylinder_dynamics().inverse_dynamics(
        c.position(t), c.velocity(t), c.acceleration(t), task_.payload_mass);
    max_ratio = std::max(max_ratio, u.cwiseQuotient(u_ref_).cwiseAbs().maxCoeff());
  }
}

EXCAPLAN_INLINE void TransferProblem::flow_and_clearance_report(const TransferCurve& c, double& max_flow_ratio,
                                                        double& min_clearance, int samples) const {
  const double T = c.duration();
  max_flow_ratio = 0.0;
  min_clearance = std::numeric_limits<double>::infinity();
  GroundClearance g;
  for (int j = 0; j <= samples; ++j) {
    const double t = T * double(j) / double(samples);
    max_flow_ratio = std::max(max_flow_ratio, pump_flow_ratio(model_.limits(), c.velocity(t)));
    if (!task_.ground.enabled) continue;
    for (BucketPoint p : {BucketPoint::tip, BucketPoint::heel})
      if (task_.ground.clearance(model_, c.position(t), p, 0, g)) min_clearance = std::min(min_clearance, g.value);
  }
}

EXCAPLAN_INLINE double TransferProblem::bucket_angle(const Eigen::Vector4d& q) const {
  const Eigen::Vector4d th = model_.joint_angles(q);
  return th(1) + th(2) + th(3);
}

EXCAPLAN_INLINE Eigen::Vector4d TransferProblem::bucket_angle_gradient(const Eigen::Vector4d& q) const {
  Eigen::Vector4d d = model_.linkage().evaluate_lengths(q).dtheta_dL();
  d(0) = 0.0;
  return d;
}

EXCAPLAN_INLINE bool TransferProblem::velocity_row_implied(int i, bool upper) const {
  if (!options_.flow_limits) return false;
  const Limits& lim = model_.limits();
  const double limit = upper ? v_max_(i) : -v_min_(i);
  for (int pump = 0; pump < 2; ++pump) {
    const double area = upper ? lim.pump_area_extend(pump, i) : lim.pump_area_retract(pump, i);
    if (area > 0.0 && options_.flow_fraction * flow_max_(pump) / area <= limit) return true;
  }
  return false;
}

EXCAPLAN_INLINE void TransferProblem::validate() const {
  const TransferTask& t = task_;
  const auto finite = [](const Eigen::Vector4d& v) { return v.allFinite(); };
  if (!finite(t.q_start) || !finite(t.qdot_start) || !finite(t.q_end) || !finite(t.qdot_end) ||
      !std::isfinite(t.payload_mass) || !std::isfinite(t.theta_min) || !std::isfinite(t.theta_max))
    excaplan::detail::raise("transfer: boundary values must be finite");
  if (t.payload_mass < 0.0) excaplan::detail::raise("transfer: the payload mass must not be negative");
  const TransferOptions& o = options_;
  if (o.quadrature_nodes < 2 || o.quadrature_nodes > 64)
    excaplan::detail::raise("transfer: quadrature_nodes must lie in [2, 64]");
  if (!o.force_weight.allFinite() || (o.force_weight.array() < 0.0).any() || !(o.force_weight.sum() > 0.0))
    excaplan::detail::raise("transfer: force_weight must be non-negative, finite and not all zero");
  if (!std::isfinite(o.time_weight) || o.time_weight < 0.0)
    excaplan::detail::raise("transfer: time_weight must be finite and non-negative");
  if (!(o.force_fraction > 0.0 && o.force_fraction <= 1.0))
    excaplan::detail::raise("transfer: force_fraction must lie in (0, 1]");
  if (!(o.velocity_fraction > 0.0 && o.velocity_fraction <= 1.0))
    excaplan::detail::raise("transfer: velocity_fraction must lie in (0, 1]");
  if (o.theta_samples < 0 || o.theta_samples > 200)
    excaplan::detail::raise("transfer: theta_samples must lie in [0, 200]");
  if (!(o.flow_fraction > 0.0 && o.flow_fraction <= 1.0))
    excaplan::detail::raise("transfer: flow_fraction must lie in (0, 1]");
  if (o.clearance_samples < 0 || o.clearance_samples > 200)
    excaplan::detail::raise("transfer: clearance_samples must lie in [0, 200]");
  if (o.clearance_contact_samples < 0 || o.clearance_contact_samples > 50)
    excaplan::detail::raise("transfer: clearance_contact_samples must lie in [0, 50]");
  if (!(o.clearance_margin >= 0.0 && std::isfinite(o.clearance_margin)))
    excaplan::detail::raise("transfer: clearance_margin must be finite and non-negative");
  if (!(o.clearance_ramp > 0.0 && o.clearance_ramp <= 1.0))
    excaplan::detail::raise("transfer: clearance_ramp must lie in (0, 1]");
  if (t.ground.enabled) {
    t.ground.terrain.check();
    if (!(t.ground.trench_half_width > 0.0 && std::isfinite(t.ground.trench_half_width)))
      excaplan::detail::raise("transfer: the ground's trench_half_width must be finite and positive");
    for (std::size_t k = 0; k < t.ground.trench.size(); ++k) {
      if (!t.ground.trench[k].allFinite()) excaplan::detail::raise("transfer: the ground's trench must be finite");
      if (k > 0 && !(t.ground.trench[k](0) < t.ground.trench[k - 1](0)))
        excaplan::detail::raise("transfer: the ground's trench must have decreasing x");
    }
  }
  if (!(o.min_duration > 0.0 && o.min_duration < o.max_duration && std::isfinite(o.max_duration)))
    excaplan::detail::raise("transfer: need 0 < min_duration < max_duration < infinity");
  const Linkage& linkage = model_.linkage();
  if (linkage.check_lengths(t.q_start, 1e-9) != LinkageStatus::ok)
    excaplan::detail::raise("transfer: the start q_L is outside the strokes or swing limits");
  if (linkage.check_lengths(t.q_end, 1e-9) != LinkageStatus::ok)
    excaplan::detail::raise("transfer: the end q_L is outside the strokes or swing limits");
  const Limits& lim = model_.limits();
  const double tol = 1e-9;
  const Eigen::Vector4d vmin = o.velocity_fraction * lim.velocity_min, vmax = o.velocity_fraction * lim.velocity_max;
  for (int i = 0; i < 4; ++i) {
    if (t.qdot_start(i) < vmin(i) - tol || t.qdot_start(i) > vmax(i) + tol)
      excaplan::detail::raise("transfer: the start velocity exceeds the velocity limits (coordinate " +
                              std::to_string(i) + ")");
    if (t.qdot_end(i) < vmin(i) - tol || t.qdot_end(i) > vmax(i) + tol)
      excaplan::detail::raise("transfer: the end velocity exceeds the velocity limits (coordinate " +
                              std::to_string(i) + ")");
  }
  if (o.flow_limits) {
    // The curve's first and last derivative control points are T q̇₀ and T q̇_T.
    const double bound = o.flow_fraction * (1.0 + 1e-9);
    if (pump_flow_ratio(lim, t.qdot_start) > bound)
      excaplan::detail::raise("transfer: the start velocity exceeds flow_fraction of the pump flow limits");
    if (pump_flow_ratio(lim, t.qdot_end) > bound)
      excaplan::detail::raise("transfer: the end velocity exceeds flow_fraction of the pump flow limits");
  }
  if (t.bound_bucket_angle) {
    if (!(t.theta_min < t.theta_max))
      excaplan::detail::raise("transfer: theta_min must be below theta_max");
    const double th0 = bucket_angle(t.q_start), th1 = bucket_angle(t.q_end), eps = 1e-7;
    if (th0 < t.theta_min - eps || th0 > t.theta_max + eps)
      excaplan::detail::raise("transfer: the start bucket angle " + std::to_string(th0) +
                              " violates eq. (9)'s bounds");
    if (th1 < t.theta_min - eps || th1 > t.theta_max + eps)
      excaplan::detail::raise("transfer: the end bucket angle " + std::to_string(th1) +
                              " violates eq. (9)'s bounds");
  }
}

EXCAPLAN_INLINE void TransferProblem::add_entry(int row, int col) {
  jac_rows_.push_back(row);
  jac_cols_.push_back(col);
}

EXCAPLAN_INLINE void TransferProblem::build_rows() {
  int r = 0;
  for (int i = 0; i < 4; ++i)
    for (bool upper : {true, false})
      if (!velocity_row_implied(i, upper)) velocity_sides_.push_back({i, upper});
  for (int k = 1; k <= kDegree - 2; ++k) {
    for (const VelocitySide& side : velocity_sides_) {
      const int i = side.coordinate;
      if (k + 1 <= kDegree - 2) add_entry(r, 4 * (k + 1 - 2) + i);
      if (k >= 2) add_entry(r, 4 * (k - 2) + i);
      add_entry(r, kT);
      ++r;
    }
  }
  velocity_rows_ = r;
  if (options_.force_limits) {
    for (int j = 0; j < options_.quadrature_nodes; ++j)
      for (int i = 0; i < 4; ++i, ++r)
        for (int col = 0; col < kVariables; ++col) add_entry(r, col);
    force_rows_ = r - velocity_rows_;
  }
  if (task_.bound_bucket_angle) {
    // θ(β_k) for the control points that move (eq. (9)): β₂…β₆ always, β₁ and β₇ only when
    // the pitch part of their boundary velocity is non-zero (otherwise they equal the fixed
    // end points and the row would be constant).
    const auto moves = [](const Eigen::Vector4d& v) { return v.tail<3>().cwiseAbs().maxCoeff() > 0.0; };
    for (int k = 1; k <= kDegree - 1; ++k) {
      if ((k == 1 && !moves(task_.qdot_start)) || (k == kDegree - 1 && !moves(task_.qdot_end))) continue;
      ThetaRow row;
      row.basis.setZero();
      row.basis(k) = 1.0;
      theta_rows_.push_back(row);
    }
    // Uniform samples: where the bound is active along an arc, the curve dips between two
    // samples by ≈ θ'' δ²/8 (δ the spacing): measured 1.7e-3 rad with 16 samples, 5e-4 with
    // the default 32, 1.3e-4 with 64 (tests/global/test_transfer_problem.cpp).
    for (int m = 1; m <= options_.theta_samples; ++m) {
      ThetaRow row;
      row.basis = TransferCurve::basis(double(m) / double(options_.theta_samples + 1));
      theta_rows_.push_back(row);
    }
    for (const ThetaRow& row : theta_rows_) {
      for (int k = 2; k <= kDegree - 2; ++k) {
        if (row.basis(k) == 0.0) continue;
        for (int i = 1; i < 4; ++i) add_entry(r, 4 * (k - 2) + i);
      }
      add_entry(r, kT);
      ++r;
    }
  }
  const int flow_begin = r;
  for (int k = 1; k <= kDegree - 2; ++k) {
    for (const PumpFlowPiece& piece : flow_pieces_) {
      for (int i = 0; i < 4; ++i) {
        if (piece.coefficients(i) == 0.0) continue;
        if (k + 1 <= kDegree - 2) add_entry(r, 4 * (k + 1 - 2) + i);
        if (k >= 2) add_entry(r, 4 * (k - 2) + i);
      }
      add_entry(r, kT);
      ++r;
    }
  }
  flow_rows_ = r - flow_begin;
  if (task_.ground.enabled) {
    const int n = options_.clearance_samples;
    // Uniform samples, and more within the gap next to the contact end: there the curve runs
    // fastest into the dig, past a wall the uniform samples straddle.
    std::vector<double> samples;
    for (int m = 1; m <= n; ++m) samples.push_back(double(m) / double(n + 1));
    const int nc = task_.ground.contact == GroundContact::none ? 0 : options_.clearance_contact_samples;
    for (int j = 1; j <= nc; ++j) {
      const double gap = double(j) / double((nc + 1) * (n + 1));
      samples.push_back(task_.ground.contact == GroundContact::start ? gap : 1.0 - gap);
    }
    for (const double s : samples) {
      ClearanceRow row;
      row.basis = TransferCurve::basis(s);
      const double from_contact = task_.ground.contact == GroundContact::start ? s
                                  : task_.ground.contact == GroundContact::end ? 1.0 - s
                                                                               : 1.0;
      row.margin = options_.clearance_margin * std::min(1.0, from_contact / options_.clearance_ramp);
      clearance_rows_.push_back(row);
      for (int p = 0; p < 2; ++p, ++r) {
        for (int k = 2; k <= kDegree - 2; ++k)
          for (int i = 0; i < 4; ++i) add_entry(r, 4 * (k - 2) + i);
        add_entry(r, kT);
      }
    }
  }
  rows_ = r;
}

}  // namespace excaplan::global
