#pragma once
/// @file waypoint_timing.hpp
/// @brief Timing of the phase-2 waypoints L_0 … L_n (docs/design.md,
///        Phase-2 timing): segment durations from the velocity limits and a digging-speed factor,
///        then a C² cubic spline in time through the waypoints with prescribed end velocities,
///        so that phase 1 ends and phase 3 starts with matching position and velocity.
///
/// Timing rule. Segment k (from waypoint k−1 to k) lasts
///   h_k = max(min_segment_duration, max_i |Δq_i| / (speed_factor · v_i), max_p f_p(Δq) / (flow_factor · f_max,p)),
/// v_i = velocity_max_i if coordinate i extends, −velocity_min_i if it retracts: the slowest
/// cylinder at speed_factor of its limit sets the pace (digging is slower than free motion:
/// the soil resists, and the local planner needs room to react), unless the pumps (eq. (10d),
/// model/pump_flow.hpp; f_p is positively homogeneous, so f_p(Δq/h) = f_p(Δq)/h) cannot feed
/// that: the boom and the arm share pump 2, and the arm alone at half its speed limit takes
/// 93 % of it. The spline through the timed waypoints can overshoot the segment speeds between
/// knots; all durations are then stretched by the same factor until the spline's exact
/// velocity maximum (per segment, the vertex of the quadratic q̇) is within speed_factor of
/// the limits and its exact flow maximum within flow_factor of the pump limits, or within
/// what the prescribed end velocities need where they are faster than that.

#include "excaplan/common.hpp"
#include "excaplan/model/machine_parameters.hpp"
#include "excaplan/model/pump_flow.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

namespace excaplan {

namespace detail {
/// max_i |v_i| / limit_i with limit_i = v_max_i for v_i > 0, −v_min_i otherwise.
inline double velocity_ratio(const Eigen::Vector4d& v, const Eigen::Vector4d& v_min,
                             const Eigen::Vector4d& v_max) noexcept {
  double m = 0.0;
  for (int i = 0; i < 4; ++i) m = std::max(m, v(i) > 0.0 ? v(i) / v_max(i) : v(i) / v_min(i));
  return m;
}
}  // namespace detail

/// @brief A cubic spline q(t) in R⁴ through knots (t_k, q_k), k = 0…n: C² with prescribed
///        velocities at both ends (clamped spline) or zero acceleration there (natural spline),
///        or C¹ and shape-preserving with prescribed end velocities (monotone()). Piecewise
///        cubic Hermite; the C² knot velocities are solved from C² continuity (tridiagonal
///        system). Evaluation is noexcept and allocation-free; t is clamped to
///        [t_0, t_n] (position, velocity and acceleration of the nearest end).
class CubicSpline4 {
 public:
  /// @brief An empty spline (evaluates to zero).
  CubicSpline4() = default;

  /// @brief The clamped spline with q̇(t_0) = v_start and q̇(t_n) = v_end.
  /// @throws excaplan::invalid_argument unless ≥ 2 knots, strictly increasing finite times,
  ///         finite points and velocities.
  static CubicSpline4 clamped(std::vector<double> times, std::vector<Eigen::Vector4d> points,
                              const Eigen::Vector4d& v_start, const Eigen::Vector4d& v_end) {
    CubicSpline4 s(std::move(times), std::move(points));
    if (!v_start.allFinite() || !v_end.allFinite()) detail::raise("CubicSpline4: end velocities must be finite");
    s.solve(&v_start, &v_end);
    return s;
  }

  /// @brief The C¹ shape-preserving spline with q̇(t_0) = v_start and q̇(t_n) = v_end: the
  ///        interior knot velocities by the Fritsch–Butland rule per coordinate (zero where a
  ///        coordinate turns, a weighted harmonic mean of the two slopes otherwise), so that no
  ///        coordinate overshoots its knots. Pass planning times its digs with it: the C² spline
  ///        bends past a corner of the path, below the pass's floor (docs/excavation.md).
  /// @throws as clamped().
  static CubicSpline4 monotone(std::vector<double> times, std::vector<Eigen::Vector4d> points,
                               const Eigen::Vector4d& v_start, const Eigen::Vector4d& v_end) {
    CubicSpline4 s(std::move(times), std::move(points));
    if (!v_start.allFinite() || !v_end.allFinite()) detail::raise("CubicSpline4: end velocities must be finite");
    s.shape_preserving_ = true;
    s.solve_monotone(v_start, v_end);
    return s;
  }

