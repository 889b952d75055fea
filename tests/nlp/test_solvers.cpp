// Both back ends through excaplan::nlp::solve: known optima, limits, failures, agreement.
#include "excaplan/nlp/check.hpp"
#include "excaplan/nlp/solve.hpp"
#if defined(EXCAPLAN_HAS_IPOPT)
#include "excaplan/ipopt.hpp"
#endif
#if defined(EXCAPLAN_HAS_NLOPT)
#include "excaplan/nlopt.hpp"
#endif
#include "nlp/problems.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <sstream>
#include <thread>
#include <vector>

using namespace excaplan::nlp;
using excaplan::nlp::test::BoundedRosenbrock;
using excaplan::nlp::test::Chain;
using excaplan::nlp::test::FaultyHs71;
using excaplan::nlp::test::Hs71;
using excaplan::nlp::test::Infeasible;
using excaplan::nlp::test::ProjectionQp;

namespace {

std::vector<Backend> compiled_backends() {
  std::vector<Backend> b;
  if (is_available(Backend::ipopt)) b.push_back(Backend::ipopt);
  if (is_available(Backend::nlopt)) b.push_back(Backend::nlopt);
  return b;
}

std::string describe(const Result& r) {
  std::ostringstream os;
  os << r.backend << ' ' << r.backend_version << ": " << r.status << " (" << r.backend_message
     << ") f=" << r.objective << " viol=" << r.max_violation() << " it=" << r.iterations
     << " t=" << r.solve_time * 1e3 << "ms " << r.message;
  return os.str();
}

}  // namespace

TEST_CASE("the back ends of this build are the linked components", "[nlp]") {
#if defined(EXCAPLAN_HAS_IPOPT)
  CHECK(is_available(Backend::ipopt));
#else
  CHECK_FALSE(is_available(Backend::ipopt));
#endif
#if defined(EXCAPLAN_HAS_NLOPT)
  CHECK(is_available(Backend::nlopt));
#else
  CHECK_FALSE(is_available(Backend::nlopt));
#endif
  for (Backend b : {Backend::ipopt, Backend::nlopt}) {
    if (is_available(b)) continue;
    Hs71 p;
    const Result r = solve(p, b);
    CHECK(r.status == Status::backend_error);
    CHECK_THAT(r.message, Catch::Contains("not available"));
  }
}

#if defined(EXCAPLAN_HAS_IPOPT) || defined(EXCAPLAN_HAS_NLOPT)

TEST_CASE("HS71 reaches the known optimum", "[nlp][hs71]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  const bool exact_hessian = GENERATE(false, true);
  Hs71 p(exact_hessian);
  const Result r = solve(p, backend);
  INFO(describe(r));
  REQUIRE(r.status == Status::solved);
  CHECK(r.backend == to_string(backend));
  CHECK(r.objective == Approx(Hs71::f_star).epsilon(1e-7));
  CHECK((r.x - Hs71::x_star()).lpNorm<Eigen::Infinity>() < 1e-5);
  CHECK(r.max_violation() <= 1e-6);
  CHECK(r.iterations > 0);
  CHECK(r.evaluations.objective > 0);
  CHECK(r.evaluations.jacobian > 0);
  CHECK(r.evaluations.failed == 0);
  CHECK(r.solve_time > 0.0);
  CHECK(r.message.empty());
  if (backend == Backend::ipopt) {
    CHECK(r.multipliers.size() == 2);
    CHECK(r.backend_message == "Solve_Succeeded");
    CHECK((exact_hessian ? r.evaluations.hessian > 0 : r.evaluations.hessian == 0));
  }
}

TEST_CASE("bounded Rosenbrock with an active bound and an active inequality", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  BoundedRosenbrock p;
  const Result r = solve(p, backend);
  INFO(describe(r));
  REQUIRE(r.success());
  CHECK(r.objective == Approx(BoundedRosenbrock::f_star).epsilon(1e-6));
  CHECK((r.x - BoundedRosenbrock::x_star()).lpNorm<Eigen::Infinity>() < 1e-5);
  CHECK(r.bound_violation <= 1e-8);
}

