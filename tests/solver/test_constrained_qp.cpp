// Box- and state-constrained double integrator against an independent dense QP solution
// (Mehrotra predictor-corrector interior point on the condensed problem), plus the KKT
// properties of the multipliers and the per-family violation report.
#include <catch2/catch.hpp>

#include "solver/problems.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <vector>

using namespace solver_test;
using excaplan::solver::AlDdp;
using excaplan::solver::Status;

namespace {

/// min 1/2 U'HU + g'U  s.t.  G U <= h, by a primal-dual interior point (Mehrotra).
struct DenseQp {
  Eigen::MatrixXd H, G;
  Eigen::VectorXd g, h;
  Eigen::VectorXd U, z, s;

  bool solve() {
    const Eigen::Index n = H.rows(), m = G.rows();
    U = Eigen::VectorXd::Zero(n);
    s = (h - G * U).cwiseMax(1.0);
    z = Eigen::VectorXd::Ones(m);
    const auto max_step = [](const Eigen::VectorXd& v, const Eigen::VectorXd& dv) {
      double a = 1.0;
      for (Eigen::Index i = 0; i < v.size(); ++i)
        if (dv(i) < 0.0) a = std::min(a, -v(i) / dv(i));
      return a;
    };
    for (int it = 0; it < 100; ++it) {
      const Eigen::VectorXd rd = H * U + g + G.transpose() * z;
      const Eigen::VectorXd rp = G * U + s - h;
      const double mu = s.dot(z) / static_cast<double>(m);
      if (rd.lpNorm<Eigen::Infinity>() < 1e-11 && rp.lpNorm<Eigen::Infinity>() < 1e-11 && mu < 1e-13)
        return true;
      const Eigen::VectorXd w = z.cwiseQuotient(s);
      const Eigen::MatrixXd M = H + G.transpose() * w.asDiagonal() * G;
      const Eigen::LLT<Eigen::MatrixXd> llt(M);
      // Newton direction for the complementarity residual rc (s.z target).
      const auto direction = [&](const Eigen::VectorXd& rc, Eigen::VectorXd& du,
                                 Eigen::VectorXd& dz, Eigen::VectorXd& ds) {
        du = llt.solve(-rd - G.transpose() * (w.cwiseProduct(rp)) +
                       G.transpose() * rc.cwiseQuotient(s));
        dz = w.cwiseProduct(G * du + rp) - rc.cwiseQuotient(s);
        ds = -rp - G * du;
      };
      Eigen::VectorXd du, dz, ds;
      direction(s.cwiseProduct(z), du, dz, ds);
      const double a_aff = std::min(max_step(s, ds), max_step(z, dz));
      const double mu_aff = (s + a_aff * ds).dot(z + a_aff * dz) / static_cast<double>(m);
      const double sigma = std::pow(mu_aff / mu, 3.0);
      const Eigen::VectorXd rc = s.cwiseProduct(z) + ds.cwiseProduct(dz) -
                                 Eigen::VectorXd::Constant(m, sigma * mu);
      direction(rc, du, dz, ds);
      const double a = 0.99 * std::min(max_step(s, ds), max_step(z, dz));
      U += a * du;
      z += a * dz;
      s += a * ds;
    }
    return false;
  }
};

/// Condensed QP of the DoubleIntegrator problem: the decision is U = [u_0 .. u_{N-1}].
/// Rows: 2 input bounds per stage, the velocity bound of x_1..x_N (x_0 is fixed).
struct CondensedProblem {
  DenseQp qp;
  Eigen::MatrixXd Phi, Gamma;  // X = Phi x0 + Gamma U, X = [x_0; ...; x_N]

