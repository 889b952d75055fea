// LocalPlanner::plan() allocates nothing on the heap after construction: cold, warm, shifted,
// budget-limited, infeasible and invalid calls alike.
//
// This TU holds the executable's counting global allocator (support/allocation_counter.hpp; it
// counts for the whole executable, while a scope is alive) and builds with
// EIGEN_RUNTIME_NO_MALLOC, with eigen_assert redirected to a counter so that Eigen's own check
// also works in Release. Other TUs of the executable instantiate the same inline Eigen code
// without the check and the linker may keep either copy, so the Eigen counter is reported, not
// required; the allocator's operator new/delete count is the real test.
#define EIGEN_RUNTIME_NO_MALLOC

#include <atomic>

namespace {
std::atomic<long> g_eigen_assert_failures{0};
}  // namespace

#define eigen_assert(x)                                                \
  do {                                                                 \
    if (!static_cast<bool>(x)) ::g_eigen_assert_failures.fetch_add(1); \
  } while (false)

#include "support/allocation_counter.hpp"

#include "local/local_fixtures.hpp"

#include <catch2/catch.hpp>

#include <limits>

namespace {
/// Counts heap calls, allocations and releases alike (and Eigen's malloc assertions) inside a scope.
class Counting {
 public:
  Counting() : eigen0_(g_eigen_assert_failures.load()) { Eigen::internal::set_is_malloc_allowed(false); }
  ~Counting() { stop(); }
  void stop() {
    heap_.stop();
    Eigen::internal::set_is_malloc_allowed(true);
  }
  /// operator new/delete calls.
  long heap() const {
    const excaplan::test::HeapCounts c = heap_.counts();
    return c.allocations - c.malloc_calls + c.deallocations - c.free_calls;
  }
  /// Direct malloc/free calls (Eigen's dynamic objects); always 0 unless test::counts_malloc().
  long malloc_heap() const {
    const excaplan::test::HeapCounts c = heap_.counts();
    return c.malloc_calls + c.free_calls;
  }
  long eigen() const { return g_eigen_assert_failures.load() - eigen0_; }

 private:
  long eigen0_;
  excaplan::test::AllocationScope heap_;
};
}  // namespace

EXCAPLAN_TEST_ALLOCATION_COUNTER_IS_LIVE("[local][no_allocation]")

