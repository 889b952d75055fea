#include <excaplan/env/terrain.hpp>

#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

#include <cmath>
#include <limits>
#include <random>

using namespace excaplan;

namespace {

Eigen::Matrix2Xd path_of(std::initializer_list<std::pair<double, double>> points) {
  Eigen::Matrix2Xd p(2, Eigen::Index(points.size()));
  Eigen::Index k = 0;
  for (const auto& [x, z] : points) p.col(k++) << x, z;
  return p;
}

// The lowest z of a piecewise-linear path over x (+inf where the path does not reach x).
double path_min_at(const Eigen::Matrix2Xd& p, double x) {
  double best = std::numeric_limits<double>::infinity();
  for (Eigen::Index k = 1; k < p.cols(); ++k) {
    const double xa = p(0, k - 1), xb = p(0, k), za = p(1, k - 1), zb = p(1, k);
    const double lo = std::min(xa, xb), hi = std::max(xa, xb);
    if (x < lo - 1e-12 || x > hi + 1e-12) continue;
    if (hi - lo < 1e-12) {
      best = std::min({best, za, zb});
    } else {
      best = std::min(best, za + (x - xa) / (xb - xa) * (zb - za));
    }
  }
  return best;
}

}  // namespace

TEST_CASE("HeightProfile samples a polynomial and interpolates linearly", "[height_profile]") {
  const Polynomial p{0.2, -0.1, 0.03};
  const HeightProfile h(p, 4.0, 10.0, 0.07);
  CHECK(h.x_start() == 4.0);
  CHECK(h.x_end() == Approx(10.0).epsilon(1e-15));
  CHECK(h.spacing() <= 0.07);
  CHECK(h.size() == 87);  // ceil(6 / 0.07) = 86 cells
  for (Eigen::Index i = 0; i < h.size(); ++i) CHECK(h.heights()(i) == Approx(p.value(h.x_at(i))));
  for (Eigen::Index i = 0; i + 1 < h.size(); ++i) {
    const double xm = 0.5 * (h.x_at(i) + h.x_at(i + 1));
    CHECK(h.height(xm) == Approx(0.5 * (h.heights()(i) + h.heights()(i + 1))).epsilon(1e-13));
    CHECK(h.slope(xm) == Approx((h.heights()(i + 1) - h.heights()(i)) / h.spacing()).epsilon(1e-12));
    CHECK(h.height(h.x_at(i)) == Approx(h.heights()(i)).epsilon(1e-13));
  }
  // Beyond the ends: the end heights, zero slope.
  CHECK(h.height(0.0) == h.heights()(0));
  CHECK(h.height(20.0) == h.heights()(h.size() - 1));
  CHECK(h.slope(0.0) == 0.0);
  CHECK(h.slope(20.0) == 0.0);
  CHECK(std::isnan(h.height(std::numeric_limits<double>::quiet_NaN())));
  // An exact spacing gives exact nodes.
  const HeightProfile g(p, 0.0, 1.0, 0.25);
  CHECK(g.size() == 5);
  CHECK(g.spacing() == 0.25);
}

TEST_CASE("HeightProfile height and slope with AutoDiffScalar", "[height_profile][ad]") {
  using AD = Eigen::AutoDiffScalar<Eigen::VectorXd>;
  const HeightProfile h(Polynomial{0.0, 0.0, 0.1}, 0.0, 5.0, 0.1);
  const AD x(2.34, 1, 0);
  const AD z = h.height(x);
  CHECK(z.value() == Approx(h.height(2.34)));
  CHECK(z.derivatives()(0) == Approx(h.slope(2.34)));
  const AD outside = h.height(AD(7.0, 1, 0));
  REQUIRE(outside.derivatives().size() == 1);
  CHECK(outside.derivatives()(0) == 0.0);
}

