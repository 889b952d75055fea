#pragma once
/// @file polynomial.hxx
/// @brief Definitions of polynomial.hpp (included by it in header-only mode; compiled by
///        src/env/polynomial.cpp into excaplan::compiled otherwise).
#include "excaplan/env/polynomial.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace excaplan {

namespace detail {

EXCAPLAN_INLINE std::string format_number(double v) {
  std::ostringstream os;
  os.precision(6);
  os << v;
  return os.str();
}

EXCAPLAN_INLINE void validate_coefficients(const Eigen::VectorXd& c, const std::string& name) {
  if (c.size() == 0) raise(name + " has no coefficients");
  for (Eigen::Index k = 0; k < c.size(); ++k)
    if (!std::isfinite(c(k)))
      raise(name + " has a non-finite coefficient (a_" + std::to_string(k) + " = " +
            format_number(c(k)) + ")");
}

// All complex roots of sum_i c_i u^i (c_m != 0) by the Aberth–Ehrlich iteration: Newton steps
// on every root at once, each deflated by the others (cubic convergence for simple roots).
// A root stops moving once p(z) is within a few roundoffs of the sum of |c_i z^i|, the most
// any root of the polynomial can achieve in double. It replaces the companion matrix's
// eigenvalues, which cost a header-only user several seconds to compile (docs/build-time.md).
EXCAPLAN_INLINE std::vector<std::complex<double>> aberth_roots(const Eigen::VectorXd& c) {
  using C = std::complex<double>;
  const Eigen::Index m = c.size() - 1;
  std::vector<C> z(static_cast<std::size_t>(m));
  std::vector<bool> done(static_cast<std::size_t>(m), false);
  // Start on a circle of the Fujiwara bound's radius, turned off the real axis so that no two
  // starts are conjugates of each other.
  double radius = 0.0;
  for (Eigen::Index i = 0; i < m; ++i)
    radius = std::max(radius, std::pow(std::abs(c(i) / c(m)), 1.0 / double(m - i)));
  radius = radius > 0.0 ? 2.0 * radius : 1.0;
  for (Eigen::Index k = 0; k < m; ++k)
    z[std::size_t(k)] = std::polar(radius, 2.0 * M_PI * double(k) / double(m) + 0.4);
  constexpr double eps = std::numeric_limits<double>::epsilon();
  for (int iteration = 0; iteration < 500; ++iteration) {
    bool moving = false;
    for (std::size_t k = 0; k < z.size(); ++k) {
      if (done[k]) continue;
      C p = c(m), dp = 0.0;
      double bound = std::abs(c(m));
      const double r = std::abs(z[k]);
      for (Eigen::Index i = m - 1; i >= 0; --i) {
        dp = dp * z[k] + p;
        p = p * z[k] + c(i);
        bound = bound * r + std::abs(c(i));
      }
      if (std::abs(p) <= 4.0 * eps * bound) {
        done[k] = true;
        continue;
      }
      C s = 0.0;
      for (std::size_t j = 0; j < z.size(); ++j)
        if (j != k) s += 1.0 / (z[k] - z[j]);
      const C denominator = dp - p * s;
      // A zero denominator is a saddle of the deflated Newton map: step off it.
      const C w = std::abs(denominator) > 0.0 ? p / denominator : C(eps * (1.0 + r), eps * (1.0 + r));
      z[k] -= w;
      moving = true;
    }
    if (!moving) break;
  }
  return z;
}

}  // namespace detail

EXCAPLAN_INLINE Polynomial::Polynomial() : a_(Eigen::VectorXd::Zero(1)) {}

EXCAPLAN_INLINE Polynomial::Polynomial(Eigen::VectorXd coefficients, const std::string& name)
    : a_(std::move(coefficients)) {
  detail::validate_coefficients(a_, name);
}

EXCAPLAN_INLINE Polynomial::Polynomial(std::initializer_list<double> coefficients)
    : Polynomial(Eigen::Map<const Eigen::VectorXd>(coefficients.begin(),
                                                   Eigen::Index(coefficients.size()))) {}

