// HeightField: the PCHIP surface the planner digs. Value, derivatives and integral against
// finite differences and quadrature, shape preservation at a trench wall, AutoDiff, the
// factories and bad input.
#include "support/finite_diff.hpp"

#include <excaplan/env/height_field.hpp>
#include <excaplan/env/terrain_curve.hpp>

#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <utility>
#include <vector>

using namespace excaplan;

namespace {

// Sloped ground with a trench: x from 3 to 11, non-uniform knots.
HeightField trench_field() {
  const std::vector<std::array<double, 2>> pts{{3.0, 0.3},   {3.7, 0.25},  {4.5, 0.2},  {5.2, 0.16},
                                               {5.5, -1.2},  {6.1, -1.45}, {7.3, -1.5}, {8.0, -1.3},
                                               {8.4, -0.05}, {9.1, -0.1},  {10.0, -0.2}, {11.0, -0.3}};
  return HeightField::from_points(pts, "trench");
}

// Smooth, wavy data on a uniform grid.
HeightField wavy_field() {
  Eigen::VectorXd h(41);
  for (Eigen::Index i = 0; i < h.size(); ++i) {
    const double x = 4.0 + 0.15 * double(i);
    h(i) = 0.4 * std::sin(1.3 * x) - 0.05 * x;
  }
  return HeightField(4.0, 0.15, h, "wavy");
}

// Composite 5-point Gauss–Legendre on m equal pieces of [a, b].
template <typename F>
double gauss(F&& f, double a, double b, int m) {
  static const double xg[5] = {0.0, -0.5384693101056831, 0.5384693101056831, -0.9061798459386640,
                               0.9061798459386640};
  static const double wg[5] = {0.5688888888888889, 0.4786286704993665, 0.4786286704993665, 0.2369268850561891,
                               0.2369268850561891};
  double sum = 0.0;
  const double h = (b - a) / m;
  for (int k = 0; k < m; ++k) {
    const double c = a + (k + 0.5) * h;
    for (int j = 0; j < 5; ++j) sum += wg[j] * f(c + 0.5 * h * xg[j]);
  }
  return 0.5 * h * sum;
}

// Composite Simpson on m (even) pieces.
template <typename F>
double simpson(F&& f, double a, double b, int m) {
  double s = f(a) + f(b);
  for (int i = 1; i < m; ++i) s += (i % 2 ? 4.0 : 2.0) * f(a + (b - a) * i / m);
  return s * (b - a) / (3.0 * m);
}

}  // namespace

TEST_CASE("HeightField interpolates the knots and is C1", "[height_field]") {
  for (const HeightField& f : {trench_field(), wavy_field()}) {
    const Eigen::VectorXd& x = f.knots();
    for (Eigen::Index i = 0; i < f.size(); ++i) CHECK(f.value(x(i)) == Approx(f.heights()(i)).margin(1e-14));
    // Across every interior knot, value and slope are continuous.
    for (Eigen::Index i = 1; i + 1 < f.size(); ++i) {
      const double e = 1e-9;
      CHECK(f.value(x(i) - e) == Approx(f.value(x(i) + e)).margin(1e-8));
      CHECK(f.derivative(x(i) - e) == Approx(f.derivative(x(i) + e)).margin(1e-7));
      CHECK(f.derivative(x(i)) == Approx(f.slopes()(i)).margin(1e-12));
    }
    // Beyond the ends: the end heights, zero slope and curvature.
    CHECK(f.value(f.x_front() - 2.0) == f.heights()(0));
    CHECK(f.value(f.x_back() + 3.0) == f.heights()(f.size() - 1));
    CHECK(f.derivative(f.x_front() - 0.1) == 0.0);
    CHECK(f.derivative(f.x_back() + 0.1) == 0.0);
    CHECK(f.second_derivative(f.x_back() + 0.1) == 0.0);
    CHECK(std::isnan(f.value(std::numeric_limits<double>::quiet_NaN())));
  }
  CHECK(wavy_field().uniform());
  CHECK_FALSE(trench_field().uniform());
}

