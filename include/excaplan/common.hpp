#pragma once
/// @file common.hpp
/// @brief Fixed-size vector aliases, the error type thrown at set-up time and scalar helpers
///        shared by every part of excaplan.

#include "excaplan/config.hpp"

#include <Eigen/Core>

#include <cmath>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace excaplan {

template <typename Scalar> using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
template <typename Scalar> using Vector3 = Eigen::Matrix<Scalar, 3, 1>;
template <typename Scalar> using Vector4 = Eigen::Matrix<Scalar, 4, 1>;
template <typename Scalar> using Vector8 = Eigen::Matrix<Scalar, 8, 1>;
template <typename Scalar> using Matrix2 = Eigen::Matrix<Scalar, 2, 2>;
template <typename Scalar> using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
template <typename Scalar> using Matrix4 = Eigen::Matrix<Scalar, 4, 4>;
template <typename Scalar> using Matrix34 = Eigen::Matrix<Scalar, 3, 4>;

/// Index of a coordinate in the vectors of four (q_theta, q_L, u): [swing, boom, arm, bucket].
enum Joint : int { kSwing = 0, kBoom = 1, kArm = 2, kBucket = 3 };

/// Thrown for misuse detected at set-up time (wrong sizes, NaN, parameters out of range).
/// Numerical outcomes are reported through status values instead and never throw.
class invalid_argument : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

namespace detail {

/// The one cold path that throws; keeps the throwing code out of hot functions.
[[noreturn]] [[gnu::cold]] [[gnu::noinline]] inline void raise(const std::string& what) {
  throw invalid_argument("excaplan: " + what);
}

/// Value of a scalar for branching and reporting (works for AutoDiffScalar and double alike).
template <typename Scalar>
inline double value_of(const Scalar& s) {
  if constexpr (std::is_arithmetic_v<Scalar>) {
    return static_cast<double>(s);
  } else {
    return value_of(s.value());
  }
}

/// A constant with the "shape" of x: for AutoDiffScalar it carries a zero derivative vector of
/// x's size, so results stay coherent (a bare Scalar(c) has an empty derivative vector).
template <typename Scalar>
inline Scalar constant_like(const Scalar& x, double c) noexcept {
  if constexpr (std::is_arithmetic_v<Scalar>) {
    (void)x;
    return Scalar(c);
  } else {
    Scalar r = x;
    r.value() = constant_like(x.value(), c);
    r.derivatives().setZero();
    return r;
  }
}

/// atan2 for any scalar. Eigen's AutoDiffScalar atan2 returns a dynamic-size derivative
/// vector, i.e. one heap allocation per call (43 000 per MPC solve), and Eigen has no AD atan;
/// this one is built from sqrt, asin and acos, each used where its argument is at most 1/√2
/// in magnitude (well conditioned), so every AD order stays fixed-size and exact. The cut is
/// that of std::atan2 (y = 0, x < 0).
template <typename Scalar>
inline Scalar atan2(const Scalar& y, const Scalar& x) {
  if constexpr (std::is_arithmetic_v<Scalar>) {
    return std::atan2(y, x);
  } else {
    using std::acos;
    using std::asin;
    using std::sqrt;
    const double yv = value_of(y), xv = value_of(x);
    if (xv == 0.0 && yv == 0.0) return constant_like(y, std::atan2(yv, xv));  // no direction
    const Scalar r = sqrt(x * x + y * y);
    if (std::abs(xv) >= std::abs(yv)) {
      const Scalar sine = y / r;
      const Scalar a = asin(sine);  // in [-π/4, π/4]
      if (xv > 0.0) return a;
      return constant_like(y, std::signbit(yv) ? -M_PI : M_PI) - a;
    }
    const Scalar cosine = x / r;
    const Scalar a = acos(cosine);  // in [π/4, 3π/4]
    return yv > 0.0 ? a : Scalar(-a);
  }
}

template <typename Derived>
inline bool all_finite(const Eigen::MatrixBase<Derived>& m) {
  // (row, col) access: works for blocks and strided maps, and for AD scalars.
  for (Eigen::Index c = 0; c < m.cols(); ++c)
    for (Eigen::Index r = 0; r < m.rows(); ++r)
      if (!std::isfinite(value_of(m.derived().coeff(r, c)))) return false;
  return true;
}

}  // namespace detail

/// Rotation of a planar point [x, z] by a planar angle t (docs/design.md, Frames and signs): a
/// positive angle turns +x toward -z, as a right-handed rotation about +y.
template <typename Scalar, typename Derived>
inline Vector2<Scalar> rotate(const Scalar& t, const Eigen::MatrixBase<Derived>& p) {
  using std::cos;
  using std::sin;
  const Scalar c = cos(t), s = sin(t);
  return Vector2<Scalar>(c * p(0) + s * p(1), -s * p(0) + c * p(1));
}

/// rotate() for an angle given by its cosine c and sine s, when those are known already.
template <typename Scalar, typename Derived>
inline Vector2<Scalar> rotate(const Scalar& c, const Scalar& s, const Eigen::MatrixBase<Derived>& p) {
  return Vector2<Scalar>(c * p(0) + s * p(1), -s * p(0) + c * p(1));
}

/// d/dt rotate(t, p) = perp(rotate(t, p)): the derivative of a rotated point.
template <typename Derived>
inline Vector2<typename Derived::Scalar> perp(const Eigen::MatrixBase<Derived>& p) {
  return Vector2<typename Derived::Scalar>(p(1), -p(0));
}

/// cross(a, b) = a_x b_z - a_z b_x.
template <typename A, typename B>
inline typename A::Scalar cross2(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b) {
  return a(0) * b(1) - a(1) * b(0);
}

}  // namespace excaplan
