#pragma once
/// @file reference_interpolator.hpp
/// @brief Turns the local plan (cylinder-space knots x_k = [q_L; qdot_L] every dt_knot = 20 ms,
///        with the virtual input v_k = qddot_L on each interval; docs/design.md, eqs. (12)-(14))
///        into the joint-space reference q_theta,d, qdot_theta,d, qddot_theta,d that the motion
///        controller needs at the plant rate.
///
/// Between knots the reference is the exact double integrator the MPC plans with
/// (x_{k+1} = A_d x_k + B_d v_k):
///   q_L(t_k + tau) = q_k + qdot_k tau + ½ v_k tau²,  qdot_L = qdot_k + v_k tau,  qddot_L = v_k,
/// so a consistent plan is reproduced exactly and is C¹ at the knots. Joint space through the
/// linkage (eq. 1): q_theta = g_L(q_L), qdot_theta = J_L qdot_L,
/// qddot_theta = J_L qddot_L + Jdot_L qdot_L (Linkage::velocity_product).
///
/// Outside the plan: before t_0 the first knot is used (tau = 0); after the last knot the
/// reference holds the last knot's position with zero velocity and acceleration (a stale plan
/// stops the machine) and reports `past_end`. A desired q_L outside the strokes is clamped to
/// them before the linkage map (reported as `clamped`) so the map is always defined.
///
/// Storage is allocated once, at construction, for `capacity` knots; set_plan() and the
/// evaluations are noexcept and allocation-free (pass plain column-major 8×n / 4×n matrices:
/// an expression that Eigen::Ref cannot bind directly would be copied into a temporary).

#include "excaplan/common.hpp"
#include "excaplan/model/linkage.hpp"

#include <algorithm>
#include <ostream>

namespace excaplan {

/// @brief A joint-space reference sample.
struct JointReference {
  Eigen::Vector4d q = Eigen::Vector4d::Zero();
  Eigen::Vector4d qdot = Eigen::Vector4d::Zero();
  Eigen::Vector4d qddot = Eigen::Vector4d::Zero();
};

/// @brief A cylinder-space reference sample.
struct CylinderReference {
  Eigen::Vector4d q_L = Eigen::Vector4d::Zero();
  Eigen::Vector4d qdot_L = Eigen::Vector4d::Zero();
  Eigen::Vector4d qddot_L = Eigen::Vector4d::Zero();
};

/// @brief Outcome of ReferenceInterpolator calls.
enum class ReferenceStatus {
  ok,
  empty,           ///< no plan set: the sample is zero
  before_start,    ///< t < t_0: the first knot
  past_end,        ///< t beyond the last knot: holding its position
  clamped,         ///< q_L was outside the strokes and was clamped before the linkage map
  not_finite,      ///< a non-finite plan or time: rejected (the previous plan is kept)
  too_many_knots,  ///< more knots than the capacity: rejected (the previous plan is kept)
  bad_sizes,       ///< inputs.cols() < states.cols() − 1, fewer than 1 knot or dt ≤ 0: rejected
};

inline const char* to_string(ReferenceStatus s) {
  switch (s) {
    case ReferenceStatus::ok: return "ok";
    case ReferenceStatus::empty: return "empty";
    case ReferenceStatus::before_start: return "before_start";
    case ReferenceStatus::past_end: return "past_end";
    case ReferenceStatus::clamped: return "clamped";
    case ReferenceStatus::not_finite: return "not_finite";
    case ReferenceStatus::too_many_knots: return "too_many_knots";
    case ReferenceStatus::bad_sizes: return "bad_sizes";
  }
  return "unknown";
}
inline std::ostream& operator<<(std::ostream& os, ReferenceStatus s) { return os << to_string(s); }

/// @brief Allocation-free interpolator of the local plan (exact double integrator between knots).
class ReferenceInterpolator {
 public:
  using States = Eigen::Matrix<double, 8, Eigen::Dynamic>;
  using Inputs = Eigen::Matrix<double, 4, Eigen::Dynamic>;

  /// @param linkage must outlive the interpolator
  /// @param capacity largest number of knots (states) a plan may have (MPC horizon N + 1 = 51)
  /// @throws excaplan::invalid_argument for capacity < 1.
  explicit ReferenceInterpolator(const Linkage& linkage, int capacity = 64);

  /// @brief Sets the plan: knot k at t0 + k·knot_dt with state states.col(k) = [q_L; qdot_L],
  ///        and inputs.col(k) = v_k = qddot_L on [t_k, t_{k+1}) (k < n − 1; extra columns are
  ///        ignored). Rejected plans leave the previous one in place.
  ReferenceStatus set_plan(double t0, double knot_dt, const Eigen::Ref<const States>& states,
                           const Eigen::Ref<const Inputs>& inputs) noexcept;

  /// @brief Drops the plan.
  void clear() noexcept { count_ = 0; }

  /// @brief The cylinder-space reference at time t.
  ReferenceStatus cylinder(double t, CylinderReference& out) const noexcept;

  /// @brief The joint-space reference at time t through the linkage (file comment).
  ReferenceStatus joint(double t, JointReference& out) const noexcept;

  /// @brief The joint-space image of a cylinder-space sample (q_L inside the strokes).
  static void to_joint(const Linkage& linkage, const Eigen::Vector4d& q_L, const Eigen::Vector4d& qdot_L,
                       const Eigen::Vector4d& qddot_L, JointReference& out) noexcept;

  Eigen::Index size() const noexcept { return count_; }
  Eigen::Index capacity() const noexcept { return states_.cols(); }
  double start_time() const noexcept { return t0_; }
  double knot_spacing() const noexcept { return dt_; }
  /// @brief Time of the last knot.
  double end_time() const noexcept { return t0_ + double(std::max<Eigen::Index>(count_ - 1, 0)) * dt_; }

 private:
  const Linkage* linkage_;
  States states_;
  Inputs inputs_;
  Eigen::Index count_ = 0;
  double t0_ = 0.0;
  double dt_ = 0.02;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/control/reference_interpolator.hxx"
#endif