  CondensedProblem(const DoubleIntegrator& p, int n, const Eigen::Vector2d& x0) {
    const Eigen::Matrix2d A = p.A();
    const Eigen::Vector2d B = p.B();
    Phi = Eigen::MatrixXd::Zero(2 * (n + 1), 2);
    Gamma = Eigen::MatrixXd::Zero(2 * (n + 1), n);
    Eigen::Matrix2d Ak = Eigen::Matrix2d::Identity();
    for (int k = 0; k <= n; ++k) {
      Phi.block(2 * k, 0, 2, 2) = Ak;
      Ak = A * Ak;
      for (int j = 0; j < k; ++j) {
        Eigen::Matrix2d Apow = Eigen::Matrix2d::Identity();
        for (int i = 0; i < k - 1 - j; ++i) Apow = A * Apow;
        Gamma.block(2 * k, j, 2, 1) = Apow * B;
      }
    }
    Eigen::MatrixXd W = Eigen::MatrixXd::Zero(2 * (n + 1), 2 * (n + 1));
    Eigen::VectorXd Xr(2 * (n + 1));
    for (int k = 0; k <= n; ++k) {
      W.block(2 * k, 2 * k, 2, 2) = (k == n ? p.terminal_scale : 1.0) * p.Qs();
      Xr.segment(2 * k, 2) = p.xref();
    }
    qp.H = Gamma.transpose() * W * Gamma + p.r * Eigen::MatrixXd::Identity(n, n);
    qp.g = Gamma.transpose() * W * (Phi * x0 - Xr);
    const int m = 2 * n + n;
    qp.G = Eigen::MatrixXd::Zero(m, n);
    qp.h = Eigen::VectorXd::Ones(m);
    for (int k = 0; k < n; ++k) {
      qp.G(2 * k, k) = 1.0 / p.a_max;
      qp.G(2 * k + 1, k) = -1.0 / p.a_max;
    }
    for (int k = 1; k <= n; ++k) {
      const int row = 2 * n + k - 1;
      qp.G.row(row) = Gamma.row(2 * k + 1) / p.v_max;
      qp.h(row) = 1.0 - (Phi.row(2 * k + 1) * x0)(0) / p.v_max;
    }
  }
};

/// The solver's inputs U and multipliers z in the dense QP's order (input bounds, velocity
/// bounds of x_1..x_N, the terminal one last).
template <class Solver>
void stacked(const Solver& solver, int n, Eigen::VectorXd& U, Eigen::VectorXd& z) {
  U.resize(n);
  z.resize(3 * n);
  for (int k = 0; k < n; ++k) {
    U(k) = solver.input(k)(0);
    const auto& lambda = solver.stage_multipliers()[static_cast<std::size_t>(k)];
    z(2 * k) = lambda(0);
    z(2 * k + 1) = lambda(1);
    if (k > 0) z(2 * n + k - 1) = lambda(2);
  }
  z(3 * n - 1) = solver.terminal_multipliers()(0);
}

/// Independent evaluation of the violation of every family along a stored trajectory.
template <class Solver>
std::array<double, 2> family_violation(const DoubleIntegrator& p, const Solver& s) {
  std::array<double, 2> v{0.0, 0.0};
  const int n = s.horizon();
  for (int k = 0; k < n; ++k) {
    DoubleIntegrator::Vc c;
    p.stage_constraints(k, s.state(k), s.input(k), c);
    for (int i = 0; i < 3; ++i) {
      auto& f = v[static_cast<std::size_t>(p.stage_family(i))];
      f = std::max(f, std::max(c(i), 0.0));
    }
  }
  DoubleIntegrator::Vct cN;
  p.terminal_constraints(s.state(n), cN);
  v[1] = std::max(v[1], std::max(cN(0), 0.0));
  return v;
}

/// The QP both test cases solve: N = 60 stages from rest, and its dense solution.
struct QpFixture {
  const DoubleIntegrator problem;
  const int n = 60;
  const Eigen::Vector2d x0 = Eigen::Vector2d::Zero();
  CondensedProblem ref{problem, n, x0};
  const bool ref_solved = ref.qp.solve();
  const Eigen::VectorXd X = ref.Phi * x0 + ref.Gamma * ref.qp.U;
};

}  // namespace