  /// @brief The natural spline (q̈ = 0 at both ends). @throws as clamped().
  static CubicSpline4 natural(std::vector<double> times, std::vector<Eigen::Vector4d> points) {
    CubicSpline4 s(std::move(times), std::move(points));
    s.solve(nullptr, nullptr);
    return s;
  }

  bool empty() const noexcept { return t_.empty(); }
  /// @brief Made by monotone() (C¹), not by clamped() or natural() (C²).
  bool shape_preserving() const noexcept { return shape_preserving_; }
  int num_knots() const noexcept { return int(t_.size()); }
  double start_time() const noexcept { return t_.empty() ? 0.0 : t_.front(); }
  double end_time() const noexcept { return t_.empty() ? 0.0 : t_.back(); }
  double duration() const noexcept { return end_time() - start_time(); }
  const std::vector<double>& times() const noexcept { return t_; }
  const std::vector<Eigen::Vector4d>& points() const noexcept { return q_; }
  /// @brief q̇ at the knots.
  const std::vector<Eigen::Vector4d>& velocities() const noexcept { return m_; }

  /// @brief q, q̇ and q̈ at t (clamped to [t_0, t_n]).
  void evaluate(double t, Eigen::Vector4d& q, Eigen::Vector4d& qdot, Eigen::Vector4d& qddot) const noexcept {
    if (t_.empty()) {
      q.setZero();
      qdot.setZero();
      qddot.setZero();
      return;
    }
    const std::size_t k = segment_of(t);
    const double h = t_[k + 1] - t_[k];
    double a = (t - t_[k]) / h;
    if (!(a >= 0.0)) a = 0.0;  // also NaN → the start of the segment
    if (a > 1.0) a = 1.0;
    const Eigen::Vector4d& y0 = q_[k];
    const Eigen::Vector4d& y1 = q_[k + 1];
    const Eigen::Vector4d& m0 = m_[k];
    const Eigen::Vector4d& m1 = m_[k + 1];
    const double a2 = a * a, a3 = a2 * a;
    q = (2 * a3 - 3 * a2 + 1) * y0 + (-2 * a3 + 3 * a2) * y1 + h * ((a3 - 2 * a2 + a) * m0 + (a3 - a2) * m1);
    qdot = (6 * a2 - 6 * a) / h * (y0 - y1) + (3 * a2 - 4 * a + 1) * m0 + (3 * a2 - 2 * a) * m1;
    qddot = ((12 * a - 6) / (h * h)) * (y0 - y1) + ((6 * a - 4) / h) * m0 + ((6 * a - 2) / h) * m1;
  }

  /// @brief max over t of |q̇_i(t)| / limit_i, limit_i = v_max_i if q̇_i > 0 else −v_min_i,
  ///        exactly (per segment at both ends and the vertex of the quadratic q̇).
  double max_velocity_ratio(const Eigen::Vector4d& v_min, const Eigen::Vector4d& v_max) const noexcept {
    double r = 0.0;
    const auto ratio = [&](const Eigen::Vector4d& v) { return detail::velocity_ratio(v, v_min, v_max); };
    for (std::size_t k = 0; k + 1 < t_.size(); ++k) r = std::max(r, segment_velocity_max(k, ratio));
    return r;
  }

  /// @brief max over t of f_p(q̇(t)) / (factor · f_max,p) over both pumps (eq. (10d)), exactly:
  ///        per segment the sign of each q̇_i changes only at the roots of its quadratic, and
  ///        between those breakpoints each flow is a quadratic in time, maximal at a breakpoint
  ///        or at its vertex.
  double max_flow_ratio(const Limits& limits, double factor = 1.0) const noexcept {
    double r = 0.0;
    for (std::size_t k = 0; k + 1 < t_.size(); ++k) r = std::max(r, segment_flow_max(k, limits));
    return r / factor;
  }

  /// @brief The spline with every time t_0 + s (t − t_0) for s > 0 and the same end
  ///        velocities (of the same kind again; interior velocities change).
  CubicSpline4 stretched(double s) const {
    std::vector<double> t(t_.size());
    for (std::size_t k = 0; k < t_.size(); ++k) t[k] = t_.front() + s * (t_[k] - t_.front());
    if (shape_preserving_) return monotone(std::move(t), q_, m_.front(), m_.back());
    return clamped(std::move(t), q_, m_.front(), m_.back());
  }

