#pragma once
/// @file linkage.hpp
/// @brief Closed-chain kinematics between joint angles q_theta and cylinder lengths q_L (eq. 1):
///        g_theta, g_L, their Jacobians J_theta = dq_L/dq_theta, J_L = J_theta^-1 and the
///        velocity-product term Jdot_L qdot_L.
///
/// Each cylinder drives exactly one joint, so both Jacobians are diagonal (swing entry 1) and
/// every map is a monotone scalar function per joint inside its stroke (docs/design.md, eq. (1)).

#include "excaplan/common.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <cmath>
#include <limits>
#include <ostream>

namespace excaplan {

/// Outcome of a checked linkage or kinematics evaluation.
enum class LinkageStatus {
  ok,
  not_finite,    ///< an input was NaN or infinite
  out_of_stroke, ///< a cylinder length (or the swing angle) lies outside its limits
  out_of_range,  ///< a joint angle lies outside the bijective region of its cylinder
  unreachable,   ///< no assembly of the chain reaches the requested pose
};

inline const char* to_string(LinkageStatus s) {
  switch (s) {
    case LinkageStatus::ok: return "ok";
    case LinkageStatus::not_finite: return "not_finite";
    case LinkageStatus::out_of_stroke: return "out_of_stroke";
    case LinkageStatus::out_of_range: return "out_of_range";
    case LinkageStatus::unreachable: return "unreachable";
  }
  return "unknown";
}
inline std::ostream& operator<<(std::ostream& os, LinkageStatus s) { return os << to_string(s); }

/// Value and first three derivatives of a scalar map y(x).
template <typename Scalar>
struct ScalarMap {
  Scalar value, first, second, third;
};

namespace detail {

/// Intersection of circle(c1, r1) and circle(c2, r2) on the side given by `side`
/// (+1: left of the directed line c1 -> c2, -1: right). Returns false if the circles miss.
template <typename Scalar>
inline Vector2<Scalar> circle_intersection(const Vector2<Scalar>& c1, const Scalar& r1,
                                           const Vector2<Scalar>& c2, const Scalar& r2, int side) {
  using std::sqrt;
  const Vector2<Scalar> d = c2 - c1;
  const Scalar dist2 = d.squaredNorm();
  const Scalar a = (dist2 + r1 * r1 - r2 * r2) / (Scalar(2) * dist2);  // along d, as fraction
  const Scalar h2 = r1 * r1 / dist2 - a * a;                          // across, squared fraction
  const Scalar h = sqrt(h2);
  // Left normal of d in [x, z]: (-d_z, d_x).
  return c1 + a * d + Scalar(side) * h * Vector2<Scalar>(-d(1), d(0));
}

/// True if circle(c1, r1) and circle(c2, r2) intersect (values only, for checks).
inline bool circles_intersect(const Eigen::Vector2d& c1, double r1, const Eigen::Vector2d& c2,
                              double r2) {
  const double dist = (c2 - c1).norm();
  return dist > 0.0 && dist <= r1 + r2 && dist >= std::abs(r1 - r2);
}

}  // namespace detail

/// A cylinder between a pin fixed in the parent frame and a pin fixed in the rotating link:
/// L(t) = |R(t) r - d|, with r the rod pin about the joint in the link frame and d the base pin
/// about the joint in the parent frame. Used for the boom and arm cylinders.
class PinCylinder {
 public:
  PinCylinder() = default;
  /// @param base_about_joint base pin minus joint position, parent frame
  /// @param rod_in_link rod pin in the link frame (origin at the joint)
  /// @param extension_sign sign of dL/dt inside the stroke (-1 boom, +1 arm), fixing the branch
  PinCylinder(const Eigen::Vector2d& base_about_joint, const Eigen::Vector2d& rod_in_link,
              int extension_sign, double length_mid)
      : d_(base_about_joint), r_(rod_in_link) {
    rr_ = r_.squaredNorm();
    dd_ = d_.squaredNorm();
    rd_ = std::sqrt(rr_ * dd_);
    // L^2 = |r|^2 + |d|^2 - 2|r||d| cos(phi_r - phi_d - t); dt/dL has the sign of -sigma.
    sigma_ = extension_sign > 0 ? -1.0 : 1.0;
    offset_ = std::atan2(r_(1), r_(0)) - std::atan2(d_(1), d_(0));
    // Pick the 2*pi offset that puts the mid-stroke angle in (-pi, pi].
    const double t_mid = angle(length_mid);
    offset_ -= 2.0 * M_PI * std::round(t_mid / (2.0 * M_PI));
    cos_offset_ = std::cos(offset_);
    sin_offset_ = std::sin(offset_);
  }