TEST_CASE_METHOD(QpFixture, "AlDdp solves a constrained double integrator like a dense QP", "[solver][qp]") {
  REQUIRE(ref_solved);
  // The scenario must exercise both families: input bound and velocity bound active somewhere,
  // the velocity bound inactive elsewhere.
  int input_active = 0, velocity_active = 0;
  for (int k = 0; k < n; ++k) {
    if (std::abs(ref.qp.U(k)) > problem.a_max - 1e-6) ++input_active;
    if (X(2 * (k + 1) + 1) > problem.v_max - 1e-6) ++velocity_active;
  }
  REQUIRE(input_active >= 3);
  REQUIRE(velocity_active >= 5);
  REQUIRE(velocity_active <= n - 10);

  AlDdp<DoubleIntegrator>::Options options;
  options.constraint_tolerance = 1e-6;
  options.max_iterations = 300;
  options.polish = false;  // the augmented Lagrangian alone; the polish has its own test case
  AlDdp<DoubleIntegrator> solver(problem, n, options);
  const auto info = solver.solve(x0);
  INFO("status " << info.status << " iterations " << info.iterations << " outer "
                 << info.outer_iterations << " violation " << info.max_violation);
  REQUIRE(info.status == Status::solved);
  CHECK(info.max_violation <= 1e-4);

  double input_error = 0.0, state_error = 0.0;
  for (int k = 0; k < n; ++k) input_error = std::max(input_error, std::abs(solver.input(k)(0) - ref.qp.U(k)));
  for (int k = 0; k <= n; ++k)
    state_error = std::max(state_error, (solver.state(k) - X.segment(2 * k, 2)).cwiseAbs().maxCoeff());
  CHECK(input_error <= 1e-3);
  CHECK(state_error <= 1e-3);
  // The condensed cost drops the constant term: compare through the solver's own cost function.
  double cost = 0.0;
  {
    Eigen::Vector2d x = x0;
    for (int k = 0; k < n; ++k) {
      const DoubleIntegrator::Vu u(ref.qp.U(k));
      cost += problem.stage_cost(k, x, u);
      x = problem.A() * x + problem.B() * u;
    }
    cost += problem.terminal_cost(x);
  }
  CHECK(info.cost == Approx(cost).epsilon(1e-5));

  SECTION("multipliers are non-negative, complementary, and satisfy the QP's KKT conditions") {
    const double tol = options.constraint_tolerance;
    double lambda_error = 0.0;
    for (int k = 0; k < n; ++k) {
      const auto& lambda = solver.stage_multipliers()[static_cast<std::size_t>(k)];
      const auto& c = solver.stage_constraint_values()[static_cast<std::size_t>(k)];
      for (int i = 0; i < 3; ++i) {
        CHECK(lambda(i) >= 0.0);
        CHECK(std::abs(lambda(i) * c(i)) <= 1e-5 * std::max(1.0, lambda(i)));
        if (c(i) < -tol) CHECK(lambda(i) == 0.0);
      }
      lambda_error = std::max({lambda_error, std::abs(lambda(0) - ref.qp.z(2 * k)),
                               std::abs(lambda(1) - ref.qp.z(2 * k + 1))});
      if (k > 0) lambda_error = std::max(lambda_error, std::abs(lambda(2) - ref.qp.z(2 * n + k - 1)));
    }
    const double lN = solver.terminal_multipliers()(0);
    CHECK(lN >= 0.0);
    CHECK(std::abs(lN * solver.terminal_constraint_values()(0)) <= 1e-5 * std::max(1.0, lN));
    lambda_error = std::max(lambda_error, std::abs(lN - ref.qp.z(3 * n - 1)));
    // Stationarity of the QP's Lagrangian at the solver's inputs and multipliers.
    Eigen::VectorXd U, z;
    stacked(solver, n, U, z);
    const Eigen::VectorXd stationarity = ref.qp.H * U + ref.qp.g + ref.qp.G.transpose() * z;
    const double scale = ref.qp.g.cwiseAbs().maxCoeff() + ref.qp.G.transpose().cwiseAbs().maxCoeff() * z.cwiseAbs().maxCoeff();
    INFO("max |lambda - z_qp| = " << lambda_error << ", |H U + g + G'lambda| = " << stationarity.cwiseAbs().maxCoeff()
                                  << " of " << scale);
    // Measured: 1.6 % of the scale (118 iterations, 70 multiplier updates). The AL's
    // multipliers are that far from KKT when the solver says solved; 2.5 % guards against a
    // regression until the solver's stopping test includes stationarity.
    CHECK(stationarity.cwiseAbs().maxCoeff() <= 2.5e-2 * scale);

    // The multipliers themselves, against the QP's, on the constraints active by more than the
    // tolerance (z_qp > tol, and the solver's value within tol of the bound). The active set
    // is linearly independent, so the QP's multipliers are unique; but the velocity bounds are
    // active in a chain of consecutive stages (rows differing by one input), which makes each
    // of their multipliers ill-conditioned, while the isolated input bounds are not:
    // - input bounds, one by one: measured 3.2 % of the largest (0.131 of 4.09);
    // - velocity bounds, through the force they put on the inputs, G_v' z_v (well-conditioned):
    //   measured 13.4 % of its largest entry (1.12 of 8.38). One by one they are up to 100 %
    //   off: the AL has zeroed three whose constraint sits 1e-6 inside its bound.
    // Bounds about 1.5x the measured; a sign error, a lost or doubled family fails either.
    Eigen::VectorXd c_solver(3 * n);
    for (int k = 0; k < n; ++k) {
      const auto& c = solver.stage_constraint_values()[static_cast<std::size_t>(k)];
      c_solver(2 * k) = c(0);
      c_solver(2 * k + 1) = c(1);
      if (k > 0) c_solver(2 * n + k - 1) = c(2);
    }
    c_solver(3 * n - 1) = solver.terminal_constraint_values()(0);
    const Eigen::VectorXd& z_qp = ref.qp.z;
    const double z_input_max = z_qp.head(2 * n).maxCoeff();
    double multiplier_input_error = 0.0;
    int inputs_active = 0;
    for (int i = 0; i < 2 * n; ++i) {
      if (z_qp(i) > tol && c_solver(i) >= -tol) {
        ++inputs_active;
        multiplier_input_error = std::max(multiplier_input_error, std::abs(z(i) - z_qp(i)));
      }
    }
    const Eigen::MatrixXd G_v = ref.qp.G.bottomRows(n);
    const Eigen::VectorXd force_qp = G_v.transpose() * z_qp.tail(n);
    const double force_error = (G_v.transpose() * z.tail(n) - force_qp).cwiseAbs().maxCoeff();
    INFO("input bounds: " << inputs_active << " active, max |lambda - z_qp| " << multiplier_input_error << " of " << z_input_max
                          << "; velocity bounds: max |G_v'(lambda - z_qp)| " << force_error << " of "
                          << force_qp.cwiseAbs().maxCoeff());
    REQUIRE(inputs_active >= 3);
    CHECK(multiplier_input_error <= 0.05 * z_input_max);
    CHECK(force_error <= 0.2 * force_qp.cwiseAbs().maxCoeff());
  }

  SECTION("the per-family violation report matches an independent evaluation") {
    const auto v = family_violation(problem, solver);
    CHECK(info.family_violation[0] == Approx(v[0]).margin(1e-15));
    CHECK(info.family_violation[1] == Approx(v[1]).margin(1e-15));
    CHECK(info.max_violation == Approx(std::max(v[0], v[1])).margin(1e-15));
  }
}