 private:
  CubicSpline4(std::vector<double> times, std::vector<Eigen::Vector4d> points)
      : t_(std::move(times)), q_(std::move(points)) {
    if (t_.size() < 2 || t_.size() != q_.size())
      detail::raise("CubicSpline4: need at least two knots and one point per time");
    for (std::size_t k = 0; k < t_.size(); ++k) {
      if (!std::isfinite(t_[k]) || !q_[k].allFinite()) detail::raise("CubicSpline4: knots must be finite");
      if (k > 0 && !(t_[k] > t_[k - 1])) detail::raise("CubicSpline4: knot times must increase strictly");
    }
  }

  // Knot velocities from C² continuity (Thomas algorithm, four right-hand sides; the system
  // is diagonally dominant, so no pivoting).
  void solve(const Eigen::Vector4d* v_start, const Eigen::Vector4d* v_end) {
    const Eigen::Index n = Eigen::Index(t_.size()) - 1;
    Eigen::VectorXd lower = Eigen::VectorXd::Zero(n + 1), diag = Eigen::VectorXd::Zero(n + 1),
                    upper = Eigen::VectorXd::Zero(n + 1);
    Eigen::Matrix<double, 4, Eigen::Dynamic> rhs = Eigen::Matrix<double, 4, Eigen::Dynamic>::Zero(4, n + 1);
    const auto h = [&](Eigen::Index k) { return t_[std::size_t(k + 1)] - t_[std::size_t(k)]; };
    const auto q = [&](Eigen::Index k) -> const Eigen::Vector4d& { return q_[std::size_t(k)]; };
    if (v_start) {
      diag(0) = 1.0;
      rhs.col(0) = *v_start;
    } else {
      diag(0) = 2.0;
      upper(0) = 1.0;
      rhs.col(0) = 3.0 * (q(1) - q(0)) / h(0);
    }
    for (Eigen::Index k = 1; k < n; ++k) {
      const double a = 1.0 / h(k - 1), b = 1.0 / h(k);
      lower(k) = a;
      diag(k) = 2.0 * (a + b);
      upper(k) = b;
      rhs.col(k) = 3.0 * ((q(k) - q(k - 1)) * (a * a) + (q(k + 1) - q(k)) * (b * b));
    }
    if (v_end) {
      diag(n) = 1.0;
      rhs.col(n) = *v_end;
    } else {
      lower(n) = 1.0;
      diag(n) = 2.0;
      rhs.col(n) = 3.0 * (q(n) - q(n - 1)) / h(n - 1);
    }
    for (Eigen::Index k = 1; k <= n; ++k) {
      const double w = lower(k) / diag(k - 1);
      diag(k) -= w * upper(k - 1);
      rhs.col(k) -= w * rhs.col(k - 1);
    }
    m_.assign(t_.size(), Eigen::Vector4d::Zero());
    m_.back() = rhs.col(n) / diag(n);
    for (Eigen::Index k = n - 1; k >= 0; --k)
      m_[std::size_t(k)] = (rhs.col(k) - upper(k) * m_[std::size_t(k + 1)]) / diag(k);
    if (v_start) m_.front() = *v_start;  // exact, not up to rounding
    if (v_end) m_.back() = *v_end;
  }

  void solve_monotone(const Eigen::Vector4d& v_start, const Eigen::Vector4d& v_end) {
    const std::size_t n = t_.size() - 1;
    m_.assign(t_.size(), Eigen::Vector4d::Zero());
    m_.front() = v_start;
    m_.back() = v_end;
    for (std::size_t k = 1; k < n; ++k) {
      const double h0 = t_[k] - t_[k - 1], h1 = t_[k + 1] - t_[k];
      for (int i = 0; i < 4; ++i) {
        const double d0 = (q_[k](i) - q_[k - 1](i)) / h0, d1 = (q_[k + 1](i) - q_[k](i)) / h1;
        if (!(d0 * d1 > 0.0)) continue;
        m_[k](i) = 3.0 * (h0 + h1) / ((2.0 * h1 + h0) / d0 + (h1 + 2.0 * h0) / d1);
      }
    }
  }