  /// The joint angle for a cylinder length, its cosine and sine, and the length's derivatives
  /// there: angle() and length() together, with the rotation taken from the triangle's cosine
  /// instead of sin and cos of the angle (this is on the MPC's hot path).
  template <typename Scalar>
  struct AngleState {
    Scalar angle, cos, sin;
    ScalarMap<Scalar> length;
  };
  /// Without `WithAngle` the angle is NaN (its acos is the dearest part, and the dynamics need
  /// only the cosine and sine).
  template <bool WithAngle = true, typename Scalar>
  AngleState<Scalar> angle_state(const Scalar& L) const {
    using std::acos;
    using std::sqrt;
    const Scalar kappa = (Scalar(rr_ + dd_) - L * L) / Scalar(2.0 * rd_);
    // t = offset - sigma acos(kappa), and sin(acos(kappa)) = sqrt(1 - kappa^2).
    const Scalar across = Scalar(sigma_) * sqrt(Scalar(1) - kappa * kappa);
    AngleState<Scalar> out;
    if constexpr (WithAngle) out.angle = Scalar(offset_) - Scalar(sigma_) * acos(kappa);
    else out.angle = Scalar(std::numeric_limits<double>::quiet_NaN());
    out.cos = Scalar(cos_offset_) * kappa + Scalar(sin_offset_) * across;
    out.sin = Scalar(sin_offset_) * kappa - Scalar(cos_offset_) * across;
    out.length = length_at(rotate(out.cos, out.sin, r_.cast<Scalar>()));
    return out;
  }

  /// Cylinder length and its first three derivatives with respect to the joint angle.
  template <typename Scalar>
  ScalarMap<Scalar> length(const Scalar& t) const {
    return length_at(rotate(t, r_.cast<Scalar>()));
  }

  /// Closed-form inverse of length(): the joint angle for a cylinder length.
  template <typename Scalar>
  Scalar angle(const Scalar& L) const {
    using std::acos;
    const Scalar kappa = (Scalar(rr_ + dd_) - L * L) / Scalar(2.0 * rd_);
    return Scalar(offset_) - Scalar(sigma_) * acos(kappa);
  }

  /// Lengths reachable by any angle (the assembly range of the triangle).
  double assembly_min() const { return std::abs(std::sqrt(rr_) - std::sqrt(dd_)); }
  double assembly_max() const { return std::sqrt(rr_) + std::sqrt(dd_); }

 private:
  /// length() from the rod pin p = R(t) r.
  template <typename Scalar>
  ScalarMap<Scalar> length_at(const Vector2<Scalar>& p) const {
    using std::sqrt;
    const Vector2<Scalar> e = p - d_.cast<Scalar>();
    const Scalar L = sqrt(e.squaredNorm());
    const Scalar L1 = e.dot(perp(p)) / L;
    // (L L')' = |p'|^2 + e . p'' with p'' = -p.
    const Scalar L2 = (Scalar(rr_) - e.dot(p) - L1 * L1) / L;
    // Once more, with p''' = -p' and p . p' = 0: 3 L' L'' + L L''' = -e . p' = -L L'.
    const Scalar L3 = -L1 - Scalar(3) * L1 * L2 / L;
    return {L, L1, L2, L3};
  }

