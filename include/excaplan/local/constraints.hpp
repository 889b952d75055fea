#pragma once
/// @file constraints.hpp
/// @brief The physical constraints of the local planner, eq. (10) (docs/design.md, eq. (10)),
///        written as normalised inequalities c <= 0 of order one, with their Jacobians.
///
/// Stage constraints c_k(x_k, u_k), x = [q_L; qdot_L], u = FL(x, v) (17 rows, in this order):
///
/// | rows   | family | constraint                                   | value                                  |
/// |--------|--------|----------------------------------------------|----------------------------------------|
/// | 0..3   | force  | u_j <= u_max_j            (10a)              | (u_j - u_max_j) / abs(u_max_j)         |
/// | 4..7   | force  | u_j >= u_min_j            (10a)              | (u_min_j - u_j) / abs(u_min_j)         |
/// | 8      | power  | p = u^T qdot_L <= p_max   (10b)              | (p - p_max) / p_max                    |
/// | 9..11  | stroke | L_j <= L_max_j, j = boom, arm, bucket (10c)  | (L_j - L_max_j) / (L_max_j - L_min_j)  |
/// | 12..14 | stroke | L_j >= L_min_j            (10c)              | (L_min_j - L_j) / (L_max_j - L_min_j)  |
/// | 15..16 | flow   | f_i <= f_max_i, i = pump 1, 2 (10d)          | (f_i - f_max_i) / f_max_i              |
///
/// Terminal constraints c_N(x_N) (8 rows): the six stroke rows (upper 0..2, lower 3..5) and the
/// two flow rows (6..7). The strokes at the end are those of eq. (14); the flows are added
/// because they too depend on the state alone, so that every state of a plan, x_N included,
/// respects every state constraint of eq. (10) (docs/design.md, eqs. (12)-(14)). The swing
/// angle limits (±π) are not constrained.
///
/// Pump flow (10d): f_i = sum_j A+_ij max(qdot_j, 0) + A-_ij max(-qdot_j, 0). Inside the solver
/// max(s, 0) is replaced by smax(s) = (s + sqrt(s^2 + eps^2)) / 2, which is smooth and an upper
/// bound of max(s, 0) (by at most eps/2, at s = 0; by about eps^2 / (4|s|) elsewhere), so the
/// smoothed flow upper-bounds the exact one: a plan that satisfies the smooth constraint
/// satisfies the exact one. Reported violations use the exact formula.

#include "excaplan/common.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <cmath>

namespace excaplan::local {

using Vector8d = Eigen::Matrix<double, 8, 1>;

/// @brief Constraint families of eq. (10), for reporting violations.
enum class ConstraintFamily : int { force = 0, power = 1, stroke = 2, flow = 3 };
/// @brief Number of constraint families.
inline constexpr int kConstraintFamilies = 4;

/// @brief Name of a family, e.g. "flow".
constexpr const char* to_string(ConstraintFamily f) noexcept {
  switch (f) {
    case ConstraintFamily::force: return "force";
    case ConstraintFamily::power: return "power";
    case ConstraintFamily::stroke: return "stroke";
    case ConstraintFamily::flow: return "flow";
  }
  return "unknown";
}

/// @brief Row layout of the stage and terminal constraint vectors (see the file comment).
struct ConstraintIndex {
  static constexpr int force_upper = 0;   ///< 4 rows: (u - u_max) / |u_max|
  static constexpr int force_lower = 4;   ///< 4 rows: (u_min - u) / |u_min|
  static constexpr int power = 8;         ///< 1 row: (u^T qdot - p_max) / p_max
  static constexpr int stroke_upper = 9;  ///< 3 rows: (L - L_max) / (L_max - L_min)
  static constexpr int stroke_lower = 12; ///< 3 rows: (L_min - L) / (L_max - L_min)
  static constexpr int flow = 15;         ///< 2 rows: (f - f_max) / f_max
  static constexpr int stage_count = 17;
  /// First row of the constraints that depend on the state only (strokes, flows).
  static constexpr int state_only_begin = stroke_upper;

  static constexpr int terminal_stroke_upper = 0;  ///< 3 rows
  static constexpr int terminal_stroke_lower = 3;  ///< 3 rows
  static constexpr int terminal_flow = 6;          ///< 2 rows
  static constexpr int terminal_count = 8;

  /// @brief Family of stage row i.
  static constexpr ConstraintFamily stage_family(int i) noexcept {
    return i < power ? ConstraintFamily::force
           : i == power ? ConstraintFamily::power
           : i < flow  ? ConstraintFamily::stroke
                       : ConstraintFamily::flow;
  }
  /// @brief Family of terminal row i.
  static constexpr ConstraintFamily terminal_family(int i) noexcept {
    return i < terminal_flow ? ConstraintFamily::stroke : ConstraintFamily::flow;
  }
};

/// @brief Largest normalised violation max(0, c) per constraint family (0 = satisfied).
struct FamilyViolation {
  double force = 0.0;
  double power = 0.0;
  double stroke = 0.0;
  double flow = 0.0;