TEST_CASE("projection QP with equality, one- and two-sided rows", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  ProjectionQp p;
  const Result r = solve(p, backend);
  INFO(describe(r));
  REQUIRE(r.status == Status::solved);
  CHECK(r.objective == Approx(ProjectionQp::f_star).epsilon(1e-7));
  CHECK((r.x - ProjectionQp::x_star()).lpNorm<Eigen::Infinity>() < 1e-6);
}

TEST_CASE("an infeasible problem reports a non-solved status and does not throw", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  Infeasible p;
  Result r;
  REQUIRE_NOTHROW(r = solve(p, backend));
  INFO(describe(r));
  CHECK(r.status == Status::infeasible);
  CHECK(r.max_violation() > 0.1);
  CHECK_FALSE(r.message.empty());
}

TEST_CASE("failing callbacks give evaluation_error, never a crash or a throw", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  using Fault = FaultyHs71::Fault;
  const Fault fault = GENERATE(Fault::objective_false, Fault::gradient_nan, Fault::constraints_throw,
                               Fault::jacobian_nan);
  FaultyHs71 p(fault, /*after=*/2);
  Result r;
  REQUIRE_NOTHROW(r = solve(p, backend));
  INFO(describe(r));
  CHECK(r.status == Status::evaluation_error);
  CHECK(r.evaluations.failed > 0);
  CHECK_FALSE(r.message.empty());
  if (fault == Fault::constraints_throw) CHECK_THAT(r.message, Catch::Contains("soil model exploded"));
}

TEST_CASE("a NaN appearing mid-run is not reported as solved", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  const FaultyHs71::Fault fault =
      GENERATE(FaultyHs71::Fault::objective_nan, FaultyHs71::Fault::jacobian_nan);
  FaultyHs71 p(fault, /*after=*/4);
  Result r;
  REQUIRE_NOTHROW(r = solve(p, backend));
  INFO(describe(r));
  CHECK_FALSE(r.success());
  CHECK(r.evaluations.failed > 0);
}

TEST_CASE("a point that cannot be evaluated: Ipopt cuts back, NLopt stops", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  // The chain's first steps overshoot below -5.5 where this objective refuses to evaluate.
  struct Holey : Chain {
    Holey() : Chain(20, true) {}
    bool objective(const Eigen::Ref<const VectorXd>& x, double& f) override {
      if (x.minCoeff() < -5.5) return false;
      return Chain::objective(x, f);
    }
  } p;
  Result r;
  REQUIRE_NOTHROW(r = solve(p, backend));
  INFO(describe(r));
  CHECK(r.evaluations.failed > 0);
  if (backend == Backend::ipopt) {
    CHECK(r.status == Status::solved);
    CHECK(r.objective == Approx(-37.875).epsilon(1e-7));
  } else {
    CHECK(r.status == Status::evaluation_error);
    CHECK(r.max_violation() <= 1e-6);  // the best point seen so far is returned
  }
}

TEST_CASE("max_iterations is honoured", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  const int limit = GENERATE(0, 3);
  Hs71 p;
  Options o;
  o.max_iterations = limit;
  const Result r = solve(p, backend, o);
  INFO(describe(r));
  CHECK(r.status == Status::max_iterations);
  CHECK(r.iterations <= limit);
  if (backend == Backend::nlopt) CHECK(r.evaluations.gradient <= limit + 1);
  CHECK(r.x.size() == 4);
  CHECK(r.bound_violation <= 1e-8);
}

TEST_CASE("max_time is honoured on the wall clock", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  struct Slow : Hs71 {
    bool gradient(const Eigen::Ref<const VectorXd>& x, Eigen::Ref<VectorXd> g) override {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      return Hs71::gradient(x, g);
    }
  } p;
  Options o;
  o.max_time = 0.005;
  const Result r = solve(p, backend, o);
  INFO(describe(r));
  CHECK(r.status == Status::max_time);
  // Each gradient sleeps 2 ms, so a loaded machine only makes max_time likelier; the status
  // says the limit was honoured. The bound on the time taken is a hang detector, loose enough
  // for a preempted run.
  CHECK(r.solve_time < 1.0);
}