EXCAPLAN_INLINE Polynomial Polynomial::derivative_polynomial() const {
  if (a_.size() == 1) return Polynomial();
  Eigen::VectorXd d(a_.size() - 1);
  for (Eigen::Index k = 1; k < a_.size(); ++k) d(k - 1) = double(k) * a_(k);
  return Polynomial(std::move(d));
}

EXCAPLAN_INLINE Polynomial operator-(const Polynomial& p, const Polynomial& q) {
  Eigen::VectorXd d = Eigen::VectorXd::Zero(std::max(p.a_.size(), q.a_.size()));
  d.head(p.a_.size()) += p.a_;
  d.head(q.a_.size()) -= q.a_;
  return Polynomial(std::move(d));
}

EXCAPLAN_INLINE std::vector<double> Polynomial::real_roots(double lo, double hi) const {
  std::vector<double> roots;
  for (const auto& z : complex_roots_scaled(lo, hi)) {
    if (std::abs(z.imag()) > 1e-7 * (1.0 + std::abs(z.real()))) continue;
    const double x = polish(unscale(z.real(), lo, hi));
    if (x >= lo && x <= hi) roots.push_back(x);
  }
  std::sort(roots.begin(), roots.end());
  return roots;
}

EXCAPLAN_INLINE std::vector<double> Polynomial::root_candidates(double lo, double hi) const {
  std::vector<double> out;
  for (const auto& z : complex_roots_scaled(lo, hi)) {
    const double x = unscale(z.real(), lo, hi);
    if (x >= lo && x <= hi) out.push_back(x);
    const double xp = polish(x);
    if (xp >= lo && xp <= hi) out.push_back(xp);
  }
  return out;
}

EXCAPLAN_INLINE double Polynomial::unscale(double u, double lo, double hi) {
  return 0.5 * (lo + hi) + 0.5 * (hi - lo) * u;
}

EXCAPLAN_INLINE double Polynomial::polish(double x) const {
  for (int it = 0; it < 4; ++it) {
    const double f = value(x), df = derivative(x);
    if (!(df != 0.0)) break;
    const double xn = x - f / df;
    if (!(std::abs(value(xn)) < std::abs(f))) break;
    x = xn;
  }
  return x;
}

EXCAPLAN_INLINE std::vector<std::complex<double>> Polynomial::complex_roots_scaled(double lo, double hi) const {
  const double c = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
  const Eigen::Index n = a_.size() - 1;
  // Horner on polynomials: q ← q (c + h u) + a_k.
  Eigen::VectorXd q = Eigen::VectorXd::Zero(n + 1);
  q(0) = a_(n);
  for (Eigen::Index k = n - 1; k >= 0; --k) {
    Eigen::VectorXd next = Eigen::VectorXd::Zero(n + 1);
    for (Eigen::Index j = 0; j < n; ++j) {
      next(j) += c * q(j);
      next(j + 1) += h * q(j);
    }
    next(0) += a_(k);
    q = next;
  }
  const double scale = q.cwiseAbs().maxCoeff();
  Eigen::Index m = n;
  while (m > 0 && std::abs(q(m)) <= 1e-14 * scale) --m;
  std::vector<std::complex<double>> out;
  if (m == 0 || !(scale > 0.0)) return out;
  return detail::aberth_roots(q.head(m + 1));
}

EXCAPLAN_INLINE Polynomial PolynomialFit::lowered(double tolerance) const {
  Eigen::VectorXd c = polynomial.coefficients();
  c(0) -= std::max(0.0, max_above - tolerance);
  return Polynomial(std::move(c));
}

EXCAPLAN_INLINE Polynomial PolynomialFit::raised(double tolerance) const {
  Eigen::VectorXd c = polynomial.coefficients();
  c(0) += std::max(0.0, max_below - tolerance);
  return Polynomial(std::move(c));
}

}  // namespace excaplan
