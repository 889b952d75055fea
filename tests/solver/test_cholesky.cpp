// The small dense solves of excaplan/detail/cholesky.hpp against Eigen's own decompositions.
// Those are what the library avoids for their compile time (docs/build-time.md), so this file is
// its own translation unit in a unity build of the tests.
#include "excaplan/detail/cholesky.hpp"

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <catch2/catch.hpp>

#include <limits>
#include <random>

namespace {

Eigen::MatrixXd random_spd(std::mt19937& rng, int n, double condition) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::MatrixXd g(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) g(i, j) = u(rng);
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(g);
  const Eigen::MatrixXd q = qr.householderQ();
  Eigen::VectorXd d(n);
  for (int i = 0; i < n; ++i) d(i) = std::pow(condition, n == 1 ? 0.0 : double(i) / (n - 1));
  return q * d.asDiagonal() * q.transpose();
}

template <int N>
void check_inverse(const Eigen::MatrixXd& a, double condition) {
  const Eigen::Matrix<double, N, N> fixed = a;
  Eigen::Matrix<double, N, N> inv;
  REQUIRE(excaplan::detail::spd_inverse<N>(fixed, inv));
  CHECK((fixed * inv - Eigen::Matrix<double, N, N>::Identity()).norm() <= 1e-12 * condition);
}

}  // namespace

TEST_CASE("spd_solve and spd_inverse agree with Eigen's LLT on random positive definite systems") {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + trial % 6;
    const double condition = std::pow(10.0, trial % 7);  // up to 1e6
    const Eigen::MatrixXd a = random_spd(rng, n, condition);
    Eigen::MatrixXd b(n, 3);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < 3; ++j) b(i, j) = u(rng);
    Eigen::MatrixXd x;
    REQUIRE(excaplan::detail::spd_solve(a, b, x));
    const Eigen::MatrixXd ref = a.llt().solve(b);
    CHECK((x - ref).norm() <= 1e-12 * condition * ref.norm());
    CHECK((a * x - b).norm() <= 1e-12 * condition * b.norm());
    switch (n) {  // spd_inverse is for fixed sizes
      case 1: check_inverse<1>(a, condition); break;
      case 2: check_inverse<2>(a, condition); break;
      case 3: check_inverse<3>(a, condition); break;
      case 4: check_inverse<4>(a, condition); break;
      case 5: check_inverse<5>(a, condition); break;
      default: check_inverse<6>(a, condition); break;
    }
  }
  // Fixed sizes, as the mass matrices use them.
  const Eigen::Matrix4d m = random_spd(rng, 4, 50.0);
  const Eigen::Vector4d rhs(1.0, -2.0, 0.5, 3.0);
  Eigen::Vector4d x;
  REQUIRE(excaplan::detail::spd_solve(m, rhs, x));
  CHECK((m * x - rhs).norm() <= 1e-12 * rhs.norm() * 50.0);
}

TEST_CASE("spd_solve rejects matrices that are not positive definite") {
  Eigen::Matrix3d indefinite;
  indefinite << 2.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 3.0;
  Eigen::Matrix3d singular = Eigen::Matrix3d::Ones();
  Eigen::Matrix3d not_finite = Eigen::Matrix3d::Identity();
  not_finite(1, 1) = std::numeric_limits<double>::quiet_NaN();
  const Eigen::Vector3d b(1.0, 2.0, 3.0);
  Eigen::Vector3d x;
  Eigen::Matrix3d inv;
  for (const Eigen::Matrix3d& a : {indefinite, singular, not_finite}) {
    CHECK_FALSE(excaplan::detail::spd_solve(a, b, x));
    CHECK_FALSE(excaplan::detail::spd_inverse(a, inv));
  }
}

TEST_CASE("least_squares reaches Householder QR's residual and recovers exact solutions") {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 100; ++trial) {
    const int n = 1 + trial % 8, m = n + trial % 13;
    Eigen::MatrixXd a(m, n);
    Eigen::VectorXd b(m), x_true(n);
    for (int i = 0; i < m; ++i) {
      // Vandermonde rows on [-1, 1], as the polynomial fit builds them, for half the trials.
      const double t = u(rng);
      for (int j = 0; j < n; ++j) a(i, j) = trial % 2 == 0 ? std::pow(t, j) : u(rng);
    }
    for (int j = 0; j < n; ++j) x_true(j) = u(rng);
    for (int i = 0; i < m; ++i) b(i) = u(rng);
    const Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
    const Eigen::VectorXd r_diag = qr.matrixQR().diagonal().cwiseAbs();
    Eigen::VectorXd x;
    if (!excaplan::detail::least_squares(a, b, x)) {
      // Only a (numerically) rank-deficient draw may be refused.
      CHECK(r_diag.minCoeff() <= 1e-10 * r_diag.maxCoeff());
      continue;
    }
    // The least-squares residual is the smallest there is: no larger than QR's, and orthogonal
    // to the columns.
    const Eigen::VectorXd ref = qr.solve(b);
    const double residual = (a * x - b).norm(), best = (a * ref - b).norm();
    CHECK(residual <= best * (1.0 + 1e-10) + 1e-12 * b.norm());
    CHECK((a.transpose() * (a * x - b)).norm() <= 1e-10 * a.norm() * (a.norm() * x.norm() + b.norm()));
    Eigen::VectorXd x_exact;
    REQUIRE(excaplan::detail::least_squares(a, a * x_true, x_exact));
    CHECK((a * x_exact - a * x_true).norm() <= 1e-12 * a.norm() * x_true.norm());
  }
  Eigen::MatrixXd dependent(4, 2);
  dependent << 1, 2, 2, 4, 3, 6, 4, 8;
  Eigen::VectorXd x;
  CHECK_FALSE(excaplan::detail::least_squares(dependent, Eigen::VectorXd::Ones(4), x));
  CHECK_FALSE(excaplan::detail::least_squares(Eigen::MatrixXd::Ones(2, 3), Eigen::VectorXd::Ones(2), x));
}
