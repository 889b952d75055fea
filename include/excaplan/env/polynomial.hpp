#pragma once
/// @file polynomial.hpp
/// @brief Earth surface and target shape as polynomials in x (eq. (5)), evaluated in any scalar
///        type, and the least-squares fit of a height profile (PolynomialFit).

#include "excaplan/common.hpp"

#include <complex>
#include <initializer_list>
#include <string>
#include <vector>

namespace excaplan {

namespace detail {

std::string format_number(double v);

/// Raises unless c is a non-empty vector of finite numbers; `name` starts the message.
void validate_coefficients(const Eigen::VectorXd& c, const std::string& name);

}  // namespace detail

/// @brief A polynomial p(x) = a_0 + a_1 x + … + a_n x^n with double coefficients (eq. (5)),
///        evaluated in any scalar type (double, AutoDiffScalar) by Horner's rule.
class Polynomial {
 public:
  /// @brief The zero polynomial.
  Polynomial();

  /// @brief p from its coefficients a_0 … a_n (lowest degree first, as in eq. (5)).
  /// @param name starts error messages, e.g. "surface polynomial".
  /// @throws excaplan::invalid_argument if empty or a coefficient is not finite.
  explicit Polynomial(Eigen::VectorXd coefficients, const std::string& name = "polynomial");

  /// @brief p from a list of coefficients a_0 … a_n. @throws as the vector constructor.
  Polynomial(std::initializer_list<double> coefficients);

  /// @brief The coefficients a_0 … a_n.
  const Eigen::VectorXd& coefficients() const noexcept { return a_; }
  /// @brief n, the number of coefficients minus one (zero leading coefficients count).
  int degree() const noexcept { return int(a_.size()) - 1; }

  /// @brief p(x) (eq. (5)) by Horner's rule.
  template <typename Scalar>
  Scalar value(const Scalar& x) const noexcept {
    const Eigen::Index n = a_.size() - 1;
    Scalar r = detail::constant_like(x, a_(n));
    for (Eigen::Index k = n - 1; k >= 0; --k) r = r * x + Scalar(a_(k));
    return r;
  }

  /// @brief p'(x) = Σ k a_k x^{k−1} by Horner's rule.
  template <typename Scalar>
  Scalar derivative(const Scalar& x) const noexcept {
    const Eigen::Index n = a_.size() - 1;
    if (n == 0) return detail::constant_like(x, 0.0);
    Scalar r = detail::constant_like(x, double(n) * a_(n));
    for (Eigen::Index k = n - 1; k >= 1; --k) r = r * x + Scalar(double(k) * a_(k));
    return r;
  }

  /// @brief p''(x) by Horner's rule.
  template <typename Scalar>
  Scalar second_derivative(const Scalar& x) const noexcept {
    const Eigen::Index n = a_.size() - 1;
    if (n <= 1) return detail::constant_like(x, 0.0);
    Scalar r = detail::constant_like(x, double(n) * double(n - 1) * a_(n));
    for (Eigen::Index k = n - 1; k >= 2; --k) r = r * x + Scalar(double(k) * double(k - 1) * a_(k));
    return r;
  }

  /// @brief P(x) = Σ a_k x^{k+1}/(k+1), the antiderivative with P(0) = 0, by Horner's rule.
  template <typename Scalar>
  Scalar antiderivative_value(const Scalar& x) const noexcept {
    const Eigen::Index n = a_.size() - 1;
    Scalar r = detail::constant_like(x, a_(n) / double(n + 1));
    for (Eigen::Index k = n - 1; k >= 0; --k) r = r * x + Scalar(a_(k) / double(k + 1));
    return r * x;
  }

  /// @brief The exact integral ∫_a^b p(x) dx = P(b) − P(a).
  template <typename Scalar>
  Scalar integral(const Scalar& a, const Scalar& b) const noexcept {
    return antiderivative_value(b) - antiderivative_value(a);
  }

  /// @brief p' as a polynomial of degree max(n − 1, 0).
  Polynomial derivative_polynomial() const;

  /// @brief The difference p − q.
  friend Polynomial operator-(const Polynomial& p, const Polynomial& q);

  /// @brief The real roots of p in [lo, hi], ascending (all roots of p in the variable scaled
  ///        to [−1, 1] by the Aberth–Ehrlich iteration, polished by Newton steps). Roots of
  ///        multiplicity m are found with accuracy ~eps^(1/m) and may be reported once or m
  ///        times. The zero polynomial has no reported roots.
  std::vector<double> real_roots(double lo, double hi) const;

  /// @brief The real parts, mapped into [lo, hi], of all complex roots of p whose real part
  ///        lies in [lo, hi]: candidates for extrema of ∫p, a superset of the real roots that
  ///        stays safe for nearly double roots (used by Terrain::check).
  std::vector<double> root_candidates(double lo, double hi) const;

 private:
  static double unscale(double u, double lo, double hi);

  // Newton steps on p, kept only while they reduce |p|.
  double polish(double x) const;

  // Roots of q(u) = p(c + h u), c and h centring [lo, hi] on [−1, 1]: better conditioned
  // than p itself for x far from 0.
  std::vector<std::complex<double>> complex_roots_scaled(double lo, double hi) const;

  Eigen::VectorXd a_;
};

/// @brief A least-squares polynomial fit of a height profile and its error.
struct PolynomialFit {
  Polynomial polynomial;  ///< the fit
  double x_min = 0.0;     ///< fitted range
  double x_max = 0.0;
  double max_above = 0.0;  ///< max(fit − profile) ≥ 0 over the range (nodes and cell midpoints)
  double max_below = 0.0;  ///< max(profile − fit) ≥ 0 over the range
  double rms = 0.0;        ///< root-mean-square of fit − profile at the nodes

  /// @brief The fit lowered by max(0, max_above − tolerance), so that it lies at most
  ///        `tolerance` above the profile at the checked points: a planner using it never
  ///        expects more than `tolerance` of soil where the profile has none, at the price of
  ///        underestimating the surface elsewhere by up to the shift.
  Polynomial lowered(double tolerance = 0.01) const;
  /// @brief The fit raised by max(0, max_below − tolerance), so that it lies at most
  ///        `tolerance` below the profile at the checked points: a planner using it never
  ///        finds more than `tolerance` of soil beyond what it planned for (the machine is
  ///        never asked to cut more than its plan), at the price of cutting air where the fit
  ///        overestimates the surface.
  Polynomial raised(double tolerance = 0.01) const;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/env/polynomial.hxx"
#endif
