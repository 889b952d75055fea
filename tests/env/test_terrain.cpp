#include "support/finite_diff.hpp"

#include <excaplan/env/terrain.hpp>

#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

using namespace excaplan;

namespace {
double direct(const Eigen::VectorXd& a, double x) {
  double r = 0.0;
  for (Eigen::Index k = 0; k < a.size(); ++k) r += a(k) * std::pow(x, double(k));
  return r;
}
}  // namespace

TEST_CASE("Polynomial value, derivatives and integral", "[polynomial]") {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int n = 0; n <= 6; ++n) {
    Eigen::VectorXd a(n + 1);
    for (int k = 0; k <= n; ++k) a(k) = u(rng);
    const Polynomial p(a);
    CHECK(p.degree() == n);
    for (double x : {-2.0, -0.3, 0.0, 0.7, 4.5, 9.5}) {
      CHECK(p.value(x) == Approx(direct(a, x)).epsilon(1e-12).margin(1e-12));
      CHECK(p.derivative(x) ==
            Approx(test::derivative([&](double v) { return p.value(v); }, x)(0)).epsilon(1e-8).margin(1e-8));
      CHECK(p.second_derivative(x) ==
            Approx(test::derivative([&](double v) { return p.derivative(v); }, x)(0)).epsilon(1e-8).margin(1e-8));
      CHECK(p.derivative_polynomial().value(x) == Approx(p.derivative(x)).epsilon(1e-13).margin(1e-13));
      CHECK(test::derivative([&](double v) { return p.antiderivative_value(v); }, x)(0) ==
            Approx(p.value(x)).epsilon(1e-8).margin(1e-8));
    }
    CHECK(p.antiderivative_value(0.0) == 0.0);
    // Integral against composite Simpson (exact for cubics, very accurate above).
    const double lo = 4.5, hi = 9.5;
    const int m = 2000;
    double simpson = p.value(lo) + p.value(hi);
    for (int i = 1; i < m; ++i) simpson += (i % 2 ? 4.0 : 2.0) * p.value(lo + (hi - lo) * i / m);
    simpson *= (hi - lo) / (3.0 * m);
    CHECK(p.integral(lo, hi) == Approx(simpson).epsilon(1e-11).margin(1e-11));
    CHECK(p.integral(hi, lo) == Approx(-simpson).epsilon(1e-11).margin(1e-11));
  }
  const Polynomial q{1.0, -2.0, 0.5};
  CHECK(q.value(2.0) == Approx(1.0 - 4.0 + 2.0));
  CHECK(q.derivative(2.0) == Approx(-2.0 + 2.0));
  CHECK(Polynomial().value(3.0) == 0.0);
  const Polynomial d = q - Polynomial{0.0, 0.0, 0.0, 1.0};
  CHECK(d.degree() == 3);
  CHECK(d.value(1.5) == Approx(q.value(1.5) - 1.5 * 1.5 * 1.5));
}

TEST_CASE("Polynomial evaluates with AutoDiffScalar", "[polynomial][ad]") {
  using AD = Eigen::AutoDiffScalar<Eigen::VectorXd>;
  const Polynomial p{0.3, -1.2, 0.25, 0.05};
  const AD x(2.0, 2, 0);
  const AD v = p.value(x), d = p.derivative(x), I = p.integral(AD(1.0, 2, 1), x);
  CHECK(v.value() == Approx(p.value(2.0)));
  CHECK(v.derivatives()(0) == Approx(p.derivative(2.0)));
  CHECK(v.derivatives()(1) == 0.0);
  CHECK(d.derivatives()(0) == Approx(p.second_derivative(2.0)));
  CHECK(I.derivatives()(0) == Approx(p.value(2.0)));
  CHECK(I.derivatives()(1) == Approx(-p.value(1.0)));
  // A constant polynomial still returns a coherent derivative vector.
  const AD c = Polynomial{4.0}.value(x), dc = Polynomial{4.0}.derivative(x);
  REQUIRE(c.derivatives().size() == 2);
  CHECK(c.derivatives().isZero());
  REQUIRE(dc.derivatives().size() == 2);
}

