#pragma once
/// @file phr.hpp
/// @brief The Powell-Hestenes-Rockafellar terms of one inequality and the exact-penalty choice
///        of the best iterate, as used by AlDdp (docs/design.md, AL-DDP solver).

#include <algorithm>

namespace excaplan::solver::detail {

/// @brief PHR term of one inequality: mu/2 max(0, c + lambda/mu)^2 - lambda^2/(2 mu).
inline double phr_term(double c, double lambda, double mu) noexcept {
  const double s = std::max(0.0, lambda + mu * c);
  return (s * s - lambda * lambda) / (2.0 * mu);
}

/// @brief Primal-dual stationarity measure of one inequality: |max(c, -lambda/mu)|, the size
///        of the next multiplier change divided by mu. Zero at a KKT point.
inline double phr_residual(double c, double lambda, double mu) noexcept {
  return c >= 0.0 ? c : std::min(-c, lambda / mu);
}

/// @brief Is `candidate` better than `incumbent` in the exact penalty merit
///        J + weight * max(0, v - tol) (v the largest violation; within the tolerance counts
///        as feasible). With weight > ||lambda*||_1 this merit is exact: its minimiser is the
///        constrained optimum, so it trades violation against cost the way the problem does.
inline bool better_iterate(double viol, double cost, double best_viol, double best_cost, double tol,
                           double weight) noexcept {
  const double a = cost + weight * std::max(0.0, viol - tol);
  const double b = best_cost + weight * std::max(0.0, best_viol - tol);
  if (a != b) return a < b;
  return viol < best_viol;
}

}  // namespace excaplan::solver::detail
