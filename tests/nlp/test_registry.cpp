// The back-end registry of nlp::solve: dispatch, a program's own back end, a missing one.
#include "excaplan/nlp/solve.hpp"
#include "nlp/problems.hpp"

#include <catch2/catch.hpp>

using namespace excaplan::nlp;

namespace {

int g_calls = 0;

// A stand-in back end: returns the initial guess as "solved" and counts its calls.
Result fake_solve(Problem& problem, const Options&) noexcept {
  ++g_calls;
  Result r;
  r.status = Status::solved;
  r.backend = "fake";
  r.x.resize(problem.num_variables());
  problem.initial_guess(r.x);
  return r;
}

// Restores a slot when the test leaves.
struct SlotGuard {
  Backend backend;
  SolveFunction saved;
  explicit SlotGuard(Backend b) : backend(b), saved(installed_backend(b)) {}
  ~SlotGuard() { register_backend(backend, saved); }
};

}  // namespace

TEST_CASE("nlp::solve dispatches to the back end installed in the slot", "[nlp][registry]") {
  for (Backend b : {Backend::ipopt, Backend::nlopt}) {
    SlotGuard guard(b);
    REQUIRE(register_backend(b, &fake_solve));
    CHECK(is_available(b));
    CHECK(installed_backend(b) == &fake_solve);
    test::Hs71 problem;
    g_calls = 0;
    const Result r = solve(problem, b);
    CHECK(g_calls == 1);
    CHECK(r.status == Status::solved);
    CHECK(r.backend == "fake");
    REQUIRE(r.x.size() == 4);
    CHECK(r.x(1) == 5.0);  // Hs71's start
  }
}

TEST_CASE("An empty slot gives backend_error naming the component", "[nlp][registry]") {
  for (Backend b : {Backend::ipopt, Backend::nlopt}) {
    SlotGuard guard(b);
    register_backend(b, nullptr);
    CHECK_FALSE(is_available(b));
    test::Hs71 problem;
    const Result r = solve(problem, b);
    CHECK(r.status == Status::backend_error);
    CHECK(r.backend == to_string(b));
    CHECK_THAT(r.message, Catch::Contains(std::string("excaplan::") + to_string(b)));
  }
}

TEST_CASE("The slots are filled by the components this program links", "[nlp][registry]") {
#if defined(EXCAPLAN_HAS_IPOPT)
  CHECK(is_available(Backend::ipopt));
#endif
#if defined(EXCAPLAN_HAS_NLOPT)
  CHECK(is_available(Backend::nlopt));
#endif
  CHECK(parse_backend("IpOpt") == Backend::ipopt);
  CHECK_THROWS_AS(parse_backend("snopt"), excaplan::invalid_argument);
}