TEST_CASE("HeightProfile validates its input", "[height_profile]") {
  const Polynomial p{0.0};
  CHECK_THROWS_AS(HeightProfile(p, 5.0, 4.0, 0.1), excaplan::invalid_argument);
  CHECK_THROWS_AS(HeightProfile(p, 4.0, 5.0, 0.0), excaplan::invalid_argument);
  CHECK_THROWS_AS(HeightProfile(p, 4.0, 5.0, std::numeric_limits<double>::quiet_NaN()),
                  excaplan::invalid_argument);
  CHECK_THROWS_AS(HeightProfile(0.0, 0.1, Eigen::VectorXd::Zero(1)), excaplan::invalid_argument);
  CHECK_THROWS_AS(HeightProfile(0.0, -0.1, Eigen::VectorXd::Zero(3)), excaplan::invalid_argument);
  Eigen::VectorXd bad = Eigen::VectorXd::Zero(3);
  bad(1) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(HeightProfile(0.0, 0.1, bad), Catch::Contains("not finite"));
}

TEST_CASE("HeightProfile cut lowers only where the path is below the surface", "[height_profile]") {
  const Polynomial p{0.3, -0.05};  // slightly sloped ground
  HeightProfile h(p, 0.0, 10.0, 0.1);
  const HeightProfile before = h;
  // Enters above the ground, dips below, leaves above; runs toward the cabin and turns back.
  const Eigen::Matrix2Xd path =
      path_of({{7.05, 0.6}, {5.0, -0.5}, {3.02, -0.45}, {3.6, -0.2}, {2.0, 0.8}});
  const double removed = h.cut(path);
  int lowered = 0, untouched = 0;
  for (Eigen::Index i = 0; i < h.size(); ++i) {
    const double expected = std::min(before.heights()(i), path_min_at(path, h.x_at(i)));
    CHECK(h.heights()(i) == Approx(expected).margin(1e-12));
    if (h.heights()(i) < before.heights()(i)) {
      ++lowered;
    } else {
      ++untouched;
    }
    CHECK(h.heights()(i) <= before.heights()(i));
  }
  CHECK(lowered > 20);
  CHECK(untouched > 20);
  CHECK(removed == Approx(before.volume_between(h, 0.0, 10.0)).epsilon(1e-12));
  CHECK(removed > 0.5);
  // Cutting again along the same path removes nothing; a path in the air removes nothing.
  const HeightProfile once = h;
  CHECK(h.cut(path) == 0.0);
  CHECK(h.heights() == once.heights());
  CHECK(h.cut(path_of({{9.0, 2.0}, {1.0, 2.0}})) == 0.0);
  CHECK(h.heights() == once.heights());
  // Non-finite columns break the path: only the finite segments cut.
  HeightProfile g(p, 0.0, 10.0, 0.1);
  Eigen::Matrix2Xd broken = path_of({{8.0, -1.0}, {7.0, -1.0}, {6.0, 0.0}, {5.0, -1.0}});
  broken(1, 2) = std::numeric_limits<double>::quiet_NaN();
  g.cut(broken);
  CHECK(g.height(7.5) == Approx(-1.0));
  CHECK(g.height(6.0) == Approx(p.value(6.0)));
  CHECK(g.height(5.5) == Approx(p.value(5.5)));
}

TEST_CASE("HeightProfile cut and volume_between of trenches are exact", "[height_profile]") {
  const Polynomial flat{0.0};
  SECTION("trapezoidal trench with walls on the grid") {
    HeightProfile h(flat, 0.0, 8.0, 0.1);
    const HeightProfile before = h;
    const double removed = h.cut(path_of({{4.5, 0.0}, {4.0, -1.0}, {2.5, -1.0}, {2.0, 0.0}}));
    const double exact = 0.5 * (2.5 + 1.5) * 1.0;
    CHECK(removed == Approx(exact).epsilon(1e-12));
    CHECK(before.volume_between(h, 0.0, 8.0) == Approx(exact).epsilon(1e-12));
    CHECK(before.volume_between(h, -5.0, 20.0) == Approx(exact).epsilon(1e-12));
    CHECK(h.volume_between(before, 0.0, 8.0) == Approx(-exact).epsilon(1e-12));
    CHECK(before.volume_between(h, 2.5, 4.0) == Approx(1.5).epsilon(1e-12));  // the flat bottom
    CHECK(before.volume_between(h, 4.0, 2.5) == Approx(-1.5).epsilon(1e-12));
    CHECK(before.volume_between(h, 3.0, 3.0) == 0.0);
  }
  SECTION("rectangular trench: vertical walls become one-cell slopes") {
    HeightProfile h(flat, 0.0, 8.0, 0.25);
    const HeightProfile before = h;
    const double removed = h.cut(path_of({{5.0, 0.0}, {5.0, -0.8}, {3.0, -0.8}, {3.0, 0.0}}));
    CHECK(h.height(3.0) == Approx(-0.8));
    CHECK(h.height(5.0) == Approx(-0.8));
    CHECK(h.height(2.75) == 0.0);
    CHECK(h.height(5.25) == 0.0);
    const double exact = 0.8 * 2.0 + 0.8 * 0.25;  // the box plus two half-cell triangles
    CHECK(removed == Approx(exact).epsilon(1e-12));
    CHECK(before.volume_between(h, 0.0, 8.0) == Approx(exact).epsilon(1e-12));
    // Defined directly on a finer grid, the same box has narrower smeared walls.
    Eigen::VectorXd fine = Eigen::VectorXd::Zero(801);
    fine.segment(300, 201).setConstant(-0.8);
    const HeightProfile after_fine(0.0, 0.01, fine);
    CHECK(before.volume_between(after_fine, 0.0, 8.0) == Approx(0.8 * 2.0 + 0.8 * 0.01).epsilon(1e-12));
  }
}

