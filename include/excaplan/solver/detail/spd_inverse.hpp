#pragma once
/// @file spd_inverse.hpp
/// @brief Cholesky inverse of a small symmetric positive definite matrix (AlDdp's Q_uu).

#include <Eigen/Core>

#include <cmath>

namespace excaplan::solver::detail {

/// @brief Inverse of the symmetric n x n matrix `a` through its Cholesky factor; false (and
///        `inv` unspecified) when `a` is not positive definite or not finite. Written out for
///        the small fixed sizes of Q_uu, where Eigen's triangular solves with a matrix
///        right-hand side take the blocked general path.
template <int N>
bool spd_inverse(const Eigen::Matrix<double, N, N>& a, Eigen::Matrix<double, N, N>& inv) noexcept {
  Eigen::Matrix<double, N, N> l = Eigen::Matrix<double, N, N>::Zero();  // L, then L^-1
  for (int j = 0; j < N; ++j) {
    double d = a(j, j);
    for (int k = 0; k < j; ++k) d -= l(j, k) * l(j, k);
    if (!(d > 0.0) || !std::isfinite(d)) return false;
    l(j, j) = std::sqrt(d);
    for (int i = j + 1; i < N; ++i) {
      double v = a(i, j);
      for (int k = 0; k < j; ++k) v -= l(i, k) * l(j, k);
      l(i, j) = v / l(j, j);
    }
  }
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

}  // namespace excaplan::solver::detail