  Eigen::Vector2d d_ = Eigen::Vector2d::Zero(), r_ = Eigen::Vector2d::Zero();
  double rr_ = 0, dd_ = 0, rd_ = 1, sigma_ = 1, offset_ = 0, cos_offset_ = 1, sin_offset_ = 0;
};

/// The bucket's four-bar: bucket cylinder from I (arm frame) to J, guide link K-J (K in the arm
/// frame), H-link J-L with L fixed in the bucket frame, bucket pinned at Q (docs/design.md,
/// eq. (1)).
class BucketLinkage {
 public:
  BucketLinkage() = default;
  explicit BucketLinkage(const Geometry& g)
      : I_(g.bucket_cylinder_base_in_arm), K_(g.guide_link_pivot_in_arm), Q_(g.arm_length, 0.0),
        l_(g.h_link_pin_in_bucket), kj_(g.guide_link_length), jl_(g.h_link_length),
        ql_(g.h_link_pin_in_bucket.norm()) {}

  /// Pin positions in the arm frame for a bucket angle.
  template <typename Scalar>
  struct Pins {
    Vector2<Scalar> J, L;
  };

  template <typename Scalar>
  Pins<Scalar> pins_from_angle(const Scalar& theta_K) const {
    const Vector2<Scalar> L = Q_.cast<Scalar>() + rotate(theta_K, l_.cast<Scalar>());
    // J on circle(K, |KJ|) and circle(L, |JL|), the root with the larger arm-frame z.
    const Vector2<Scalar> K = K_.cast<Scalar>();
    const int side = detail::value_of(L(0) - K(0)) >= 0.0 ? 1 : -1;
    return {detail::circle_intersection(K, Scalar(kj_), L, Scalar(jl_), side), L};
  }

  template <typename Scalar>
  Pins<Scalar> pins_from_length(const Scalar& L_K) const {
    const Vector2<Scalar> K = K_.cast<Scalar>();
    const Vector2<Scalar> I = I_.cast<Scalar>();
    // J: larger z of circle(K, |KJ|) and circle(I, L_K).
    const int side_J = detail::value_of(I(0) - K(0)) >= 0.0 ? 1 : -1;
    const Vector2<Scalar> J = detail::circle_intersection(K, Scalar(kj_), I, L_K, side_J);
    // L: on circle(J, |JL|) and circle(Q, |QL|), left of the directed line J -> Q.
    const Vector2<Scalar> L =
        detail::circle_intersection(J, Scalar(jl_), Vector2<Scalar>(Q_.cast<Scalar>()), Scalar(ql_), 1);
    return {J, L};
  }

  /// Bucket cylinder length and its first three derivatives with respect to theta_K.
  template <typename Scalar>
  ScalarMap<Scalar> length(const Scalar& theta_K) const {
    return derivatives(pins_from_angle(theta_K));
  }

  /// Closed-form inverse: theta_K for a bucket cylinder length.
  template <typename Scalar>
  Scalar angle(const Scalar& L_K) const {
    return angle_of(pins_from_length(L_K));
  }

  /// theta_K from the pins (the rotation that takes the bucket's L pin to where it is).
  template <typename Scalar>
  Scalar angle_of(const Pins<Scalar>& pins) const {
    const Vector2<Scalar> v = pins.L - Q_.cast<Scalar>();
    const Vector2<Scalar> w = l_.cast<Scalar>();
    return detail::atan2(cross2(v, w), v.dot(w));
  }

  /// cos and sin of angle_of(pins), without the angle.
  template <typename Scalar>
  void cos_sin_of(const Pins<Scalar>& pins, Scalar& c, Scalar& s) const {
    using std::sqrt;
    const Vector2<Scalar> v = pins.L - Q_.cast<Scalar>();
    const Vector2<Scalar> w = l_.cast<Scalar>();
    const Scalar x = v.dot(w), y = cross2(v, w);
    const Scalar r = sqrt(x * x + y * y);
    c = x / r;
    s = y / r;
  }