TEST_CASE("Polynomial validation and roots", "[polynomial]") {
  CHECK_THROWS_WITH(Polynomial(Eigen::VectorXd()), Catch::Contains("no coefficients"));
  Eigen::VectorXd a(3);
  a << 1.0, std::numeric_limits<double>::quiet_NaN(), 2.0;
  CHECK_THROWS_AS(Polynomial(a), excaplan::invalid_argument);
  CHECK_THROWS_WITH(Polynomial(a), Catch::Contains("non-finite coefficient (a_1"));
  a(1) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(Polynomial(a), excaplan::invalid_argument);
  // (x − 5)(x − 6.5)(x + 1) = x³ − 10.5x² + 21x + 32.5
  const Polynomial p{32.5, 21.0, -10.5, 1.0};
  const auto r = p.real_roots(4.5, 9.5);
  REQUIRE(r.size() == 2);
  CHECK(r[0] == Approx(5.0).epsilon(1e-12));
  CHECK(r[1] == Approx(6.5).epsilon(1e-12));
  CHECK(p.real_roots(-2.0, 10.0).size() == 3);
  CHECK(Polynomial{1.0, 0.0, 1.0}.real_roots(-5.0, 5.0).empty());
  CHECK(Polynomial{2.0}.real_roots(-5.0, 5.0).empty());
}

TEST_CASE("Polynomial::real_roots finds the roots a polynomial was built from", "[polynomial]") {
  // Products of (x − r) and of (x² − 2 Re(z) x + |z|²) with drawn roots, expanded here, and
  // their real roots inside [lo, hi] against the drawn ones; a double root too.
  std::uint64_t state = 12345;
  const auto uniform = [&](double lo, double hi) {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return lo + (hi - lo) * double(state >> 11) * (1.0 / 9007199254740992.0);
  };
  const auto times = [](const std::vector<double>& p, const std::vector<double>& f) {
    std::vector<double> out(p.size() + f.size() - 1, 0.0);
    for (std::size_t i = 0; i < p.size(); ++i)
      for (std::size_t j = 0; j < f.size(); ++j) out[i + j] += p[i] * f[j];
    return out;
  };
  const auto polynomial = [](const std::vector<double>& c) {
    return Polynomial(Eigen::Map<const Eigen::VectorXd>(c.data(), Eigen::Index(c.size())));
  };
  const double lo = 3.0, hi = 11.0;
  const auto check_roots = [&](const std::vector<double>& c, const std::vector<double>& inside) {
    const Polynomial p = polynomial(c);
    const std::vector<double> found = p.real_roots(lo, hi);
    REQUIRE(found.size() == inside.size());
    for (std::size_t i = 0; i < inside.size(); ++i) {
      // A backward-stable finder moves a simple root by about eps sum|c_k r^k| / |p'(r)|, the
      // root's condition in the coefficients (clustered roots of degree 10 reach 1e-8).
      const double r = inside[i];
      double magnitude = 0.0;
      for (std::size_t k = c.size(); k-- > 0;) magnitude = magnitude * r + std::abs(c[k]);
      const double condition = magnitude / std::abs(p.derivative(r));
      INFO("root " << r << ", condition " << condition);
      CHECK(std::abs(found[i] - r) <= 100.0 * 2.2e-16 * condition + 1e-13 * r);
    }
  };
  for (int trial = 0; trial < 200; ++trial) {
    const int real_count = 1 + trial % 6, pair_count = trial % 3;
    std::vector<double> c{uniform(0.5, 2.0) * (trial % 2 ? 1.0 : -1.0)}, expected;
    for (int i = 0; i < real_count; ++i) {
      // Roots at least 0.05 apart, some outside [lo, hi].
      double r = 0.0;
      bool apart = false;
      while (!apart) {
        r = uniform(1.0, 13.0);
        apart = std::all_of(expected.begin(), expected.end(), [&](double e) { return std::abs(e - r) > 0.05; });
      }
      expected.push_back(r);
      c = times(c, {-r, 1.0});
    }
    for (int i = 0; i < pair_count; ++i) {
      const double re = uniform(2.0, 12.0), im = uniform(0.3, 3.0);
      c = times(c, {re * re + im * im, -2.0 * re, 1.0});
    }
    std::sort(expected.begin(), expected.end());
    std::vector<double> inside;
    for (double r : expected)
      if (r >= lo + 1e-6 && r <= hi - 1e-6) inside.push_back(r);
    INFO("trial " << trial << ": degree " << c.size() - 1);
    check_roots(c, inside);
  }
  // (x − 4)² (x − 7): the double root within sqrt(eps) relative, reported once or twice.
  const std::vector<double> d = polynomial(times(times({-4.0, 1.0}, {-4.0, 1.0}), {-7.0, 1.0})).real_roots(lo, hi);
  REQUIRE(d.size() >= 2);
  REQUIRE(d.size() <= 3);
  CHECK(d.front() == Approx(4.0).epsilon(1e-6));
  CHECK(d.back() == Approx(7.0).epsilon(1e-12));
  // Degree 12, all its roots real and inside the interval (Wilkinson's kind: condition ~1e10).
  std::vector<double> wide{1.0}, wide_roots;
  for (int i = 0; i < 12; ++i) {
    wide_roots.push_back(3.5 + 0.6 * i);
    wide = times(wide, {-wide_roots.back(), 1.0});
  }
  check_roots(wide, wide_roots);
}