TEST_CASE("invalid problems are rejected before the back end runs", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  struct BadStructure : ProjectionQp {
    void jacobian_structure(Eigen::Ref<VectorXi> r, Eigen::Ref<VectorXi> c) const override {
      ProjectionQp::jacobian_structure(r, c);
      c[3] = 4;  // column out of range
    }
  } bad_structure;
  struct EmptyBox : Hs71 {
    void bounds(Eigen::Ref<VectorXd> xl, Eigen::Ref<VectorXd> xu, Eigen::Ref<VectorXd> gl,
                Eigen::Ref<VectorXd> gu) const override {
      Hs71::bounds(xl, xu, gl, gu);
      xl[1] = 6.0;
    }
  } empty_box;
  struct NanStart : Hs71 {
    void initial_guess(Eigen::Ref<VectorXd> x0) const override {
      x0.setConstant(std::numeric_limits<double>::quiet_NaN());
    }
  } nan_start;
  struct Throws : Hs71 {
    int num_constraints() const override { throw std::logic_error("not configured"); }
  } throws;
  for (Problem* p : std::vector<Problem*>{&bad_structure, &empty_box, &nan_start, &throws}) {
    const Result r = solve(*p, backend);
    INFO(describe(r));
    CHECK(r.status == Status::invalid_problem);
    CHECK_FALSE(r.message.empty());
    CHECK(r.evaluations.objective == 0);
  }
  Hs71 p;
  Options o;
  o.constraint_tolerance = -1.0;
  CHECK(solve(p, backend, o).status == Status::invalid_problem);
}

TEST_CASE("Ipopt and NLopt agree on the optimum", "[nlp]") {
  if (!is_available(Backend::ipopt) || !is_available(Backend::nlopt)) return;
  Hs71 hs71;
  BoundedRosenbrock rosenbrock;
  Chain chain(20, true);
  for (Problem* p : std::vector<Problem*>{&hs71, &rosenbrock, &chain}) {
    const Result a = solve(*p, Backend::ipopt);
    const Result b = solve(*p, Backend::nlopt);
    INFO(describe(a) << '\n' << describe(b));
    REQUIRE(a.success());
    REQUIRE(b.success());
    CHECK(a.objective == Approx(b.objective).epsilon(1e-6));
    CHECK((a.x - b.x).lpNorm<Eigen::Infinity>() < 1e-4);
  }
}

TEST_CASE("a sparse Jacobian gives the same result as its dense counterpart", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  const int n = 20;
  Chain sparse(n, true), dense(n, false);
  REQUIRE(sparse.jacobian_nonzeros() == 2 * (n - 1) + 1);
  REQUIRE(dense.jacobian_nonzeros() == n * n);
  const Result rs = solve(sparse, backend);
  const Result rd = solve(dense, backend);
  INFO(describe(rs) << '\n' << describe(rd));
  REQUIRE(rs.status == Status::solved);
  REQUIRE(rd.status == Status::solved);
  CHECK(rs.objective == Approx(rd.objective).epsilon(1e-8));
  CHECK((rs.x - rd.x).lpNorm<Eigen::Infinity>() < 1e-6);
  // Known optimum: slopes of -0.5 from both fixed ends, 4.5 deep in the middle.
  VectorXd expected(n);
  for (int i = 0; i < n; ++i) expected[i] = -0.5 * std::min(i, n - 1 - i);
  CHECK((rs.x - expected).lpNorm<Eigen::Infinity>() < 1e-5);
}

TEST_CASE("an unconstrained, bound-only problem works (m = 0)", "[nlp]") {
  const Backend backend = GENERATE(from_range(compiled_backends()));
  struct BoxRosenbrock : BoundedRosenbrock {
    int num_constraints() const override { return 0; }
    void bounds(Eigen::Ref<VectorXd> xl, Eigen::Ref<VectorXd> xu, Eigen::Ref<VectorXd>,
                Eigen::Ref<VectorXd>) const override {
      xl << -2.0, -2.0;
      xu << 0.5, 2.0;
    }
  } p;
  const Result r = solve(p, backend);
  INFO(describe(r));
  REQUIRE(r.success());
  CHECK((r.x - Eigen::Vector2d(0.5, 0.25)).lpNorm<Eigen::Infinity>() < 1e-5);
  CHECK(r.objective == Approx(0.25).epsilon(1e-6));
}

#endif  // any back end