TEST_CASE("HeightProfile integral and volume_between are exact across different grids",
          "[height_profile]") {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::VectorXd a(61), b(41);
  for (auto& v : a) v = u(rng);
  for (auto& v : b) v = u(rng);
  const HeightProfile pa(1.0, 0.1, a);   // [1, 7]
  const HeightProfile pb(1.5, 0.15, b);  // [1.5, 7.5]
  // All breakpoints are multiples of 0.05: the trapezoid rule on that grid is exact.
  const double x0 = 0.55, x1 = 8.2;
  double ref = 0.0;
  const int n = int(std::lround((x1 - x0) / 0.05));
  for (int i = 0; i < n; ++i) {
    const double l = x0 + 0.05 * i, r = x0 + 0.05 * (i + 1);
    ref += 0.5 * 0.05 * ((pa.height(l) - pb.height(l)) + (pa.height(r) - pb.height(r)));
  }
  CHECK(pa.volume_between(pb, x0, x1) == Approx(ref).epsilon(1e-12));
  CHECK(pa.integral(1.0, 7.0) ==
        Approx(0.1 * (a.sum() - 0.5 * (a(0) + a(60)))).epsilon(1e-12));
  // Integral of a sampled polynomial converges as O(dx²).
  const Polynomial p{0.1, 0.4, -0.05};
  const HeightProfile hp(p, 4.5, 9.5, 0.01);
  CHECK(std::abs(hp.integral(4.5, 9.5) - p.integral(4.5, 9.5)) < 5e-6);
}