  template <typename Ratio>
  double segment_velocity_max(std::size_t k, const Ratio& ratio) const noexcept {
    const double h = t_[k + 1] - t_[k];
    const Eigen::Vector4d d = (q_[k] - q_[k + 1]) / h;
    // q̇(a) = A a² + B a + C per coordinate.
    const Eigen::Vector4d A = 6.0 * d + 3.0 * m_[k] + 3.0 * m_[k + 1];
    const Eigen::Vector4d B = -6.0 * d - 4.0 * m_[k] - 2.0 * m_[k + 1];
    double r = std::max(ratio(m_[k]), ratio(m_[k + 1]));
    for (int i = 0; i < 4; ++i) {
      if (A(i) == 0.0) continue;
      const double a = -B(i) / (2.0 * A(i));
      if (a > 0.0 && a < 1.0) {
        Eigen::Vector4d v = Eigen::Vector4d::Zero();
        v(i) = A(i) * a * a + B(i) * a + m_[k](i);
        r = std::max(r, ratio(v));
      }
    }
    return r;
  }

  double segment_flow_max(std::size_t k, const Limits& limits) const noexcept {
    const double h = t_[k + 1] - t_[k];
    const Eigen::Vector4d d = (q_[k] - q_[k + 1]) / h;
    const Eigen::Vector4d A = 6.0 * d + 3.0 * m_[k] + 3.0 * m_[k + 1];
    const Eigen::Vector4d B = -6.0 * d - 4.0 * m_[k] - 2.0 * m_[k + 1];
    const Eigen::Vector4d& C = m_[k];
    double points[10] = {0.0, 1.0};
    int count = 2;
    for (int i = 0; i < 4; ++i) {  // roots of A a² + B a + C in (0, 1)
      const auto add = [&](double a) {
        if (a > 0.0 && a < 1.0) points[count++] = a;
      };
      if (A(i) == 0.0) {
        if (B(i) != 0.0) add(-C(i) / B(i));
        continue;
      }
      const double disc = B(i) * B(i) - 4.0 * A(i) * C(i);
      if (disc < 0.0) continue;
      const double sq = std::sqrt(disc);
      add((-B(i) - sq) / (2.0 * A(i)));
      add((-B(i) + sq) / (2.0 * A(i)));
    }
    std::sort(points, points + count);
    const auto ratio_at = [&](double a) { return pump_flow_ratio(limits, Eigen::Vector4d((A * a + B) * a + C)); };
    double r = 0.0;
    for (int p = 0; p < count; ++p) r = std::max(r, ratio_at(points[p]));
    for (int p = 0; p + 1 < count; ++p) {
      const double a0 = points[p], a1 = points[p + 1];
      if (!(a1 > a0)) continue;
      // Signs fixed on (a0, a1): flow_pump(a) = Σ_i c_i q̇_i(a), a quadratic with vertex −β/(2α).
      const Eigen::Vector4d v = (A * (0.5 * (a0 + a1)) + B) * (0.5 * (a0 + a1)) + C;
      for (int pump = 0; pump < 2; ++pump) {
        Eigen::Vector4d c;
        for (int i = 0; i < 4; ++i)
          c(i) = v(i) > 0.0 ? limits.pump_area_extend(pump, i) : -limits.pump_area_retract(pump, i);
        const double alpha = c.dot(A), beta = c.dot(B);
        if (alpha == 0.0) continue;
        const double a = -beta / (2.0 * alpha);
        if (a > a0 && a < a1) r = std::max(r, ratio_at(a));
      }
    }
    return r;
  }

  std::size_t segment_of(double t) const noexcept {
    const std::size_t last = t_.size() - 2;
    if (!(t > t_.front())) return 0;
    if (t >= t_.back()) return last;
    const auto it = std::upper_bound(t_.begin(), t_.end(), t);
    const std::size_t k = std::size_t(it - t_.begin()) - 1;
    return std::min(k, last);
  }