TEST_CASE("HeightField derivatives against central finite differences", "[height_field]") {
  std::mt19937 rng(3);
  for (const HeightField& f : {trench_field(), wavy_field()}) {
    std::uniform_real_distribution<double> u(f.x_front(), f.x_back());
    for (int r = 0; r < 200; ++r) {
      const double x = u(rng);
      // Keep the stencil inside one cell (the second derivative jumps at knots).
      const Eigen::Index i = f.cell_of(x);
      const double margin = 1e-3;
      if (x - f.knots()(i) < margin || f.knots()(i + 1) - x < margin) continue;
      CHECK(f.derivative(x) ==
            Approx(test::derivative([&](double v) { return f.value(v); }, x)(0)).epsilon(1e-7).margin(1e-7));
      CHECK(f.second_derivative(x) ==
            Approx(test::derivative([&](double v) { return f.derivative(v); }, x)(0)).epsilon(1e-6).margin(1e-6));
      CHECK(f.second_derivative(x) ==
            Approx(test::second_derivative([&](double v) { return f.value(v); }, x)(0)).epsilon(1e-5).margin(1e-5));
    }
  }
}

TEST_CASE("HeightField integral against quadrature, partial cells and reversed limits", "[height_field]") {
  std::mt19937 rng(11);
  for (const HeightField& f : {trench_field(), wavy_field()}) {
    auto z = [&](double v) { return f.value(v); };
    // Quadrature per knot interval (each piece a cubic: 5-point Gauss is exact).
    auto reference = [&](double a, double b) {
      const double sign = b < a ? -1.0 : 1.0;
      if (b < a) std::swap(a, b);
      std::vector<double> br{a};
      for (Eigen::Index i = 0; i < f.size(); ++i)
        if (f.knots()(i) > a && f.knots()(i) < b) br.push_back(f.knots()(i));
      br.push_back(b);
      double s = 0.0;
      for (std::size_t k = 0; k + 1 < br.size(); ++k) s += gauss(z, br[k], br[k + 1], 1);
      return sign * s;
    };
    // Whole range, beyond the ends, partial cells, one cell, reversed.
    const double x0 = f.x_front(), x1 = f.x_back();
    CHECK(f.integral(x0, x1) == Approx(reference(x0, x1)).epsilon(1e-13).margin(1e-13));
    CHECK(f.integral(x0 - 1.5, x1 + 2.0) ==
          Approx(reference(x0, x1) + 1.5 * f.heights()(0) + 2.0 * f.heights()(f.size() - 1)).epsilon(1e-13));
    CHECK(f.integral(x0 - 2.0, x0 - 1.0) == Approx(f.heights()(0)).epsilon(1e-14));
    std::uniform_real_distribution<double> u(x0 - 0.5, x1 + 0.5);
    for (int r = 0; r < 100; ++r) {
      double a = u(rng), b = u(rng);
      if (r % 10 == 0) b = a + 1e-3 * (b - a);  // inside one cell mostly
      const double ac = std::clamp(std::min(a, b), x0, x1), bc = std::clamp(std::max(a, b), x0, x1);
      double expected = reference(ac, bc);
      expected += f.heights()(0) * std::max(0.0, std::min(x0, std::max(a, b)) - std::min(a, b));
      expected += f.heights()(f.size() - 1) * std::max(0.0, std::max(a, b) - std::max(x1, std::min(a, b)));
      if (b < a) expected = -expected;
      CHECK(f.integral(a, b) == Approx(expected).epsilon(1e-12).margin(1e-12));
      CHECK(f.integral(b, a) == Approx(-expected).epsilon(1e-12).margin(1e-12));
      // And against plain composite Simpson on fine pieces, blind to the knots.
      if (a < b && a > x0 && b < x1)
        CHECK(f.integral(a, b) == Approx(simpson(z, a, b, 20000)).epsilon(1e-7).margin(1e-7));
    }
    CHECK(f.integral(6.0, 6.0) == 0.0);
    // d/db ∫_a^b z = z(b) (the antiderivative is consistent with value()).
    for (double b : {4.3, 5.35, 7.9, 10.5}) {
      CHECK(test::derivative([&](double v) { return f.integral(4.0, v); }, b)(0) ==
            Approx(f.value(b)).epsilon(1e-8).margin(1e-8));
    }
  }
}