  /// L_K and its first three derivatives with respect to theta_K by implicit differentiation of
  /// the loop closure |J - K| = |KJ|, |J - L| = |JL|.
  template <typename Scalar>
  ScalarMap<Scalar> derivatives(const Pins<Scalar>& pins) const {
    using std::sqrt;
    const Vector2<Scalar>& J = pins.J;
    const Vector2<Scalar>& L = pins.L;
    const Vector2<Scalar> a = J - K_.cast<Scalar>();
    const Vector2<Scalar> b = J - L;
    const Vector2<Scalar> arm = L - Q_.cast<Scalar>();
    const Vector2<Scalar> L1 = perp(arm);  // dL/dtheta
    const Vector2<Scalar> L2 = -arm;       // d2L/dtheta2
    // [a^T; b^T] J' = [0; b.L'],  [a^T; b^T] J'' = [-|J'|^2; -|J'-L'|^2 + b.L''].
    const Scalar det = a(0) * b(1) - a(1) * b(0);
    auto solve = [&](const Scalar& r0, const Scalar& r1) {
      return Vector2<Scalar>((b(1) * r0 - a(1) * r1) / det, (-b(0) * r0 + a(0) * r1) / det);
    };
    const Vector2<Scalar> J1 = solve(Scalar(0), b.dot(L1));
    const Vector2<Scalar> J2 = solve(-J1.squaredNorm(), -(J1 - L1).squaredNorm() + b.dot(L2));
    // Third: [a^T; b^T] J''' = [-3 J'.J''; -3 (J'-L').(J''-L'') + b.L'''] with L''' = -L'.
    const Vector2<Scalar> J3 =
        solve(Scalar(-3) * J1.dot(J2), Scalar(-3) * (J1 - L1).dot(J2 - L2) - b.dot(L1));
    const Vector2<Scalar> c = J - I_.cast<Scalar>();
    const Scalar len = sqrt(c.squaredNorm());
    const Scalar d1 = c.dot(J1) / len;
    const Scalar d2 = (J1.squaredNorm() + c.dot(J2) - d1 * d1) / len;
    const Scalar d3 = (Scalar(3) * J1.dot(J2) + c.dot(J3) - Scalar(3) * d1 * d2) / len;
    return {len, d1, d2, d3};
  }

  /// True if the chain can be assembled for this cylinder length (values only).
  bool assembles_length(double L_K) const {
    if (!detail::circles_intersect(K_, kj_, I_, L_K)) return false;
    const Pins<double> p = pins_from_length(L_K);
    return detail::circles_intersect(p.J, jl_, Q_, ql_);
  }
  /// True if the chain can be assembled for this bucket angle (values only).
  bool assembles_angle(double theta_K) const {
    const Eigen::Vector2d L = Q_ + rotate(theta_K, l_);
    return detail::circles_intersect(K_, kj_, L, jl_);
  }

