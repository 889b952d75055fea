#pragma once
/// @file feasibility_filter.hxx
/// @brief Definitions of feasibility_filter.hpp: included by it in header-only mode, compiled into
///        excaplan::compiled by src/local/feasibility_filter.cpp otherwise.

#include "excaplan/local/feasibility_filter.hpp"
#include "excaplan/detail/cholesky.hpp"

namespace excaplan::local {

EXCAPLAN_INLINE double FeasibilityFilter::violation(const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& v) const noexcept {
  double worst = 0.0;
  for (int i = 0; i < kFixedRows; ++i) {
    Row r;
    fixed_row(i, x, M, h, r);
    worst = std::max(worst, r.a.dot(v) - r.b);
  }
  for (int p = 0; p < 2; ++p) {
    Row r;
    flow_row(p, pattern_at(x, v, p), x, r);
    worst = std::max(worst, r.a.dot(v) - r.b);
  }
  return worst;
}

EXCAPLAN_INLINE auto FeasibilityFilter::project(const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& v_des, Eigen::Vector4d& v, double tolerance) const noexcept -> StageResult {
  StageResult res;
  v = v_des;
  Eigen::Matrix4d Winv;
  if (!excaplan::detail::spd_inverse(M, Winv) || !excaplan::detail::all_finite(v_des)) {
    res.feasible = false;
    res.violation = violation(x, M, h, v);
    return res;
  }

  // Active set: ids of the rows (see row()) and their normals and multipliers.
  int active[4];
  Eigen::Matrix4d N;  // columns: normals of the active rows
  double u[5];        // multipliers of the active rows (+ the one being added)
  int q = 0;
  Eigen::Vector4d best = v;
  double best_violation = std::numeric_limits<double>::infinity();

  for (int pass = 0; pass < kMaxPasses; ++pass) {
    // Step 1: the most violated row at v.
    Row r;
    int p = -1;
    double worst = tolerance;
    for (int id = 0; id < kFixedRows + 2; ++id) {
      Row ri;
      row(id, x, M, h, v, ri);
      const double s = ri.a.dot(v) - ri.b;
      if (s > worst && !is_active(ri.id, active, q)) {
        worst = s;
        p = id;
        r = ri;
      }
    }
    const double current = std::max(0.0, worst == tolerance ? 0.0 : worst);
    if (current < best_violation) {
      best_violation = current;
      best = v;
    }
    if (p < 0) break;  // feasible: v is the projection
    res.passes = pass + 1;

    // Step 2: move along the primal direction z and the dual direction r until row p is
    // satisfied with equality, or an active multiplier reaches zero (that row is dropped).
    u[q] = 0.0;
    bool added = false;
    for (int inner = 0; inner < kMaxPasses && !added; ++inner) {
      Eigen::Vector4d z;
      double rdual[4];
      directions(Winv, N, q, r.a, z, rdual);
      double t1 = std::numeric_limits<double>::infinity();
      int drop = -1;
      for (int j = 0; j < q; ++j) {
        if (rdual[j] > 0.0 && u[j] / rdual[j] < t1) {
          t1 = u[j] / rdual[j];
          drop = j;
        }
      }
      const double zn = z.dot(r.a);
      const double s = r.a.dot(v) - r.b;  // > 0: violated
      const double t2 = zn > 1e-14 * r.a.squaredNorm() * Winv.norm() ? s / zn
                                                                      : std::numeric_limits<double>::infinity();
      const double t = std::min(t1, t2);
      if (!std::isfinite(t)) {  // no direction reduces the violation: the polytope is empty
        res.feasible = false;
        finish(res, best, best_violation, v_des, v, x, M, h);
        return res;
      }
      if (std::isfinite(t2)) v -= t * z;
      for (int j = 0; j < q; ++j) u[j] -= t * rdual[j];
      u[q] += t;
      if (t == t2) {
        if (q == 4) break;  // cannot happen for independent normals; guards degeneracy
        active[q] = r.id;
        N.col(q) = r.a;
        ++q;
        added = true;
      } else {
        // Row `drop` leaves the active set; row p stays the one being added.
        for (int j = drop; j + 1 < q; ++j) {
          active[j] = active[j + 1];
          N.col(j) = N.col(j + 1);
          u[j] = u[j + 1];
        }
        --q;
        u[q] = u[q + 1];
      }
    }
    if (!added) {
      res.feasible = false;
      finish(res, best, best_violation, v_des, v, x, M, h);
      return res;
    }
    // The active rows of flow patterns are frozen; if the sign pattern at v moved on, the
    // next pass adds the new pattern's row (the old one remains valid: flows are a max).
  }
  finish(res, best, best_violation, v_des, v, x, M, h);
  return res;
}

EXCAPLAN_INLINE bool FeasibilityFilter::is_active(int id, const int* active, int q) noexcept {
  for (int j = 0; j < q; ++j)
    if (active[j] == id) return true;
  return false;
}

EXCAPLAN_INLINE void FeasibilityFilter::row(int id, const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, const Eigen::Vector4d& v, Row& r) const noexcept {
  if (id < kFixedRows) {
    fixed_row(id, x, M, h, r);
    return;
  }
  const int pump = id - kFixedRows;
  flow_row(pump, pattern_at(x, v, pump), x, r);
}

EXCAPLAN_INLINE void FeasibilityFilter::fixed_row(int id, const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h, Row& r) const noexcept {
  const Limits& l = c_->limits();
  r.id = id;
  if (id < 4) {  // (u_j - u_max_j) / |u_max_j| <= 0
    const double s = 1.0 / std::abs(l.force_max(id));
    r.a = s * M.row(id).transpose();
    r.b = s * (l.force_max(id) - h(id));
  } else if (id < 8) {  // (u_min_j - u_j) / |u_min_j| <= 0
    const int j = id - 4;
    const double s = 1.0 / std::abs(l.force_min(j));
    r.a = -s * M.row(j).transpose();
    r.b = s * (h(j) - l.force_min(j));
  } else if (id == 8) {  // (qdot^T u - p_max) / p_max <= 0
    const Eigen::Vector4d qdot = x.tail<4>();
    const double s = 1.0 / l.power_max;
    r.a = s * (M.transpose() * qdot);
    r.b = s * (l.power_max - qdot.dot(h));
  } else {  // strokes of q_{k+1} = q + dt qdot + dt^2/2 v, boom..bucket (coordinates 1..3)
    const bool upper = id < 12;
    const int j = (upper ? id - 9 : id - 12) + 1;
    const double range = l.cylinder_length_max(j - 1) - l.cylinder_length_min(j - 1);
    const double q_free = x(j) + dt_ * x(4 + j);  // q_{k+1} at v = 0
    const double g = 0.5 * dt_ * dt_ / range;
    r.a.setZero();
    if (upper) {
      r.a(j) = g;
      r.b = (l.cylinder_length_max(j - 1) - q_free) / range;
    } else {
      r.a(j) = -g;
      r.b = (q_free - l.cylinder_length_min(j - 1)) / range;
    }
  }
}

EXCAPLAN_INLINE int FeasibilityFilter::pattern_at(const Vector8d& x, const Eigen::Vector4d& v, int /*pump*/) const noexcept {
  int bits = 0;
  for (int j = 0; j < 4; ++j)
    if (x(4 + j) + dt_ * v(j) > 0.0) bits |= 1 << j;
  return bits;
}

EXCAPLAN_INLINE void FeasibilityFilter::flow_row(int p, int bits, const Vector8d& x, Row& r) const noexcept {
  const Limits& l = c_->limits();
  Eigen::Vector4d coef;
  for (int j = 0; j < 4; ++j)
    coef(j) = (bits >> j) & 1 ? l.pump_area_extend(p, j) : -l.pump_area_retract(p, j);
  // Coordinates the pump does not serve do not distinguish patterns.
  int key = 0;
  for (int j = 0; j < 4; ++j)
    if (((bits >> j) & 1) && (l.pump_area_extend(p, j) != 0.0 || l.pump_area_retract(p, j) != 0.0)) key |= 1 << j;
  const double s = 1.0 / l.pump_flow_max(p);
  r.id = kFixedRows + 16 * p + key;
  r.a = (s * dt_) * coef;
  r.b = 1.0 - s * coef.dot(x.tail<4>());
}

EXCAPLAN_INLINE void FeasibilityFilter::directions(const Eigen::Matrix4d& Winv, const Eigen::Matrix4d& N, int q, const Eigen::Vector4d& n, Eigen::Vector4d& z, double* rdual) noexcept {
  const Eigen::Vector4d wn = Winv * n;
  if (q == 0) {
    z = wn;
    return;
  }
  using Small = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 4, 4>;
  using SmallVec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 4, 1>;
  const auto Nq = N.leftCols(q);
  const Small WN = Winv.lazyProduct(Nq);
  const Small S = Nq.transpose().lazyProduct(WN);
  const SmallVec rhs = Nq.transpose().lazyProduct(wn);
  // The active normals are kept independent, so S is positive definite; a step along the
  // primal direction alone is what a degenerate S leaves.
  SmallVec r = SmallVec::Zero(q);
  if (!excaplan::detail::spd_solve(S, rhs, r)) r.setZero();
  for (int j = 0; j < q; ++j) rdual[j] = r(j);
  z = wn - Winv * (Nq * r);
}

EXCAPLAN_INLINE void FeasibilityFilter::finish(StageResult& res, const Eigen::Vector4d& best, double best_violation, const Eigen::Vector4d& v_des, Eigen::Vector4d& v, const Vector8d& x, const Eigen::Matrix4d& M, const Eigen::Vector4d& h) const noexcept {
  double now = violation(x, M, h, v);
  if (!(now <= best_violation)) {  // also NaN
    v = best;
    now = violation(x, M, h, v);
  }
  res.violation = now;
  res.changed = v != v_des;
}

}  // namespace excaplan::local