#if defined(EXCAPLAN_HAS_IPOPT)

TEST_CASE("Ipopt: warm start from a previous solution needs fewer iterations", "[nlp][ipopt]") {
  Hs71 p;
  const Result cold = solve_ipopt(p);
  REQUIRE(cold.status == Status::solved);
  p.x0_ = cold.x;
  Options o;
  o.warm_start = true;
  o.warm_start_multipliers = cold.multipliers;
  o.warm_start_bound_lower = cold.bound_multipliers_lower;
  o.warm_start_bound_upper = cold.bound_multipliers_upper;
  const Result warm = solve_ipopt(p, o);
  INFO(describe(cold) << '\n' << describe(warm));
  REQUIRE(warm.status == Status::solved);
  CHECK(warm.iterations < cold.iterations);
  CHECK(warm.objective == Approx(Hs71::f_star).epsilon(1e-7));
}

TEST_CASE("Ipopt: pass-through options and a rejected option", "[nlp][ipopt]") {
  Hs71 p;
  Options o;
  o.ipopt_string_options = {{"mu_strategy", "adaptive"}};
  o.ipopt_numeric_options = {{"bound_push", 1e-3}};
  const Result r = solve_ipopt(p, o);
  INFO(describe(r));
  CHECK(r.status == Status::solved);

  Options bad;
  bad.ipopt_string_options = {{"no_such_option", "yes"}};
  const Result rb = solve_ipopt(p, bad);
  CHECK(rb.status == Status::backend_error);
  CHECK_THAT(rb.message, Catch::Contains("no_such_option"));
}

#endif

#if defined(EXCAPLAN_HAS_NLOPT)

TEST_CASE("NLopt: MMA and CCSAQ solve inequality-only problems", "[nlp][nlopt]") {
  const NloptAlgorithm algorithm = GENERATE(NloptAlgorithm::mma, NloptAlgorithm::ccsaq);
  BoundedRosenbrock p;
  Options o;
  o.nlopt_algorithm = algorithm;
  o.max_iterations = 5000;
  const Result r = solve_nlopt(p, o);
  INFO(describe(r));
  REQUIRE(r.success());
  CHECK(r.objective == Approx(BoundedRosenbrock::f_star).epsilon(1e-4));
  CHECK_THAT(r.backend_version, Catch::Contains(algorithm == NloptAlgorithm::mma ? "MMA" : "CCSAQ"));
}

TEST_CASE("NLopt: MMA rejects equality constraints clearly", "[nlp][nlopt]") {
  Hs71 p;
  Options o;
  o.nlopt_algorithm = NloptAlgorithm::mma;
  const Result r = solve_nlopt(p, o);
  CHECK(r.status == Status::invalid_problem);
  CHECK_THAT(r.message, Catch::Contains("equality"));
}

TEST_CASE("NLopt: a start outside the bounds is clipped", "[nlp][nlopt]") {
  Hs71 p;
  p.x0_ << 0.0, 6.0, 5.0, 1.0;
  const Result r = solve_nlopt(p);
  INFO(describe(r));
  CHECK(r.status == Status::solved);
  CHECK(r.objective == Approx(Hs71::f_star).epsilon(1e-7));
}

#endif

TEST_CASE("HS71 timing per back end", "[.][timing]") {
  for (Backend b : compiled_backends()) {
    for (bool exact_hessian : {false, true}) {
      std::vector<double> wall, cpu;
      int iterations = 0;
      for (int k = 0; k < 100; ++k) {
        Hs71 p(exact_hessian);
        const std::clock_t c0 = std::clock();
        const Result r = solve(p, b);
        cpu.push_back(double(std::clock() - c0) / CLOCKS_PER_SEC);
        wall.push_back(r.solve_time);
        iterations = r.iterations;
      }
      std::sort(wall.begin(), wall.end());
      std::sort(cpu.begin(), cpu.end());
      WARN(to_string(b) << (exact_hessian ? " exact Hessian" : " quasi-Newton") << ": "
                        << iterations << " iterations, wall median " << wall[50] * 1e3
                        << " ms (min " << wall.front() * 1e3 << "), cpu median " << cpu[50] * 1e3
                        << " ms");
    }
  }
}