 private:
  Eigen::Vector2d I_ = Eigen::Vector2d::Zero(), K_ = Eigen::Vector2d::Zero(),
                  Q_ = Eigen::Vector2d::Zero(), l_ = Eigen::Vector2d::Zero();
  double kj_ = 0, jl_ = 0, ql_ = 0;
};

/// Joint-space and cylinder-space coordinates with the diagonal Jacobians between them.
template <typename Scalar>
struct LinkageState {
  Vector4<Scalar> q_theta;   ///< [psi, theta_B, theta_A, theta_K]
  Vector4<Scalar> q_L;       ///< [psi, L_B, L_A, L_K]
  Vector4<Scalar> dL_dtheta; ///< diagonal of J_theta
  Vector4<Scalar> d2L_dtheta2;
  Vector4<Scalar> d3L_dtheta3;
  Vector3<Scalar> pitch_cos;  ///< cos of the pitch joints' angles q_theta(1..3)
  Vector3<Scalar> pitch_sin;  ///< sin of the pitch joints' angles
  /// diagonal of J_L = J_theta^-1
  Vector4<Scalar> dtheta_dL() const { return dL_dtheta.cwiseInverse(); }
  /// d2theta/dL2 per joint, so that (Jdot_L qdot_L)_j = d2theta/dL2 * qdot_L,j^2.
  Vector4<Scalar> d2theta_dL2() const {
    return -d2L_dtheta2.cwiseQuotient(dL_dtheta.cwiseProduct(dL_dtheta).cwiseProduct(dL_dtheta));
  }
  /// d3theta/dL3 per joint = (3 L''^2 - L' L''') / L'^5, from the derivatives of L(theta).
  Vector4<Scalar> d3theta_dL3() const {
    Vector4<Scalar> out;
    for (int j = 0; j < 4; ++j) {
      const Scalar& d1 = dL_dtheta(j);
      const Scalar d1_2 = d1 * d1;
      out(j) = (Scalar(3) * d2L_dtheta2(j) * d2L_dtheta2(j) - d1 * d3L_dtheta3(j)) / (d1_2 * d1_2 * d1);
    }
    return out;
  }
};

/// The closed-chain map between q_theta and q_L for one machine (eq. 1).
class Linkage {
 public:
  Linkage() : Linkage(hx300l_class()) {}
  explicit Linkage(const MachineParameters& m) : limits_(m.limits) {
    const Geometry& g = m.geometry;
    const Eigen::Vector3d mid = 0.5 * (m.limits.cylinder_length_min + m.limits.cylinder_length_max);
    boom_ = PinCylinder(g.boom_cylinder_base_in_cabin - g.boom_foot_in_cabin,
                        g.boom_cylinder_rod_in_boom, -1, mid(0));
    arm_ = PinCylinder(g.arm_cylinder_base_in_boom - Eigen::Vector2d(g.boom_length, 0.0),
                       g.arm_cylinder_rod_in_arm, +1, mid(1));
    bucket_ = BucketLinkage(g);
    const auto check_assembly = [](bool ok, const char* key) {
      if (!ok) detail::raise(std::string("linkage cannot be assembled over the stroke of '") + key + "'");
    };
    for (int end = 0; end < 2; ++end) {
      const Eigen::Vector3d& L = end == 0 ? limits_.cylinder_length_min : limits_.cylinder_length_max;
      check_assembly(L(0) >= boom_.assembly_min() && L(0) <= boom_.assembly_max(), "boom cylinder");
      check_assembly(L(1) >= arm_.assembly_min() && L(1) <= arm_.assembly_max(), "arm cylinder");
      check_assembly(bucket_.assembles_length(L(2)), "bucket cylinder");
    }
    const Eigen::Vector4d lo = limits_.q_L_min(), hi = limits_.q_L_max();
    const Eigen::Vector4d a = joint_angles(lo), b = joint_angles(hi);
    theta_min_ = a.cwiseMin(b);
    theta_max_ = a.cwiseMax(b);
    // Monotonicity inside the stroke is what makes g_L a bijection: verify it on a fine grid.
    for (int j = 1; j < 4; ++j) {
      double previous_sign = 0.0;
      for (int i = 0; i <= 64; ++i) {
        Eigen::Vector4d q = 0.5 * (theta_min_ + theta_max_);
        q(j) = theta_min_(j) + (theta_max_(j) - theta_min_(j)) * i / 64.0;
        const double s = evaluate_angles(q).dL_dtheta(j);
        if (!std::isfinite(s) || s == 0.0 || (previous_sign != 0.0 && s * previous_sign < 0.0))
          detail::raise("linkage is not monotone over the stroke of joint " + std::to_string(j));
        previous_sign = s;
      }
    }
  }

  /// g_theta: cylinder lengths q_L for joint angles q_theta (unchecked; see check_angles()).
  template <typename Derived>
  Vector4<typename Derived::Scalar> cylinder_lengths(const Eigen::MatrixBase<Derived>& q_theta) const {
    using Scalar = typename Derived::Scalar;
    return Vector4<Scalar>(q_theta(0), boom_.length(q_theta(1)).value,
                           arm_.length(q_theta(2)).value, bucket_.length(q_theta(3)).value);
  }