TEST_CASE("HeightField preserves shape: no overshoot at a step, monotone data stay monotone", "[height_field]") {
  // A trench: flat ground, a vertical-ish wall, a flat floor, a wall, flat ground.
  Eigen::VectorXd x(10), z(10);
  x << 4.0, 4.5, 5.0, 5.05, 5.5, 7.0, 7.45, 7.5, 8.0, 8.5;
  z << 0.0, 0.0, 0.0, -2.0, -2.0, -2.0, -2.0, 0.0, 0.0, 0.0;
  const HeightField f(x, z);
  for (int i = 0; i <= 4000; ++i) {
    const double v = 3.9 + 4.7 * i / 4000.0;
    const double h = f.value(v);
    CHECK(h <= 1e-15);
    CHECK(h >= -2.0 - 1e-15);
    // The floor stays flat and the ground stays flat (slopes zero at local extrema).
    if ((v > 5.5 && v < 7.0) || v < 5.0 || v > 7.5) CHECK(std::abs(h - (v > 5.5 && v < 7.0 ? -2.0 : 0.0)) < 1e-15);
  }
  // Strictly decreasing data: the interpolant never increases.
  Eigen::VectorXd xm(8), zm(8);
  xm << 0.0, 0.3, 0.4, 1.5, 1.6, 2.8, 3.0, 4.0;
  zm << 1.0, 0.99, 0.5, 0.45, -0.8, -0.81, -2.0, -2.05;
  const HeightField m(xm, zm);
  double prev = m.value(0.0);
  for (int i = 1; i <= 4000; ++i) {
    const double v = 4.0 * i / 4000.0;
    CHECK(m.derivative(v) <= 1e-14);
    CHECK(m.value(v) <= prev + 1e-15);
    prev = m.value(v);
  }
}

TEST_CASE("HeightField evaluates with AutoDiffScalar", "[height_field][ad]") {
  using AD = Eigen::AutoDiffScalar<Eigen::VectorXd>;
  const HeightField f = trench_field();
  for (double xv : {3.2, 5.3, 6.5, 8.2, 10.7, 2.0, 12.0}) {
    const AD x(xv, 2, 0);
    const AD v = f.value(x), d = f.derivative(x), s = f.second_derivative(x);
    const AD I = f.integral(AD(4.1, 2, 1), x);
    REQUIRE(v.derivatives().size() == 2);
    CHECK(v.value() == f.value(xv));
    CHECK(v.derivatives()(0) == Approx(f.derivative(xv)).margin(1e-14));
    CHECK(v.derivatives()(1) == 0.0);
    CHECK(d.derivatives()(0) == Approx(f.second_derivative(xv)).margin(1e-13));
    CHECK(s.value() == f.second_derivative(xv));
    CHECK(I.value() == Approx(f.integral(4.1, xv)).epsilon(1e-14));
    CHECK(I.derivatives()(0) == Approx(f.value(xv)).margin(1e-14));
    CHECK(I.derivatives()(1) == Approx(-f.value(4.1)).margin(1e-14));
  }
}