TEST_CASE("Terrain accepts the shipped scenarios and a target touching the surface", "[terrain]") {
  const Terrain shallow(Polynomial{0.0}, Polynomial{-0.4}, 4.5, 9.5);
  const Terrain deep(Polynomial{0.0}, Polynomial{-3.0}, 4.5, 9.5);
  CHECK(deep.surface_height(5.0) == 0.0);
  CHECK(deep.target_height(5.0) == -3.0);
  CHECK(shallow.smallest_gap().second == Approx(0.4));
  CHECK_NOTHROW(Terrain(Polynomial{0.1, 0.2, -0.03}, Polynomial{0.1, 0.2, -0.03}, 4.5, 9.5));
  CHECK_NOTHROW(Terrain());
  CHECK_NOTHROW(Terrain().check());
  // The target may rise above the surface outside the region.
  CHECK_NOTHROW(Terrain(Polynomial{0.0}, Polynomial{-1.0, 0.1}, 4.5, 9.5));
}

TEST_CASE("Terrain rejects a target above the surface, naming where", "[terrain]") {
  // Target crosses the surface at x = 7: above it on (7, 9.5].
  CHECK_THROWS_AS(Terrain(Polynomial{0.0}, Polynomial{-0.7, 0.1}, 4.5, 9.5), excaplan::invalid_argument);
  CHECK_THROWS_WITH(Terrain(Polynomial{0.0}, Polynomial{-0.7, 0.1}, 4.5, 9.5),
                    Catch::Contains("target above the surface at x = 9.5"));
  // A dip of the gap narrower than the sample spacing (≈ 2.5 cm): gap = (x − 5.0123)² − 1e-6 is
  // negative only on |x − 5.0123| < 1e-3; found through the gap's critical point.
  const Polynomial surface{0.0};
  const double c = 5.0123;
  const Polynomial target{-(c * c - 1e-6), 2.0 * c, -1.0};  // target = −gap
  CHECK_THROWS_WITH(Terrain(surface, target, 4.5, 9.5),
                    Catch::Contains("target above the surface at x = 5.0123"));
}