  /// g_L: joint angles q_theta for cylinder lengths q_L (unchecked; see check_lengths()).
  template <typename Derived>
  Vector4<typename Derived::Scalar> joint_angles(const Eigen::MatrixBase<Derived>& q_L) const {
    using Scalar = typename Derived::Scalar;
    return Vector4<Scalar>(q_L(0), boom_.angle(q_L(1)), arm_.angle(q_L(2)), bucket_.angle(q_L(3)));
  }

  /// Both coordinates and the Jacobian terms from joint angles.
  template <typename Derived>
  LinkageState<typename Derived::Scalar> evaluate_angles(const Eigen::MatrixBase<Derived>& q_theta) const {
    using Scalar = typename Derived::Scalar;
    LinkageState<Scalar> s;
    s.q_theta = q_theta;
    const ScalarMap<Scalar> b = boom_.length(q_theta(1));
    const ScalarMap<Scalar> a = arm_.length(q_theta(2));
    const ScalarMap<Scalar> k = bucket_.length(q_theta(3));
    s.q_L << q_theta(0), b.value, a.value, k.value;
    s.dL_dtheta << Scalar(1), b.first, a.first, k.first;
    s.d2L_dtheta2 << Scalar(0), b.second, a.second, k.second;
    s.d3L_dtheta3 << Scalar(0), b.third, a.third, k.third;
    using std::cos;
    using std::sin;
    for (int j = 0; j < 3; ++j) {
      s.pitch_cos(j) = cos(q_theta(j + 1));
      s.pitch_sin(j) = sin(q_theta(j + 1));
    }
    return s;
  }

  /// Both coordinates and the Jacobian terms from cylinder lengths. Without `Angles` the pitch
  /// joints' angles q_theta(1..3) are NaN and only their cosines and sines are there: what the
  /// dynamics read, without the acos and atan2 that are a fifth of their cost.
  template <bool Angles = true, typename Derived>
  LinkageState<typename Derived::Scalar> evaluate_lengths(const Eigen::MatrixBase<Derived>& q_L) const {
    using Scalar = typename Derived::Scalar;
    LinkageState<Scalar> s;
    s.q_L = q_L;
    const typename PinCylinder::AngleState<Scalar> b = boom_.angle_state<Angles>(q_L(1));
    const typename PinCylinder::AngleState<Scalar> a = arm_.angle_state<Angles>(q_L(2));
    const typename BucketLinkage::Pins<Scalar> pins = bucket_.pins_from_length(q_L(3));
    Scalar tk;
    if constexpr (Angles) tk = bucket_.angle_of(pins);
    else tk = Scalar(std::numeric_limits<double>::quiet_NaN());
    const ScalarMap<Scalar> k = bucket_.derivatives(pins);
    s.q_theta << q_L(0), b.angle, a.angle, tk;
    s.dL_dtheta << Scalar(1), b.length.first, a.length.first, k.first;
    s.d2L_dtheta2 << Scalar(0), b.length.second, a.length.second, k.second;
    s.d3L_dtheta3 << Scalar(0), b.length.third, a.length.third, k.third;
    s.pitch_cos(0) = b.cos;
    s.pitch_sin(0) = b.sin;
    s.pitch_cos(1) = a.cos;
    s.pitch_sin(1) = a.sin;
    bucket_.cos_sin_of(pins, s.pitch_cos(2), s.pitch_sin(2));
    return s;
  }

  /// J_theta = dq_L/dq_theta (diagonal, swing entry 1).
  template <typename Derived>
  Matrix4<typename Derived::Scalar> jacobian_theta(const Eigen::MatrixBase<Derived>& q_theta) const {
    return evaluate_angles(q_theta).dL_dtheta.asDiagonal();
  }