TEST_CASE("HeightProfile polynomial refit and its error", "[height_profile]") {
  SECTION("a sampled polynomial is recovered") {
    const Polynomial p{-0.5, 0.6, -0.12, 0.006};
    const HeightProfile h(p, 4.5, 9.5, 0.02);
    const PolynomialFit fit = h.to_polynomial_fit(3);
    CHECK(fit.polynomial.degree() == 3);
    CHECK(fit.max_above < 1e-4);
    CHECK(fit.max_below < 1e-4);
    for (double x = 4.5; x <= 9.5; x += 0.1) CHECK(fit.polynomial.value(x) == Approx(p.value(x)).margin(1e-4));
    // Through the Terrain check, as the global planner will use it.
    CHECK_NOTHROW(Terrain(fit.polynomial, Polynomial{-3.0}, 4.5, 9.5));
  }
  SECTION("a cut surface: the error is reported, lowered() stays within 1 cm above, raised() within 1 cm below") {
    HeightProfile h(Polynomial{0.0}, 3.0, 11.0, 0.05);
    h.cut(path_of({{8.5, 0.0}, {7.5, -0.6}, {6.0, -0.7}, {5.0, 0.0}}));
    const PolynomialFit fit = h.to_polynomial_fit(6, 4.5, 9.5);
    CHECK(fit.x_min == 4.5);
    CHECK(fit.x_max == 9.5);
    CHECK(fit.max_above > 0.01);  // a degree-6 polynomial cannot follow the trench corners
    CHECK(fit.max_below > 0.01);
    CHECK(fit.rms < 0.1);
    CHECK(fit.rms <= std::max(fit.max_above, fit.max_below));
    const Polynomial low = fit.lowered(0.01);
    double worst = -1.0;
    for (Eigen::Index i = 0; i < h.size(); ++i) {
      const double x = h.x_at(i);
      if (x < 4.5 || x > 9.5) continue;
      worst = std::max(worst, low.value(x) - h.height(x));
    }
    CHECK(worst <= 0.01 + 1e-12);
    CHECK(worst >= 0.01 - 1e-3);  // tight: lowered no more than needed
    // raised(): at most 1 cm below the profile anywhere, and no higher than needed.
    const Polynomial high = fit.raised(0.01);
    double deepest = -1.0;
    for (Eigen::Index i = 0; i < h.size(); ++i) {
      const double x = h.x_at(i);
      if (x < 4.5 || x > 9.5) continue;
      deepest = std::max(deepest, h.height(x) - high.value(x));
    }
    CHECK(deepest <= 0.01 + 1e-12);
    CHECK(deepest >= 0.01 - 1e-3);
    // A higher degree follows the cut more closely.
    CHECK(h.to_polynomial_fit(12, 4.5, 9.5).rms < fit.rms);
  }
  SECTION("bad requests") {
    const HeightProfile h(Polynomial{0.0}, 0.0, 1.0, 0.25);  // 5 nodes
    CHECK_THROWS_AS(h.to_polynomial_fit(-1), excaplan::invalid_argument);
    CHECK_THROWS_AS(h.to_polynomial_fit(5), excaplan::invalid_argument);
    CHECK_NOTHROW(h.to_polynomial_fit(4));
    CHECK_THROWS_AS(h.to_polynomial_fit(2, -1.0, 0.5), excaplan::invalid_argument);
    CHECK_THROWS_AS(h.to_polynomial_fit(2, 0.6, 0.5), excaplan::invalid_argument);
  }
}

TEST_CASE("deposit raises the profile by exactly the given area", "[terrain][height_profile]") {
  HeightProfile h(Polynomial{0.1, -0.02}, 0.0, 12.0, 0.02);
  const double I0 = h.integral(h.x_start(), h.x_end());
  double total = 0.0;
  // Inside, across a node-free window, at and beyond both ends.
  for (const Eigen::Vector3d& c : {Eigen::Vector3d(5.0, 5.1, 0.037), Eigen::Vector3d(7.3, 7.2, 1e-3),
                                   Eigen::Vector3d(3.001, 3.009, 0.02), Eigen::Vector3d(-0.05, 0.05, 0.01),
                                   Eigen::Vector3d(11.95, 12.5, 0.02), Eigen::Vector3d(13.0, 13.1, 0.003),
                                   Eigen::Vector3d(-2.0, -1.0, 0.004)}) {
    const Eigen::VectorXd before = h.heights();
    CHECK(h.deposit(c(0), c(1), c(2)) == c(2));
    total += c(2);
    CHECK(h.integral(h.x_start(), h.x_end()) - I0 == Approx(total).epsilon(1e-12));
    CHECK((h.heights() - before).minCoeff() >= 0.0);
  }
  // Only the nodes of the window rise, all by the same height.
  HeightProfile g(Polynomial{0.0}, 0.0, 1.0, 0.1);
  g.deposit(0.3, 0.5, 0.06);
  const Eigen::VectorXd& z = g.heights();
  for (Eigen::Index i = 0; i < z.size(); ++i) CHECK(z(i) == Approx(i >= 3 && i <= 5 ? 0.2 : 0.0).margin(1e-15));
  // Nothing for a bad area or window.
  const Eigen::VectorXd kept = g.heights();
  CHECK(g.deposit(0.3, 0.5, -1.0) == 0.0);
  CHECK(g.deposit(0.3, 0.5, std::numeric_limits<double>::quiet_NaN()) == 0.0);
  CHECK(g.deposit(std::numeric_limits<double>::infinity(), 0.5, 1.0) == 0.0);
  CHECK(g.heights() == kept);
}