TEST_CASE("HeightField factories: a resampled HeightProfile and a sampled Polynomial", "[height_field]") {
  Eigen::VectorXd h(61);
  for (Eigen::Index i = 0; i < h.size(); ++i) h(i) = 0.1 * std::cos(0.37 * double(i)) - (i > 20 && i < 35 ? 0.8 : 0.0);
  const HeightProfile profile(2.0, 0.1, h);
  // On the profile's own grid the knots are its nodes.
  const HeightField own = HeightField::resample(profile, profile.x_start(), profile.x_end(), profile.spacing());
  REQUIRE(own.size() == profile.size());
  CHECK(own.uniform());
  for (Eigen::Index i = 0; i < own.size(); ++i) {
    CHECK(own.knots()(i) == Approx(profile.x_at(i)).margin(1e-12));
    CHECK(own.value(profile.x_at(i)) == Approx(profile.heights()(i)).margin(1e-13));
  }
  // A finer grid (spacing ≤ 0.05): the knots hold the profile's heights.
  const HeightField fine = HeightField::resample(profile, 3.0, 7.0, 0.05);
  CHECK(fine.size() == 81);
  CHECK(fine.x_front() == 3.0);
  CHECK(fine.x_back() == 7.0);
  for (Eigen::Index i = 0; i < fine.size(); ++i)
    CHECK(fine.heights()(i) == Approx(profile.height(fine.knots()(i))).margin(1e-15));
  // A spacing that does not divide the range: N = ceil(range/spacing), spacing ≤ the bound.
  const HeightField odd = HeightField::resample(profile, 3.0, 4.0, 0.3);
  CHECK(odd.size() == 5);
  // A cubic sampled on any grid is not reproduced (PCHIP is not exact for cubics), but closely.
  const Polynomial p{0.2, -0.1, 0.02};
  const HeightField s = HeightField::sample(p, 4.5, 9.5, 0.05);
  CHECK(s.size() == 101);
  for (double x : {4.52, 6.0, 7.77, 9.49}) CHECK(s.value(x) == Approx(p.value(x)).margin(1e-5));
  CHECK(s.integral(4.5, 9.5) == Approx(p.integral(4.5, 9.5)).epsilon(1e-6));
  // TerrainCurve forwards exactly to either alternative.
  const TerrainCurve cp(p), cs(s);
  CHECK(cp.is_polynomial());
  CHECK(cs.is_height_field());
  CHECK(cp.value(6.3) == p.value(6.3));
  CHECK(cp.integral(5.0, 6.3) == p.integral(5.0, 6.3));
  CHECK(cs.value(6.3) == s.value(6.3));
  CHECK(cs.derivative(6.3) == s.derivative(6.3));
  CHECK(cs.second_derivative(6.3) == s.second_derivative(6.3));
  CHECK(cs.integral(5.0, 6.3) == s.integral(5.0, 6.3));
  CHECK_THROWS_WITH(cp.height_field(), Catch::Contains("is a polynomial"));
  CHECK_THROWS_WITH(cs.polynomial(), Catch::Contains("is a height field"));
  const Eigen::Matrix2Xd pts = cs.sample(5.0, 6.0, 0.1);
  REQUIRE(pts.cols() == 11);
  CHECK(pts(1, 3) == s.value(pts(0, 3)));
  // The plant's profile: the polynomial's own, or the field's heights on that grid.
  const HeightProfile pp = cp.to_profile(0.0, 12.0, 0.02), ps = cs.to_profile(0.0, 12.0, 0.02);
  const HeightProfile ref(p, 0.0, 12.0, 0.02);
  CHECK(pp.heights() == ref.heights());
  REQUIRE(ps.size() == ref.size());
  CHECK(ps.x_start() == ref.x_start());
  CHECK(ps.spacing() == ref.spacing());
  CHECK(ps.heights()(300) == s.value(ref.x_at(300)));
  const HeightField back = cs.to_height_field(5.0, 9.0, 0.1);
  CHECK(back.value(7.0) == Approx(s.value(7.0)).margin(1e-12));
}

TEST_CASE("HeightField rejects bad input with clear messages", "[height_field]") {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Eigen::VectorXd x(3), z(3);
  x << 0.0, 1.0, 2.0;
  z << 0.0, 1.0, 0.5;
  CHECK_NOTHROW(HeightField(x, z));
  CHECK_THROWS_WITH(HeightField(x, Eigen::VectorXd::Zero(2), "terrain.surface"),
                    Catch::Contains("terrain.surface: 3 knots but 2 heights"));
  CHECK_THROWS_WITH(HeightField(Eigen::VectorXd::Zero(1), Eigen::VectorXd::Zero(1)),
                    Catch::Contains("at least two points"));
  Eigen::VectorXd bad = x;
  bad(2) = 1.0;
  CHECK_THROWS_WITH(HeightField(bad, z), Catch::Contains("x must increase (x[2] = 1 after 1)"));
  bad(2) = nan;
  CHECK_THROWS_WITH(HeightField(bad, z), Catch::Contains("point 2 is not finite"));
  Eigen::VectorXd zb = z;
  zb(0) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(HeightField(x, zb), Catch::Contains("point 0 is not finite"));
  CHECK_THROWS_AS(HeightField(0.0, 0.0, z), excaplan::invalid_argument);
  CHECK_THROWS_WITH(HeightField(0.0, -1.0, z), Catch::Contains("spacing must be finite and positive"));
  const HeightProfile profile(0.0, 0.1, Eigen::VectorXd::Zero(11));
  CHECK_THROWS_WITH(HeightField::resample(profile, 1.0, 1.0), Catch::Contains("x0 must be below x1"));
  CHECK_THROWS_WITH(HeightField::resample(profile, 0.0, 1.0, 0.0), Catch::Contains("spacing"));
  CHECK_THROWS_WITH(HeightField::sample(Polynomial{1.0}, 0.0, 1e9, 1e-3), Catch::Contains("more than 1e7 cells"));
  CHECK_THROWS_WITH(HeightField::from_points({{0.0, 0.0}}), Catch::Contains("at least two points"));
  // Two knots: a straight line.
  const HeightField line = HeightField::from_points({{1.0, 2.0}, {3.0, 3.0}});
  CHECK(line.value(2.0) == Approx(2.5));
  CHECK(line.derivative(1.5) == Approx(0.5));
  CHECK(line.second_derivative(1.5) == Approx(0.0).margin(1e-15));
}
