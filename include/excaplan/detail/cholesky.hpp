#pragma once
/// @file cholesky.hpp
/// @brief Small dense solves written out in loops: Cholesky solve and inverse of a symmetric
///        positive definite matrix (the inverse also AlDdp's Q_uu^-1), and a Householder
///        least-squares solve.
///
/// Eigen's LLT, LDLT, inverse() and HouseholderQR instantiate blocked and triangular-product
/// paths meant for large matrices; for the 4 x 4 mass matrices and the few small systems of
/// this library each of them cost GCC about a second of front-end time per translation unit
/// (docs/build-time.md, Eigen's heavy paths), and the loops below are as fast at these sizes.

#include "excaplan/common.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>

namespace excaplan::detail {

/// @brief Lower Cholesky factor of the symmetric positive definite `a` in place (only the lower
///        triangle is read; the strict upper triangle is left as it was). False when a pivot is
///        not positive or not finite. Any scalar type with comparisons and sqrt (AutoDiffScalar).
template <typename Derived>
bool cholesky_in_place(Eigen::MatrixBase<Derived>& a) noexcept {
  using std::sqrt;
  using Scalar = typename Derived::Scalar;
  const Eigen::Index n = a.rows();
  for (Eigen::Index j = 0; j < n; ++j) {
    Scalar d = a(j, j);
    for (Eigen::Index k = 0; k < j; ++k) d -= a(j, k) * a(j, k);
    if (!(d > 0.0) || !std::isfinite(value_of(d))) return false;
    a(j, j) = sqrt(d);
    for (Eigen::Index i = j + 1; i < n; ++i) {
      Scalar v = a(i, j);
      for (Eigen::Index k = 0; k < j; ++k) v -= a(i, k) * a(j, k);
      a(i, j) = v / a(j, j);
    }
  }
  return true;
}

/// @brief Solves L L' x = b in place of b (a vector or the columns of a matrix), L the lower
///        factor of cholesky_in_place().
template <typename DL, typename DB>
void cholesky_solve_in_place(const Eigen::MatrixBase<DL>& l, Eigen::MatrixBase<DB>& b) noexcept {
  const Eigen::Index n = l.rows();
  for (Eigen::Index c = 0; c < b.cols(); ++c) {
    for (Eigen::Index i = 0; i < n; ++i) {  // L y = b
      for (Eigen::Index k = 0; k < i; ++k) b(i, c) -= l(i, k) * b(k, c);
      b(i, c) /= l(i, i);
    }
    for (Eigen::Index i = n - 1; i >= 0; --i) {  // L' x = y
      for (Eigen::Index k = i + 1; k < n; ++k) b(i, c) -= l(k, i) * b(k, c);
      b(i, c) /= l(i, i);
    }
  }
}

/// @brief x = a^-1 b for the symmetric positive definite `a`; false (x unspecified) when `a`
///        is not positive definite.
template <typename DA, typename DB, typename DX>
bool spd_solve(const Eigen::MatrixBase<DA>& a, const Eigen::MatrixBase<DB>& b, Eigen::MatrixBase<DX>& x) noexcept {
  typename DA::PlainObject l = a;
  if (!cholesky_in_place(l)) return false;
  x.derived() = b;
  cholesky_solve_in_place(l, x);
  return true;
}

/// @brief Inverse of the symmetric N x N matrix `a` through its Cholesky factor; false (and
///        `inv` unspecified) when `a` is not positive definite or not finite. L^-1 and
///        L^-T L^-1 are formed directly, using the symmetry of the result.
template <int N>
bool spd_inverse(const Eigen::Matrix<double, N, N>& a, Eigen::Matrix<double, N, N>& inv) noexcept {
  Eigen::Matrix<double, N, N> l = a;  // L, then L^-1 (lower triangle)
  if (!cholesky_in_place(l)) return false;
  for (int j = 0; j < N; ++j) {  // l <- l^-1 (lower), column by column
    l(j, j) = 1.0 / l(j, j);
    for (int i = j + 1; i < N; ++i) {
      double v = 0.0;
      for (int k = j; k < i; ++k) v -= l(i, k) * l(k, j);
      l(i, j) = v / l(i, i);
    }
  }
  for (int i = 0; i < N; ++i) {  // inv = l^-T l^-1
    for (int j = 0; j <= i; ++j) {
      double v = 0.0;
      for (int k = i; k < N; ++k) v += l(k, i) * l(k, j);
      inv(i, j) = v;
      inv(j, i) = v;
    }
  }
  return true;
}

/// @brief Least-squares solution of min |a x - b| for a tall `a` of full column rank, by
///        Householder reflections; false when a column is (numerically) dependent.
inline bool least_squares(Eigen::MatrixXd a, Eigen::VectorXd b, Eigen::VectorXd& x) {
  const Eigen::Index m = a.rows(), n = a.cols();
  if (m < n) return false;
  double scale = 0.0;
  for (Eigen::Index j = 0; j < n; ++j)
    for (Eigen::Index i = 0; i < m; ++i) scale = std::max(scale, std::abs(a(i, j)));
  for (Eigen::Index j = 0; j < n; ++j) {
    double norm = 0.0;
    for (Eigen::Index i = j; i < m; ++i) norm += a(i, j) * a(i, j);
    norm = std::sqrt(norm);
    if (!(norm > 1e-13 * scale)) return false;
    // Reflect column j onto -sign(a_jj) |a_j| e_j (no cancellation in v_j).
    const double alpha = a(j, j) > 0.0 ? -norm : norm;
    a(j, j) -= alpha;
    double vv = 0.0;
    for (Eigen::Index i = j; i < m; ++i) vv += a(i, j) * a(i, j);
    const auto reflect = [&](auto&& col) {
      double s = 0.0;
      for (Eigen::Index i = j; i < m; ++i) s += a(i, j) * col(i);
      s *= 2.0 / vv;
      for (Eigen::Index i = j; i < m; ++i) col(i) -= s * a(i, j);
    };
    for (Eigen::Index c = j + 1; c < n; ++c) reflect(a.col(c));
    reflect(b);
    a(j, j) = alpha;  // R's diagonal; the reflector's other entries are no longer needed
    for (Eigen::Index i = j + 1; i < m; ++i) a(i, j) = 0.0;
  }
  x.resize(n);
  for (Eigen::Index i = n - 1; i >= 0; --i) {
    double v = b(i);
    for (Eigen::Index k = i + 1; k < n; ++k) v -= a(i, k) * x(k);
    x(i) = v / a(i, i);
  }
  return true;
}

}  // namespace excaplan::detail