  /// @brief The largest of the four.
  double max() const noexcept { return std::max(std::max(force, power), std::max(stroke, flow)); }
  /// @brief The entry of family f.
  double& operator[](ConstraintFamily f) noexcept {
    switch (f) {
      case ConstraintFamily::force: return force;
      case ConstraintFamily::power: return power;
      case ConstraintFamily::stroke: return stroke;
      case ConstraintFamily::flow: break;
    }
    return flow;
  }
  double operator[](ConstraintFamily f) const noexcept {
    switch (f) {
      case ConstraintFamily::force: return force;
      case ConstraintFamily::power: return power;
      case ConstraintFamily::stroke: return stroke;
      case ConstraintFamily::flow: break;
    }
    return flow;
  }
  /// @brief Raises the entry of family f to max(entry, c).
  void include(ConstraintFamily f, double c) noexcept {
    double& e = (*this)[f];
    if (c > e) e = c;
  }
  /// @brief Element-wise maximum with another report.
  void merge(const FamilyViolation& o) noexcept {
    force = std::max(force, o.force);
    power = std::max(power, o.power);
    stroke = std::max(stroke, o.stroke);
    flow = std::max(flow, o.flow);
  }
};

/// @brief The normalised constraints of eq. (10) for one machine's limits.
///
/// Values and Jacobians are with respect to x = [q_L; qdot_L] and the actuator input u; the
/// local planner chains them with u = FL(x, v). All evaluation members are noexcept and
/// allocation-free.
class PhysicalConstraints {
 public:
  using StageVector = Eigen::Matrix<double, ConstraintIndex::stage_count, 1>;
  using TerminalVector = Eigen::Matrix<double, ConstraintIndex::terminal_count, 1>;
  using StageJacobianX = Eigen::Matrix<double, ConstraintIndex::stage_count, 8>;
  using StageJacobianU = Eigen::Matrix<double, ConstraintIndex::stage_count, 4>;
  using TerminalJacobianX = Eigen::Matrix<double, ConstraintIndex::terminal_count, 8>;

  /// @brief Default smoothing width eps of smax (m/s for cylinders, rad/s for the swing): the
  ///        smoothed flow exceeds the exact one by at most eps/2 times the areas at zero speed
  ///        (0.7 % of f_max on the default machine) and by < 1e-4 % where a flow limit binds.
  static constexpr double kDefaultFlowSmoothing = 2e-3;

  /// @param limits machine limits (docs/design.md, eq. (10)); copied
  /// @param flow_smoothing eps of smax, > 0
  /// @throws excaplan::invalid_argument when a limit has the wrong sign or eps <= 0.
  explicit PhysicalConstraints(const Limits& limits = Limits{},
                               double flow_smoothing = kDefaultFlowSmoothing)
      : limits_(limits), eps_(flow_smoothing) {
    if (!(std::isfinite(eps_) && eps_ > 0.0))
      excaplan::detail::raise("PhysicalConstraints: flow_smoothing must be > 0");
    for (int j = 0; j < 4; ++j) {
      if (!(limits_.force_max(j) > 0.0 && limits_.force_min(j) < 0.0))
        excaplan::detail::raise("PhysicalConstraints: force limits must bracket zero");
    }
    for (int j = 0; j < 3; ++j) {
      if (!(limits_.cylinder_length_max(j) > limits_.cylinder_length_min(j)))
        excaplan::detail::raise("PhysicalConstraints: cylinder_length_min must be below cylinder_length_max");
    }
    if (!(limits_.power_max > 0.0) || !(limits_.pump_flow_max.array() > 0.0).all())
      excaplan::detail::raise("PhysicalConstraints: power_max and pump_flow_max must be > 0");
    inv_force_max_ = limits_.force_max.cwiseInverse();
    inv_force_min_ = limits_.force_min.cwiseAbs().cwiseInverse();
    inv_stroke_ = (limits_.cylinder_length_max - limits_.cylinder_length_min).cwiseInverse();
    inv_flow_ = limits_.pump_flow_max.cwiseInverse();
    inv_power_ = 1.0 / limits_.power_max;
  }

  const Limits& limits() const noexcept { return limits_; }
  double flow_smoothing() const noexcept { return eps_; }