TEST_CASE("Terrain rejects a bad region and non-finite coefficients", "[terrain]") {
  CHECK_THROWS_WITH(Terrain(Polynomial{0.0}, Polynomial{-1.0}, 9.5, 4.5),
                    Catch::Contains("x_min must be below x_max"));
  CHECK_THROWS_WITH(Terrain(Polynomial{0.0}, Polynomial{-1.0}, 4.5, 4.5),
                    Catch::Contains("x_min must be below x_max"));
  CHECK_THROWS_WITH(Terrain(Polynomial{0.0}, Polynomial{-1.0}, 4.5,
                            std::numeric_limits<double>::quiet_NaN()),
                    Catch::Contains("must be finite"));
  Eigen::VectorXd bad(2), good(1);
  bad << 0.0, std::numeric_limits<double>::quiet_NaN();
  good << -1.0;
  CHECK_THROWS_WITH(Terrain(bad, good, 4.5, 9.5),
                    Catch::Contains("surface polynomial has a non-finite coefficient"));
  CHECK_THROWS_WITH(Terrain(good, bad, 4.5, 9.5),
                    Catch::Contains("target polynomial has a non-finite coefficient"));
  CHECK_THROWS_WITH(Terrain(Eigen::VectorXd(), good, 4.5, 9.5),
                    Catch::Contains("surface polynomial has no coefficients"));
  // Members changed after construction are caught by check().
  Terrain t(Polynomial{0.0}, Polynomial{-1.0}, 4.5, 9.5);
  t.x_max = 4.0;
  CHECK_THROWS_WITH(t.check(), Catch::Contains("x_min must be below x_max"));
  t.x_max = 9.5;
  t.target = Polynomial{0.5};
  CHECK_THROWS_WITH(t.check(), Catch::Contains("target above the surface"));
}

TEST_CASE("Terrain with height fields: check() finds the target above the surface between samples",
          "[terrain][height_field]") {
  // Sloped ground sampled every 0.5 m and a flat-floored trench target as points.
  std::vector<std::array<double, 2>> ground, trench;
  for (int i = 0; i <= 14; ++i) ground.push_back({4.0 + 0.5 * i, 0.2 - 0.05 * (0.5 * i)});
  trench = {{4.0, 0.1}, {5.0, 0.05}, {5.6, -1.0}, {8.4, -1.0}, {9.0, -0.1}, {11.0, -0.3}};
  const HeightField surface = HeightField::from_points(ground, "surface");
  const HeightField target = HeightField::from_points(trench, "target");
  const Terrain t(surface, target, 4.5, 9.5);
  CHECK(t.surface.is_height_field());
  CHECK(t.target.is_height_field());
  CHECK(t.surface_height(6.3) == surface.value(6.3));
  CHECK(t.target_height(7.0) == Approx(-1.0));
  const auto [x, gap] = t.smallest_gap();
  CHECK(gap >= 0.0);
  CHECK(x >= 4.5);

  // A narrow bump of a quadratic target between two of the 200 samples (5.0 and 5.025) and
  // between the surface's knots (5.0 and 5.5): found at its critical point.
  Terrain bump(surface, Polynomial{-5.0}, 4.5, 9.5);
  const double xc = 5.0123, top = surface.value(xc) + 1e-3;
  bump.target = Polynomial{top - 400.0 * xc * xc, 800.0 * xc, -400.0};
  CHECK(bump.target_height(5.0) < bump.surface_height(5.0));
  CHECK(bump.target_height(5.025) < bump.surface_height(5.025));
  const auto [xb, gb] = bump.smallest_gap();
  CHECK(xb == Approx(xc).margin(2e-3));  // the gap's minimum: the bump's top on a sloped surface
  CHECK(gb < -0.9e-3);
  CHECK_THROWS_WITH(bump.check(), Catch::Contains("target above the surface at x = 5.01"));

  // A target knot above the surface between the surface's knots and the samples.
  const HeightField spike = HeightField::from_points(
      {{4.0, -1.0}, {5.011, -1.0}, {5.0123, surface.value(5.0123) + 1e-4}, {5.0136, -1.0}, {11.0, -1.0}});
  CHECK_THROWS_WITH(Terrain(surface, spike, 4.5, 9.5), Catch::Contains("target above the surface at x = 5.0123"));

  // A surface cubic between knots (two height fields with different knots): the critical
  // point of the cubic gap inside a cell.
  const HeightField wavy = HeightField::from_points({{4.0, 0.0}, {4.9, 0.3}, {5.2, -0.2}, {6.0, 0.1}, {10.0, 0.1}});
  const TerrainCurve flat_target = HeightField::from_points({{4.0, -0.25}, {10.0, -0.25}});
  const Terrain w(wavy, flat_target, 4.5, 9.5);
  const auto [xw, gw] = w.smallest_gap();
  CHECK(gw == Approx(0.05).margin(1e-12));  // the minimum is the knot at 5.2 (PCHIP: no undershoot)
  CHECK(xw == Approx(5.2).margin(1e-12));
}