TEST_CASE("LocalPlanner::plan() does not allocate", "[local][no_allocation]") {
  using excaplan::local::LocalPlanner;
  const local_test::QuinticMove move{Eigen::Vector4d(0.0, 2.8, 3.0, 2.2), Eigen::Vector4d(0.3, 3.35, 4.0, 2.4), 2.0,
                                     0.1};
  const auto ref = excaplan::local::make_function_reference(move);
  // A sampled reference too: evaluation must not allocate either.
  Eigen::MatrixXd q(4, 301), qd(4, 301);
  for (int i = 0; i <= 300; ++i) {
    q.col(i) = move(0.01 * i).q;
    qd.col(i) = move(0.01 * i).qdot;
  }
  const excaplan::local::SampledReference sampled(0.0, 0.01, q, qd);
  // Iteration budgets only, so that the same calls take the same paths on any machine; the
  // wall-clock stop has its own planner below, on a budget that every solve exceeds.
  excaplan::local::LocalPlannerOptions options;
  options.max_time = 0.0;
  LocalPlanner planner(excaplan::test::default_model(), ref, options);
  excaplan::local::LocalPlannerOptions timed = options;
  timed.max_time = 1e-9;
  timed.cold_start_max_time = 1e-9;
  LocalPlanner timed_planner(excaplan::test::default_model(), ref, timed);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  local_test::Vector8d x = local_test::at_rest(move.qa);
  const Eigen::Vector4d load(0.0, -5e4, -1e5, -2e4);

  Counting count;
  int plans = 0;
  // Invalid input before any plan (hold plan), then cold, warm, a skipped step, a re-solve.
  (void)planner.plan(0.0, local_test::at_rest(Eigen::Vector4d::Constant(nan)), load);
  for (int i = 0; i < 40; ++i, ++plans) {
    const excaplan::local::LocalPlan& p = planner.plan(0.02 * i, x, load, 200.0);
    x = p.states[1];
  }
  (void)planner.plan(0.02 * 41, x, load);           // shift by two
  (void)planner.plan(0.02 * 41, x, load);           // same time
  (void)planner.plan(0.0, x, load);                 // back in time: cold
  (void)planner.plan(0.1, x, Eigen::Vector4d(nan, 0, 0, 0));  // invalid, previous plan
  local_test::Vector8d out = x;
  out(1) = 3.6;                                     // outside the boom stroke
  (void)planner.plan(0.12, out, load);
  (void)planner.plan(0.14, x, Eigen::Vector4d(0.0, 3e6, 0.0, 0.0));  // beyond the force limits
  planner.set_reference(sampled);
  for (int i = 0; i < 10; ++i) x = planner.plan(0.16 + 0.02 * i, x, load).states[1];
  planner.reset();
  (void)planner.plan(0.5, x, load);
  // Cold, then warm, each stopped by the clock.
  int clock_stops = 0;
  for (int i = 0; i < 5; ++i)
    clock_stops += timed_planner.plan(0.02 * i, x, load).status == excaplan::solver::Status::max_time ? 1 : 0;
  count.stop();
  CHECK(clock_stops == 5);  // the clock path did run
  INFO("plans: " << plans + 22 << ", heap calls: " << count.heap() << ", malloc/free calls: " << count.malloc_heap()
                  << ", Eigen malloc assertions: " << count.eigen());
  CHECK(count.heap() == 0);
  if (count.eigen() != 0) WARN("Eigen reported " << count.eigen() << " allocations (see the file comment)");
  // Eigen's dynamic objects allocate through malloc, not operator new: Eigen's AD atan2 did so
  // once per model Jacobian (43 000 calls per plan) until the linkage used detail::atan2.
  if (!excaplan::test::counts_malloc()) WARN("malloc is not counted in this build: the next check is vacuous here");
  CHECK(count.malloc_heap() == 0);
}

TEST_CASE("FeasibilityFilter::project() does not allocate, active sets of every size", "[local][no_allocation]") {
  const excaplan::Model& m = excaplan::test::default_model();
  const excaplan::local::PhysicalConstraints c(m.limits());
  const excaplan::local::FeasibilityFilter f(c, 0.02);
  const local_test::Vector8d x0 = local_test::at_rest(Eigen::Vector4d(0.0, 3.0, 3.2, 2.2));
  const auto t = m.cylinder_dynamics().terms(Eigen::Vector4d(x0.head<4>()), Eigen::Vector4d(x0.tail<4>()));
  Eigen::Vector4d v;
  int max_passes = 0, infeasible = 0;
  Counting count;
  for (int i = 0; i < 2000; ++i) {
    local_test::Vector8d x = x0;
    // Deterministic spread of speeds and demands (no RNG state on the heap).
    for (int j = 0; j < 4; ++j) x(4 + j) = 0.3 * std::sin(1.3 * i + 2.1 * j);
    Eigen::Vector4d v_des, h = t.h_L;
    for (int j = 0; j < 4; ++j) v_des(j) = 8.0 * std::cos(0.7 * i + 1.7 * j);
    if (i % 7 == 0) h(1) -= 1e3 * std::abs(m.limits().force_min(0));  // an empty polytope
    const auto r = f.project(x, t.M_L, h, v_des, v);
    max_passes = std::max(max_passes, r.passes);
    infeasible += r.feasible ? 0 : 1;
  }
  count.stop();
  INFO("most active-set changes " << max_passes << ", infeasible " << infeasible);
  CHECK(count.heap() == 0);
  CHECK(count.malloc_heap() == 0);
  CHECK(max_passes >= 3);
  CHECK(infeasible > 0);
}
