#pragma once
/// @file dig_problem.hxx
/// @brief Definitions of dig_problem.hpp (included by it in header-only mode; compiled by
///        src/global/dig_problem.cpp into excaplan::compiled otherwise).

#include "excaplan/global/dig_problem.hpp"

#include "excaplan/env/excavation_volume.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <utility>
#include <vector>

namespace excaplan::global {

EXCAPLAN_INLINE DigProblem::DigProblem(const Model& model, const Terrain& terrain, double swing,
                                       const DigOptions& options)
    : model_(model), terrain_(terrain), swing_(swing), options_(options) {
  excaplan::detail::validate_dig_options(options_);
  terrain_.check();
  const Limits& lim = model_.limits();
  if (!std::isfinite(swing) || swing < lim.swing_angle_min || swing > lim.swing_angle_max)
    excaplan::detail::raise("dig: the swing angle " + excaplan::detail::format_number(swing) +
                  " rad lies outside the swing limits");
  n_ = options_.segments;
  N_ = n_ + 1;
  const Geometry& g = model_.geometry();
  bottom_length_ = (g.bucket_heel_in_bucket - Eigen::Vector2d(g.bucket_length, 0.0)).norm();
  clearance_distance_ = bottom_length_ * std::sin(options_.clearance_min);
  travel_scale_ = options_.w_d * double(n_);
  volume_max_ = model_.parameters().bucket_capacity.volume_max;
  if (std::isfinite(options_.max_rake)) {
    const auto pose = [&](double bucket_stroke, double& rho, double& theta) {
      Eigen::Vector4d q_L;
      q_L << swing_, 0.5 * (lim.cylinder_length_min.head<2>() + lim.cylinder_length_max.head<2>()), bucket_stroke;
      const Eigen::Vector4d q = model_.joint_angles(q_L);
      const ChainPose<double> p = chain_pose(g, q);
      rho = std::atan2(p.heel.y() - p.tip.y(), p.heel.x() - p.tip.x());
      theta = model_.tip_pose(q)(2);
    };
    const double lo = lim.cylinder_length_min(2), hi = lim.cylinder_length_max(2);
    double rho_a, theta_a, rho_b, theta_b;
    pose(lo + 0.45 * (hi - lo), rho_a, theta_a);
    pose(lo + 0.55 * (hi - lo), rho_b, theta_b);
    rake_slope_ = (rho_b - rho_a) / (theta_b - theta_a) < 0.0 ? -1.0 : 1.0;
    rake_theta_ = theta_a + (options_.max_rake - rho_a) / rake_slope_;
  }
  build_rows();
  waypoints_.resize(size_t(N_));
  cached_x_ = Eigen::VectorXd::Constant(num_variables(), std::numeric_limits<double>::quiet_NaN());
  xs_.resize(N_);
  zs_.resize(N_);
  gx_.resize(N_);
  gz_.resize(N_);
  hy_.resize(kF * N_, kF * N_);
  ybar_.resize(kF * N_);
  hl_.resize(3 * N_, 3 * N_);
  x0_ = Eigen::VectorXd::Zero(num_variables());
  const Eigen::Vector3d mid = 0.5 * (lim.cylinder_length_min + lim.cylinder_length_max);
  for (int k = 0; k < N_; ++k) x0_.segment<3>(3 * k) = mid;
}

EXCAPLAN_INLINE bool DigProblem::waypoints(const Eigen::Ref<const Eigen::VectorXd>& x,
                                           std::vector<DigWaypoint>& out) {
  if (!update(x)) return false;
  out = waypoints_;
  return true;
}

EXCAPLAN_INLINE double DigProblem::swept_volume(const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (!update(x)) return std::numeric_limits<double>::quiet_NaN();
  return model_.geometry().bucket_width * swept_area(terrain_.surface, xs_, zs_);
}

EXCAPLAN_INLINE double DigProblem::capacity(const Eigen::Ref<const Eigen::VectorXd>& x) {
  if (!update(x)) return std::numeric_limits<double>::quiet_NaN();
  return bucket_capacity(model_.parameters().bucket_capacity,
                         waypoints_[size_t(n_)].y(DigWaypoint::kTheta));
}

EXCAPLAN_INLINE double DigProblem::travel(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  double t = 0.0;
  for (int k = 1; k < N_; ++k) {
    const Eigen::Vector3d d = x.segment<3>(3 * k) - x.segment<3>(3 * (k - 1));
    t += d.cwiseProduct(d).dot(options_.W_diag);
  }
  return double(n_) * t;
}

EXCAPLAN_INLINE std::array<double, kDigConstraintFamilies> DigProblem::family_violations(
    const Eigen::Ref<const Eigen::VectorXd>& x) {
  std::array<double, kDigConstraintFamilies> v;
  v.fill(nlp::infinity);
  Eigen::VectorXd g(num_constraints()), gl(num_constraints()), gu(num_constraints());
  Eigen::VectorXd xl(num_variables()), xu(num_variables());
  bounds(xl, xu, gl, gu);
  if (!constraints(x, g)) return v;
  for (int f = 0; f < kDigConstraintFamilies; ++f) {
    double worst = 0.0;
    for (int r = family_offset_[size_t(f)]; r < family_offset_[size_t(f) + 1]; ++r)
      worst = std::max(worst, std::max(gl(r) - g(r), g(r) - gu(r)));
    v[size_t(f)] = worst;
  }
  return v;
}

EXCAPLAN_INLINE void DigProblem::bounds(Eigen::Ref<Eigen::VectorXd> x_lower, Eigen::Ref<Eigen::VectorXd> x_upper,
                                        Eigen::Ref<Eigen::VectorXd> g_lower,
                                        Eigen::Ref<Eigen::VectorXd> g_upper) const {
  const Limits& lim = model_.limits();
  for (int k = 0; k < N_; ++k) {
    x_lower.segment<3>(3 * k) = lim.cylinder_length_min;
    x_upper.segment<3>(3 * k) = lim.cylinder_length_max;
  }
  x_lower(volume_index()) = 0.0;
  x_upper(volume_index()) = nlp::infinity;
  const double inf = nlp::infinity;
  for (int r = 0; r < num_constraints(); ++r) {
    double lo = 0.0, hi = inf;
    switch (rows_[size_t(r)].family) {
      case DigConstraint::surface_ends: hi = 0.0; break;
      case DigConstraint::region:
        if (rows_[size_t(r)].k == 0) {
          lo = -inf;
          hi = terrain_.x_max;
        } else {
          lo = terrain_.x_min;
        }
        break;
      case DigConstraint::x_decreasing:
        lo = -inf;
        hi = -options_.min_advance;
        break;
      case DigConstraint::theta_max:
        lo = -inf;
        hi = M_PI;
        break;
      case DigConstraint::rake_max:
        (rake_slope_ < 0.0 ? lo : hi) = rake_theta_;
        if (rake_slope_ > 0.0) lo = -inf;
        break;
      case DigConstraint::step_length:
        lo = -inf;
        hi = options_.max_step * options_.max_step;
        break;
      default: break;
    }
    g_lower(r) = lo;
    g_upper(r) = hi;
  }
}

EXCAPLAN_INLINE bool DigProblem::objective(const Eigen::Ref<const Eigen::VectorXd>& x, double& f) {
  f = options_.w_d * travel(x) - options_.w_v * (x(volume_index()) - volume_max_);
  return std::isfinite(f);
}

EXCAPLAN_INLINE double DigProblem::cost(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  return options_.w_d * travel(x) - options_.w_v * x(volume_index());
}

EXCAPLAN_INLINE bool DigProblem::gradient(const Eigen::Ref<const Eigen::VectorXd>& x,
                                          Eigen::Ref<Eigen::VectorXd> grad) {
  grad.setZero();
  const Eigen::Vector3d c = 2.0 * travel_scale_ * options_.W_diag;
  for (int k = 1; k < N_; ++k) {
    const Eigen::Vector3d d = c.cwiseProduct(x.segment<3>(3 * k) - x.segment<3>(3 * (k - 1)));
    grad.segment<3>(3 * k) += d;
    grad.segment<3>(3 * (k - 1)) -= d;
  }
  grad(volume_index()) = -options_.w_v;
  return true;
}

EXCAPLAN_INLINE bool DigProblem::constraints(const Eigen::Ref<const Eigen::VectorXd>& x,
                                             Eigen::Ref<Eigen::VectorXd> g) {
  if (!update(x)) return false;
  RowTerms t;
  for (int r = 0; r < num_constraints(); ++r) {
    if (rows_[size_t(r)].family == DigConstraint::swept_volume) {
      g(r) = model_.geometry().bucket_width * swept_area(terrain_.surface, xs_, zs_) - x(volume_index());
      continue;
    }
    evaluate_row(r, 0, x, t);
    g(r) = t.value;
  }
  return true;
}

EXCAPLAN_INLINE void DigProblem::jacobian_structure(Eigen::Ref<Eigen::VectorXi> rows,
                                                    Eigen::Ref<Eigen::VectorXi> cols) const {
  int e = 0;
  for (int r = 0; r < num_constraints(); ++r) {
    const RowInfo& info = rows_[size_t(r)];
    for (int i = 0; i < info.num_waypoints; ++i) {
      const int k = row_waypoint(r, i);
      for (int c = 0; c < 3; ++c, ++e) {
        rows(e) = r;
        cols(e) = 3 * k + c;
      }
    }
    if (info.uses_volume) {
      rows(e) = r;
      cols(e) = volume_index();
      ++e;
    }
  }
}

EXCAPLAN_INLINE bool DigProblem::jacobian_values(const Eigen::Ref<const Eigen::VectorXd>& x,
                                                 Eigen::Ref<Eigen::VectorXd> values) {
  if (!update(x)) return false;
  RowTerms t;
  const double width = model_.geometry().bucket_width;
  for (int r = 0; r < num_constraints(); ++r) {
    const RowInfo& info = rows_[size_t(r)];
    int e = info.nonzero_offset;
    if (info.family == DigConstraint::swept_volume) {
      swept_area_with_gradient(terrain_.surface, xs_, zs_, gx_, gz_);
      for (int k = 0; k < N_; ++k) {
        const auto& J = waypoints_[size_t(k)].jacobian;
        values.segment<3>(e + 3 * k) =
            width * (gx_(k) * J.row(DigWaypoint::kTipX) + gz_(k) * J.row(DigWaypoint::kTipZ)).transpose();
      }
      values(e + 3 * N_) = -1.0;
      continue;
    }
    evaluate_row(r, 1, x, t);
    for (int i = 0; i < info.num_waypoints; ++i) {
      const int k = row_waypoint(r, i);
      Eigen::RowVector3d v = Eigen::RowVector3d::Zero();
      for (int s = 0; s < t.slots; ++s)
        if (t.waypoint[size_t(s)] == k)
          v += t.gradient(s) * waypoints_[size_t(k)].jacobian.row(t.feature[size_t(s)]);
      values.segment<3>(e + 3 * i) = v.transpose();
    }
    if (info.uses_volume) values(e + 3 * info.num_waypoints) = t.volume_coefficient;
  }
  return true;
}

EXCAPLAN_INLINE void DigProblem::hessian_structure(Eigen::Ref<Eigen::VectorXi> rows,
                                                   Eigen::Ref<Eigen::VectorXi> cols) const {
  const int m = 3 * N_;
  for (int c = 0, e = 0; c < m; ++c) {
    for (int r = c; r < m; ++r, ++e) {
      rows(e) = r;
      cols(e) = c;
    }
  }
}

EXCAPLAN_INLINE bool DigProblem::hessian_values(const Eigen::Ref<const Eigen::VectorXd>& x, double objective_factor,
                                                const Eigen::Ref<const Eigen::VectorXd>& lambda,
                                                Eigen::Ref<Eigen::VectorXd> values) {
  if (!update(x)) return false;
  hy_.setZero();
  ybar_.setZero();
  RowTerms t;
  for (int r = 0; r < num_constraints(); ++r) {
    const double l = lambda(r);
    if (l == 0.0) continue;
    if (rows_[size_t(r)].family == DigConstraint::swept_volume) {
      add_swept_hessian(l);
      continue;
    }
    evaluate_row(r, 2, x, t);
    for (int s = 0; s < t.slots; ++s) {
      const int is = kF * t.waypoint[size_t(s)] + t.feature[size_t(s)];
      ybar_(is) += l * t.gradient(s);
      for (int q = 0; q < t.slots; ++q)
        hy_(is, kF * t.waypoint[size_t(q)] + t.feature[size_t(q)]) += l * t.hessian(s, q);
    }
  }
  // Chain rule: ∇²_L = J_Yᵀ ∇²_Y J_Y + Σ_m ȳ_m ∇²y_m (J_Y block diagonal).
  for (int k = 0; k < N_; ++k) {
    const auto& Jk = waypoints_[size_t(k)].jacobian;
    for (int l = 0; l <= k; ++l) {
      const auto& Jl = waypoints_[size_t(l)].jacobian;
      const Eigen::Matrix<double, kF, kF> block = hy_.block<kF, kF>(kF * k, kF * l);
      hl_.block<3, 3>(3 * k, 3 * l).noalias() = Jk.transpose() * block * Jl;
    }
    Eigen::Matrix3d inner = Eigen::Matrix3d::Zero();
    for (int m = 0; m < kF; ++m) inner += ybar_(kF * k + m) * waypoints_[size_t(k)].hessian[size_t(m)];
    hl_.block<3, 3>(3 * k, 3 * k) += inner;
  }
  // Objective: σ · w_d n₂ Σ ΔLᵀ W ΔL.
  const Eigen::Matrix3d W2 = (2.0 * objective_factor * travel_scale_) * options_.W_diag.asDiagonal().toDenseMatrix();
  for (int k = 1; k < N_; ++k) {
    hl_.block<3, 3>(3 * k, 3 * k) += W2;
    hl_.block<3, 3>(3 * (k - 1), 3 * (k - 1)) += W2;
    hl_.block<3, 3>(3 * k, 3 * (k - 1)) -= W2;
  }
  const int m = 3 * N_;
  for (int c = 0, e = 0; c < m; ++c) {
    for (int r = c; r < m; ++r, ++e) values(e) = hl_(r, c);
  }
  return true;
}

EXCAPLAN_INLINE void DigProblem::build_rows() {
  rows_.clear();
  family_offset_.fill(0);
  auto add = [&](DigConstraint f, int k, int j, std::initializer_list<int> wps, bool volume) {
    RowInfo info;
    info.family = f;
    info.k = k;
    info.j = j;
    for (int w : wps) {
      bool seen = false;
      for (int i = 0; i < info.num_waypoints; ++i) seen = seen || info.waypoint[i] == w;
      if (!seen) info.waypoint[info.num_waypoints++] = w;
    }
    info.uses_volume = volume;
    rows_.push_back(info);
  };
  auto family = [&](DigConstraint f) { family_offset_[size_t(f)] = int(rows_.size()); };
  family(DigConstraint::surface_ends);
  add(DigConstraint::surface_ends, 0, 0, {0}, false);
  add(DigConstraint::surface_ends, n_, 0, {n_}, false);
  family(DigConstraint::below_surface);
  for (int k = 1; k < n_; ++k) add(DigConstraint::below_surface, k, 0, {k}, false);
  family(DigConstraint::above_target);
  for (int k = 1; k < n_; ++k) add(DigConstraint::above_target, k, 0, {k}, false);
  family(DigConstraint::region);
  add(DigConstraint::region, 0, 0, {0}, false);
  add(DigConstraint::region, n_, 0, {n_}, false);
  family(DigConstraint::x_decreasing);
  for (int k = 1; k <= n_; ++k) add(DigConstraint::x_decreasing, k, 0, {k - 1, k}, false);
  family(DigConstraint::theta_nondecreasing);
  for (int k = 1; k <= n_; ++k) add(DigConstraint::theta_nondecreasing, k, 0, {k - 1, k}, false);
  family(DigConstraint::theta_max);
  add(DigConstraint::theta_max, n_, 0, {n_}, false);
  family(DigConstraint::rake_max);
  if (std::isfinite(options_.max_rake)) {
    const int k = rake_slope_ < 0.0 ? 0 : n_;
    add(DigConstraint::rake_max, k, 0, {k}, false);
  }
  family(DigConstraint::step_length);
  if (std::isfinite(options_.max_step))
    for (int k = 1; k <= n_; ++k) add(DigConstraint::step_length, k, 0, {k - 1, k}, false);
  family(DigConstraint::clearance);
  for (int k = 0; k < n_; ++k) add(DigConstraint::clearance, k, 0, {k, k + 1}, false);
  family(DigConstraint::heel);
  for (int k = 1; k <= n_; ++k)
    for (int j = options_.heel_lines > 0 ? std::max(1, k - options_.heel_lines + 1) : 1; j <= k; ++j)
      add(DigConstraint::heel, k, j, {k, j - 1, j}, false);
  family(DigConstraint::entry_heel);
  if (options_.entry_heel) add(DigConstraint::entry_heel, 0, 0, {0}, false);
  family(DigConstraint::swept_volume);
  {
    RowInfo info;
    info.family = DigConstraint::swept_volume;
    info.num_waypoints = N_;
    info.uses_volume = true;
    rows_.push_back(info);
  }
  family(DigConstraint::capacity);
  add(DigConstraint::capacity, n_, 0, {n_}, true);
  family_offset_[size_t(kDigConstraintFamilies)] = int(rows_.size());
  int e = 0;
  for (RowInfo& info : rows_) {
    info.nonzero_offset = e;
    e += 3 * info.num_waypoints + (info.uses_volume ? 1 : 0);
  }
  jacobian_nonzeros_ = e;
}

EXCAPLAN_INLINE bool DigProblem::update(const Eigen::Ref<const Eigen::VectorXd>& x) {
  const int nv = num_variables();
  if (cache_valid_ && std::memcmp(cached_x_.data(), x.data(), sizeof(double) * size_t(nv)) == 0)
    return cache_ok_;
  cached_x_ = x;
  cache_valid_ = true;
  cache_ok_ = true;
  for (int k = 0; k < N_; ++k) {
    cache_ok_ = cache_ok_ && evaluate_dig_waypoint(model_, swing_, x.segment<3>(3 * k), waypoints_[size_t(k)]);
    xs_(k) = waypoints_[size_t(k)].y(DigWaypoint::kTipX);
    zs_(k) = waypoints_[size_t(k)].y(DigWaypoint::kTipZ);
  }
  return cache_ok_;
}

EXCAPLAN_INLINE void DigProblem::evaluate_row(int r, int order, const Eigen::Ref<const Eigen::VectorXd>& x,
                                              RowTerms& t) const {
  const RowInfo& info = rows_[size_t(r)];
  t.start(order);
  const int k = info.k;
  const auto& yk = waypoints_[size_t(k)].y;
  // sign · (z − curve(x)) of waypoint k's feature point (x, z): tip or heel against the surface
  // or the target.
  const auto height_row = [&](const TerrainCurve& curve, int fx, int fz, double sign) {
    const double xv = yk(fx);
    t.value = sign * (yk(fz) - curve.value(xv));
    const int a = t.add(k, fx), b = t.add(k, fz);
    if (order >= 1) {
      t.gradient(a) = -sign * curve.derivative(xv);
      t.gradient(b) = sign;
    }
    if (order >= 2) t.hessian(a, a) = -sign * curve.second_derivative(xv);
  };
  switch (info.family) {
    case DigConstraint::surface_ends:
    case DigConstraint::below_surface:
      height_row(terrain_.surface, DigWaypoint::kTipX, DigWaypoint::kTipZ, -1.0);
      break;
    case DigConstraint::entry_heel:
      height_row(terrain_.surface, DigWaypoint::kHeelX, DigWaypoint::kHeelZ, 1.0);
      break;
    case DigConstraint::above_target:
      height_row(terrain_.target, DigWaypoint::kTipX, DigWaypoint::kTipZ, 1.0);
      break;
    case DigConstraint::region: {
      t.value = yk(DigWaypoint::kTipX);
      const int a = t.add(k, DigWaypoint::kTipX);
      if (order >= 1) t.gradient(a) = 1.0;
      break;
    }
    case DigConstraint::x_decreasing:
    case DigConstraint::theta_nondecreasing: {
      const int f = info.family == DigConstraint::x_decreasing ? int(DigWaypoint::kTipX)
                                                               : int(DigWaypoint::kTheta);
      t.value = yk(f) - waypoints_[size_t(k - 1)].y(f);
      const int a = t.add(k, f), b = t.add(k - 1, f);
      if (order >= 1) {
        t.gradient(a) = 1.0;
        t.gradient(b) = -1.0;
      }
      break;
    }
    case DigConstraint::theta_max:
    case DigConstraint::rake_max: {
      t.value = yk(DigWaypoint::kTheta);
      const int a = t.add(k, DigWaypoint::kTheta);
      if (order >= 1) t.gradient(a) = 1.0;
      break;
    }
    case DigConstraint::step_length: {
      const auto& yp = waypoints_[size_t(k - 1)].y;
      const double dx = yk(DigWaypoint::kTipX) - yp(DigWaypoint::kTipX);
      const double dz = yk(DigWaypoint::kTipZ) - yp(DigWaypoint::kTipZ);
      t.value = dx * dx + dz * dz;
      const int a = t.add(k, DigWaypoint::kTipX), b = t.add(k - 1, DigWaypoint::kTipX);
      const int c = t.add(k, DigWaypoint::kTipZ), d = t.add(k - 1, DigWaypoint::kTipZ);
      if (order >= 1) {
        t.gradient(a) = 2.0 * dx;
        t.gradient(b) = -2.0 * dx;
        t.gradient(c) = 2.0 * dz;
        t.gradient(d) = -2.0 * dz;
      }
      if (order >= 2) {
        for (const auto& [i, j] : {std::pair{a, b}, std::pair{c, d}}) {
          t.hessian(i, i) = t.hessian(j, j) = 2.0;
          t.hessian(i, j) = t.hessian(j, i) = -2.0;
        }
      }
      break;
    }
    case DigConstraint::clearance:
    case DigConstraint::heel: {
      // Heel of waypoint k against the line a → b (clearance: s ≥ ℓ sin α_min).
      const bool clear = info.family == DigConstraint::clearance;
      const int wa = clear ? k : info.j - 1, wb = clear ? k + 1 : info.j;
      LineClearance sd;
      line_clearance(waypoints_[size_t(k)].heel(), waypoints_[size_t(wa)].tip(),
                     waypoints_[size_t(wb)].tip(), clear ? clearance_distance_ : 0.0, order, sd);
      t.value = sd.value;
      t.add(k, DigWaypoint::kHeelX);
      t.add(k, DigWaypoint::kHeelZ);
      t.add(wa, DigWaypoint::kTipX);
      t.add(wa, DigWaypoint::kTipZ);
      t.add(wb, DigWaypoint::kTipX);
      t.add(wb, DigWaypoint::kTipZ);
      if (order >= 1) t.gradient = sd.gradient;
      if (order >= 2) t.hessian = sd.hessian;
      break;
    }
    case DigConstraint::capacity: {
      const BucketCapacity& c = model_.parameters().bucket_capacity;
      const double th = yk(DigWaypoint::kTheta);
      t.value = bucket_capacity(c, th) - x(volume_index());
      t.volume_coefficient = -1.0;
      const int a = t.add(k, DigWaypoint::kTheta);
      if (order >= 1) t.gradient(a) = bucket_capacity_derivative(c, th);
      if (order >= 2) {
        // V_max s''(u)/span², s'' = 6 − 12u on (0, 1), zero where s is clamped.
        const double span = c.theta_full - c.theta_empty;
        const double u = (th - c.theta_empty) / span;
        t.hessian(a, a) = (u > 0.0 && u < 1.0) ? c.volume_max * (6.0 - 12.0 * u) / (span * span) : 0.0;
      }
      break;
    }
    case DigConstraint::swept_volume: break;  // handled by the callers (all waypoints)
  }
}

EXCAPLAN_INLINE void DigProblem::add_swept_hessian(double lambda) {
  const double w = lambda * model_.geometry().bucket_width;
  swept_area_with_gradient(terrain_.surface, xs_, zs_, gx_, gz_);
  auto ix = [](int k) { return kF * k + DigWaypoint::kTipX; };
  auto iz = [](int k) { return kF * k + DigWaypoint::kTipZ; };
  for (int k = 0; k < N_; ++k) {
    ybar_(ix(k)) += w * gx_(k);
    ybar_(iz(k)) += w * gz_(k);
  }
  hy_(ix(0), ix(0)) += w * terrain_.surface.derivative(xs_(0));
  hy_(ix(n_), ix(n_)) -= w * terrain_.surface.derivative(xs_(n_));
  // A contains −½(z_k + z_{k−1})(x_{k−1} − x_k) per segment.
  auto sym = [&](int a, int b, double v) {
    hy_(a, b) += v;
    hy_(b, a) += v;
  };
  for (int k = 1; k < N_; ++k) {
    sym(iz(k), ix(k - 1), -0.5 * w);
    sym(iz(k), ix(k), 0.5 * w);
    sym(iz(k - 1), ix(k - 1), -0.5 * w);
    sym(iz(k - 1), ix(k), 0.5 * w);
  }
}

}  // namespace excaplan::global