  /// @brief smax(s) = (s + sqrt(s^2 + eps^2)) / 2 >= max(s, 0): the smooth max of eq. (10d).
  double smooth_max(double s) const noexcept { return 0.5 * (s + std::sqrt(s * s + eps_ * eps_)); }
  /// @brief d smax / ds.
  double smooth_max_derivative(double s) const noexcept {
    return 0.5 * (1.0 + s / std::sqrt(s * s + eps_ * eps_));
  }

  /// @brief d^2 smax / ds^2 = eps^2 / (2 (s^2 + eps^2)^(3/2)) > 0.
  double smooth_max_curvature(double s) const noexcept;

  /// @brief Exact pump flows f (eq. 10d), m^3/s.
  Eigen::Vector2d flows(const Eigen::Vector4d& qdot) const noexcept;
  /// @brief Smoothed pump flows (upper bounds of flows()), m^3/s.
  Eigen::Vector2d smooth_flows(const Eigen::Vector4d& qdot) const noexcept;

  /// @brief The 17 stage values at (x, u); `smooth` selects the solver's flow formula,
  ///        otherwise the exact one (for reporting).
  void stage_values(const Vector8d& x, const Eigen::Vector4d& u, bool smooth, StageVector& c) const noexcept;

  /// @brief Rows 0..8 (force, power), which depend on u (and on qdot_L for the power).
  void input_values(const Vector8d& x, const Eigen::Vector4d& u, StageVector& c) const noexcept;

  /// @brief Rows 9..16 (strokes, flows), which depend on the state only, into an 8-vector
  ///        ordered like the stage rows (or like the terminal rows: the layouts agree).
  template <class Out>
  void state_values(const Vector8d& x, bool smooth, Out&& out) const noexcept {
    const Eigen::Vector3d L = x.template segment<3>(1);
    out.template segment<3>(0) = (L - limits_.cylinder_length_max).cwiseProduct(inv_stroke_);
    out.template segment<3>(3) = (limits_.cylinder_length_min - L).cwiseProduct(inv_stroke_);
    const Eigen::Vector4d qdot = x.template tail<4>();
    const Eigen::Vector2d f = smooth ? smooth_flows(qdot) : flows(qdot);
    out.template segment<2>(6) = (f - limits_.pump_flow_max).cwiseProduct(inv_flow_);
  }

  /// @brief Jacobian rows 0..8 with respect to x and u, given u(x, .) and du/dx.
  ///        Rows of cx/cu outside 0..8 are not touched.
  void input_jacobians(const Vector8d& x, const Eigen::Vector4d& u, const Eigen::Matrix<double, 4, 8>& du_dx, const Eigen::Matrix4d& du_dv, StageJacobianX& cx, StageJacobianU& cu) const noexcept;

  /// @brief Jacobian of the 8 state-only rows (smoothed flows) with respect to x, ordered
  ///        like state_values().
  template <class Out>
  void state_jacobian(const Vector8d& x, Out&& jx) const noexcept {
    jx.setZero();
    for (int j = 0; j < 3; ++j) {
      jx(j, 1 + j) = inv_stroke_(j);
      jx(3 + j, 1 + j) = -inv_stroke_(j);
    }
    for (int j = 0; j < 4; ++j) {
      const double s = x(4 + j);
      const double de = smooth_max_derivative(s), dr = -smooth_max_derivative(-s);
      for (int i = 0; i < 2; ++i)
        jx(6 + i, 4 + j) = inv_flow_(i) * (limits_.pump_area_extend(i, j) * de + limits_.pump_area_retract(i, j) * dr);
    }
  }

  /// @brief Diagonal of sum_i w_i d^2 c_flow,i / dqdot^2 (the smoothed flows are convex and
  ///        separable in qdot), given the weights w of the two flow rows.
  Eigen::Vector4d flow_curvature(const Eigen::Vector4d& qdot, const Eigen::Vector2d& w) const noexcept;

  /// @brief The 8 terminal values at x_N (smoothed or exact flows).
  void terminal_values(const Vector8d& x, bool smooth, TerminalVector& c) const noexcept { state_values(x, smooth, c); }
  /// @brief Terminal Jacobian (smoothed flows).
  void terminal_jacobian(const Vector8d& x, TerminalJacobianX& cx) const noexcept { state_jacobian(x, cx); }

  /// @brief Exact violation report of one stage: force and power of (x, u) when `with_input`,
  ///        strokes and flows of x when `with_state`, merged into `out`.
  void report_stage(const Vector8d& x, const Eigen::Vector4d& u, bool with_input, bool with_state, FamilyViolation& out) const noexcept;

 private:
  Limits limits_;
  double eps_;
  Eigen::Vector4d inv_force_max_, inv_force_min_;
  Eigen::Vector3d inv_stroke_;
  Eigen::Vector2d inv_flow_;
  double inv_power_ = 1.0;
};

}  // namespace excaplan::local

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/local/constraints.hxx"
#endif