TEST_CASE("AlDdp reports per-family violations of a violating iterate", "[solver][families]") {
  // A budget of one iteration stops with a violating trajectory: the report must still describe
  // exactly the stored trajectory.
  DoubleIntegrator problem;
  problem.v_max = 0.3;
  AlDdp<DoubleIntegrator>::Options options;
  options.max_iterations = 2;
  AlDdp<DoubleIntegrator> solver(problem, 40, options);
  solver.set_initial_inputs(DoubleIntegrator::Vu(1.5));  // violates the input bound
  const auto info = solver.solve(Eigen::Vector2d(0.0, 0.0));
  CHECK(info.status == Status::max_iterations);
  const auto v = family_violation(problem, solver);
  CHECK(info.max_violation > 1e-3);
  CHECK(info.family_violation[0] == Approx(v[0]).margin(1e-15));
  CHECK(info.family_violation[1] == Approx(v[1]).margin(1e-15));
  CHECK(info.max_violation == Approx(std::max(v[0], v[1])).margin(1e-15));
}

TEST_CASE_METHOD(QpFixture, "AlDdp's active-set polish solves the QP's KKT system", "[solver][qp][polish]") {
  // The QP of the first test case. The augmented Lagrangian alone ends within its tolerance
  // with multipliers far from the QP's; the polish's Newton step on the active set must land
  // on the QP's solution and multipliers, one by one, including the chained velocity bounds.
  REQUIRE(ref_solved);

  AlDdp<DoubleIntegrator>::Options options;
  options.constraint_tolerance = 1e-6;
  options.max_iterations = 300;
  REQUIRE(options.polish);  // on by default
  AlDdp<DoubleIntegrator> solver(problem, n, options);
  const auto info = solver.solve(x0);
  options.polish = false;
  AlDdp<DoubleIntegrator> plain(problem, n, options);
  const auto plain_info = plain.solve(x0);
  INFO("polish: " << info.status << ", " << info.iterations << " iterations, " << info.polish_steps << " of "
                  << info.polish_attempts << " polish steps; without: " << plain_info.status << ", "
                  << plain_info.iterations << " iterations");
  REQUIRE(info.status == Status::solved);
  REQUIRE(plain_info.status == Status::solved);
  CHECK(info.polish_steps >= 1);
  CHECK(info.max_violation <= 1e-6);
  // Measured 16 against 118 iterations.
  CHECK(2 * info.iterations <= plain_info.iterations);

  double input_error = 0.0, state_error = 0.0;
  for (int k = 0; k < n; ++k) input_error = std::max(input_error, std::abs(solver.input(k)(0) - ref.qp.U(k)));
  for (int k = 0; k <= n; ++k)
    state_error = std::max(state_error, (solver.state(k) - X.segment(2 * k, 2)).cwiseAbs().maxCoeff());
  Eigen::VectorXd U, z;
  stacked(solver, n, U, z);
  const double multiplier_error = (z - ref.qp.z).cwiseAbs().maxCoeff();
  const double stationarity = (ref.qp.H * U + ref.qp.g + ref.qp.G.transpose() * z).cwiseAbs().maxCoeff();
  const double scale = ref.qp.g.cwiseAbs().maxCoeff() + ref.qp.G.transpose().cwiseAbs().maxCoeff() * z.cwiseAbs().maxCoeff();
  INFO("input error " << input_error << ", state error " << state_error << ", max |lambda - z_qp| " << multiplier_error
                      << " of " << ref.qp.z.cwiseAbs().maxCoeff() << ", stationarity " << stationarity << " of " << scale);
  // Measured 1e-9 and 6e-11 in the inputs and states, 1.5e-10 of the largest multiplier (the
  // augmented Lagrangian alone: 5 % on the input bounds, up to 100 % on the chained velocity
  // bounds, first test case), stationarity 5e-13 of its scale.
  CHECK(input_error <= 1e-7);
  CHECK(state_error <= 1e-7);
  CHECK(multiplier_error <= 1e-7 * ref.qp.z.cwiseAbs().maxCoeff());
  CHECK(stationarity <= 1e-9 * scale);
}