  /// J_L = dq_theta/dq_L = J_theta^-1 (diagonal, swing entry 1).
  template <typename Derived>
  Matrix4<typename Derived::Scalar> jacobian_L(const Eigen::MatrixBase<Derived>& q_L) const {
    return evaluate_lengths(q_L).dtheta_dL().asDiagonal();
  }

  /// Jdot_L qdot_L: the part of qddot_theta = J_L qddot_L + Jdot_L qdot_L that comes from the
  /// curvature of the linkage.
  template <typename D1, typename D2>
  Vector4<typename D1::Scalar> velocity_product(const Eigen::MatrixBase<D1>& q_L,
                                                const Eigen::MatrixBase<D2>& qdot_L) const {
    const auto s = evaluate_lengths(q_L);
    return s.d2theta_dL2().cwiseProduct(qdot_L.cwiseProduct(qdot_L));
  }

  /// The nearest q_L inside the strokes and swing limits (NaN stays NaN).
  Eigen::Vector4d clamped_lengths(const Eigen::Vector4d& q_L) const noexcept {
    return q_L.cwiseMax(limits_.q_L_min()).cwiseMin(limits_.q_L_max());
  }

  /// Checks that q_L is finite and inside the strokes and swing limits.
  template <typename Derived>
  LinkageStatus check_lengths(const Eigen::MatrixBase<Derived>& q_L, double tolerance = 1e-9) const {
    const Eigen::Vector4d v = q_L.template cast<double>();
    if (!detail::all_finite(v)) return LinkageStatus::not_finite;
    const Eigen::Vector4d lo = limits_.q_L_min(), hi = limits_.q_L_max();
    if ((v.array() < lo.array() - tolerance).any() || (v.array() > hi.array() + tolerance).any())
      return LinkageStatus::out_of_stroke;
    return LinkageStatus::ok;
  }

  /// Checks that q_theta is finite and inside the bijective region (the angles the strokes reach).
  template <typename Derived>
  LinkageStatus check_angles(const Eigen::MatrixBase<Derived>& q_theta, double tolerance = 1e-9) const {
    const Eigen::Vector4d v = q_theta.template cast<double>();
    if (!detail::all_finite(v)) return LinkageStatus::not_finite;
    if ((v.array() < theta_min_.array() - tolerance).any() ||
        (v.array() > theta_max_.array() + tolerance).any())
      return LinkageStatus::out_of_range;
    return LinkageStatus::ok;
  }

  /// Checked g_L: writes q_theta only when q_L is valid.
  template <typename Derived>
  LinkageStatus try_joint_angles(const Eigen::MatrixBase<Derived>& q_L, Eigen::Vector4d& q_theta) const {
    const LinkageStatus s = check_lengths(q_L);
    if (s == LinkageStatus::ok) q_theta = joint_angles(q_L.template cast<double>());
    return s;
  }
  /// Checked g_theta: writes q_L only when q_theta is valid.
  template <typename Derived>
  LinkageStatus try_cylinder_lengths(const Eigen::MatrixBase<Derived>& q_theta, Eigen::Vector4d& q_L) const {
    const LinkageStatus s = check_angles(q_theta);
    if (s == LinkageStatus::ok) q_L = cylinder_lengths(q_theta.template cast<double>());
    return s;
  }

  /// Joint-angle limits equivalent to the stroke limits (swing: its own limits).
  const Eigen::Vector4d& theta_min() const { return theta_min_; }
  const Eigen::Vector4d& theta_max() const { return theta_max_; }
  const Limits& limits() const { return limits_; }
  const PinCylinder& boom() const { return boom_; }
  const PinCylinder& arm() const { return arm_; }
  const BucketLinkage& bucket() const { return bucket_; }

 private:
  Limits limits_;
  PinCylinder boom_, arm_;
  BucketLinkage bucket_;
  Eigen::Vector4d theta_min_ = Eigen::Vector4d::Zero(), theta_max_ = Eigen::Vector4d::Zero();
};

}  // namespace excaplan