  std::vector<double> t_;
  std::vector<Eigen::Vector4d> q_;
  std::vector<Eigen::Vector4d> m_;
  bool shape_preserving_ = false;
};

/// @brief Settings of the phase-2 timing.
struct WaypointTimingOptions {
  /// Digging-speed factor: the fraction of the velocity limits the slowest cylinder of each
  /// segment moves at (and that the spline's velocity must respect).
  double speed_factor = 0.5;
  /// Fraction of the pump flow limits (eq. (10d)) the spline may use: the pumps are the same
  /// hydraulic budget whether digging or not, less 20 % for the local planner to correct
  /// tracking errors with.
  double flow_factor = 0.8;
  /// Shortest segment, s (waypoints that barely move still take this long).
  double min_segment_duration = 0.05;
  /// At most this many stretch passes to bring the spline's velocity within the limits.
  int max_stretch_passes = 20;
  /// false: the clamped C² spline (the paper's); true: CubicSpline4::monotone (C¹), whose
  /// cylinders never overshoot their waypoints, so the tip stays near the waypoints' path.
  bool shape_preserving = false;
};

/// @brief Segment durations h_1 … h_n of the timing rule (see the file comment).
/// @throws excaplan::invalid_argument for fewer than two waypoints, non-finite ones or bad
///         options.
inline std::vector<double> segment_durations(const std::vector<Eigen::Vector4d>& points, const Limits& limits,
                                             const WaypointTimingOptions& options = {}) {
  if (points.size() < 2) detail::raise("waypoint timing: need at least two waypoints");
  if (!(options.speed_factor > 0.0 && options.speed_factor <= 1.0))
    detail::raise("waypoint timing: speed_factor must lie in (0, 1]");
  if (!(options.flow_factor > 0.0 && options.flow_factor <= 1.0))
    detail::raise("waypoint timing: flow_factor must lie in (0, 1]");
  if (!(options.min_segment_duration > 0.0 && std::isfinite(options.min_segment_duration)))
    detail::raise("waypoint timing: min_segment_duration must be finite and positive");
  std::vector<double> h(points.size() - 1);
  for (std::size_t k = 1; k < points.size(); ++k) {
    if (!points[k].allFinite() || !points[k - 1].allFinite()) detail::raise("waypoint timing: a waypoint is not finite");
    const Eigen::Vector4d d = points[k] - points[k - 1];
    double t = options.min_segment_duration;
    for (int i = 0; i < 4; ++i) {
      const double v = d(i) > 0.0 ? limits.velocity_max(i) : -limits.velocity_min(i);
      t = std::max(t, std::abs(d(i)) / (options.speed_factor * v));
    }
    t = std::max(t, pump_flow_ratio(limits, d) / options.flow_factor);
    h[k - 1] = t;
  }
  return h;
}

/// @brief Knot times t_0 = start_time, t_k = t_{k−1} + h_k.
inline std::vector<double> knot_times(const std::vector<double>& durations, double start_time = 0.0) {
  std::vector<double> t(durations.size() + 1, start_time);
  for (std::size_t k = 0; k < durations.size(); ++k) t[k + 1] = t[k] + durations[k];
  return t;
}

/// @brief The timed phase-2 spline: segment durations from the timing rule, the clamped C²
///        spline with the given end velocities, stretched (all segments by one factor) until
///        its velocity is within speed_factor of the limits and its pump flows within
///        flow_factor of theirs, or within what the prescribed end velocities need where they
///        are faster than that.
/// @throws excaplan::invalid_argument as segment_durations(), or if an end velocity is not
///         finite or exceeds the velocity limits.
inline CubicSpline4 time_waypoints(const std::vector<Eigen::Vector4d>& points, const Limits& limits,
                                   const Eigen::Vector4d& v_start, const Eigen::Vector4d& v_end,
                                   const WaypointTimingOptions& options = {}) {
  const std::vector<double> h = segment_durations(points, limits, options);
  const auto within = [&](const Eigen::Vector4d& v) {
    return v.allFinite() && (v.array() <= limits.velocity_max.array() + 1e-12).all() &&
           (v.array() >= limits.velocity_min.array() - 1e-12).all();
  };
  if (!within(v_start) || !within(v_end))
    detail::raise("waypoint timing: the end velocities must be finite and within the velocity limits");
  CubicSpline4 s = options.shape_preserving ? CubicSpline4::monotone(knot_times(h), points, v_start, v_end)
                                            : CubicSpline4::clamped(knot_times(h), points, v_start, v_end);
  const Eigen::Vector4d vmin = options.speed_factor * limits.velocity_min;
  const Eigen::Vector4d vmax = options.speed_factor * limits.velocity_max;
  // The prescribed end velocities cannot be slowed down by stretching: never ask for less.
  const double floor = std::max(
      {1.0, detail::velocity_ratio(v_start, vmin, vmax), detail::velocity_ratio(v_end, vmin, vmax),
       pump_flow_ratio(limits, v_start) / options.flow_factor, pump_flow_ratio(limits, v_end) / options.flow_factor});
  for (int pass = 0; pass < options.max_stretch_passes; ++pass) {
    const double r = std::max(s.max_velocity_ratio(vmin, vmax), s.max_flow_ratio(limits, options.flow_factor));
    if (r <= floor * (1.0 + 1e-9)) break;
    s = s.stretched(std::min(r / floor, 2.0));
  }
  return s;
}

}  // namespace excaplan
