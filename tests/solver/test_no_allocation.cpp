// solve(), shift(), reset() and a warm re-solve allocate nothing on the heap.
//
// Self-contained translation unit: EIGEN_RUNTIME_NO_MALLOC must precede every Eigen include,
// and the problem type lives here (anonymous namespace) so that this TU owns the AlDdp
// instantiation it checks. eigen_assert is redirected to a counter so that Eigen's
// "heap allocation is forbidden" check also works in Release builds (where asserts are off).
#define EIGEN_RUNTIME_NO_MALLOC

#include <atomic>

namespace {
std::atomic<long> g_eigen_assert_failures{0};
}  // namespace

#define eigen_assert(x)                                            \
  do {                                                             \
    if (!static_cast<bool>(x)) ::g_eigen_assert_failures.fetch_add(1); \
  } while (false)

// The counting global allocator of this test executable (this TU only).
#include "support/allocation_counter.hpp"

#include "excaplan/solver/al_ddp.hpp"

#include <Eigen/Core>

#include <catch2/catch.hpp>

#include <cmath>

namespace {

using excaplan::solver::AlDdp;
using excaplan::solver::DdpTypes;
using excaplan::solver::Status;

/// Unicycle (non-LTI dynamics) around a disc obstacle to a goal, with input bounds (family 0),
/// the obstacle (family 1) and a terminal box on the position (family 2).
struct Unicycle : DdpTypes<3, 2, 5, 4> {
  static constexpr int nx = 3, nu = 2, nc = 5, nct = 4, nfamilies = 3;
  double dt = 0.1, v_max = 1.0, w_max = 1.5;
  double cx = 1.5, cy = 0.05, radius = 0.5, gx = 3.0, gy = 0.0, box = 0.05;

  void dynamics(int, const Vx& x, const Vu& u, Vx& xn) const noexcept {
    xn << x(0) + dt * u(0) * std::cos(x(2)), x(1) + dt * u(0) * std::sin(x(2)), x(2) + dt * u(1);
  }
  void dynamics_jacobians(int, const Vx& x, const Vu& u, Mxx& a, Mxu& b) const noexcept {
    a.setIdentity();
    a(0, 2) = -dt * u(0) * std::sin(x(2));
    a(1, 2) = dt * u(0) * std::cos(x(2));
    b.setZero();
    b(0, 0) = dt * std::cos(x(2));
    b(1, 0) = dt * std::sin(x(2));
    b(2, 1) = dt;
  }
  double stage_cost(int, const Vx&, const Vu& u) const noexcept { return 0.05 * u.squaredNorm(); }
  void stage_cost_derivatives(int, const Vx&, const Vu& u, Vx& lx, Vu& lu, Mxx& lxx, Muu& luu,
                              Mux& lux) const noexcept {
    lx.setZero();
    lu = 0.1 * u;
    lxx.setZero();
    luu = 0.1 * Muu::Identity();
    lux.setZero();
  }
  double terminal_cost(const Vx& x) const noexcept {
    return 5.0 * ((x(0) - gx) * (x(0) - gx) + (x(1) - gy) * (x(1) - gy));
  }
  void terminal_cost_derivatives(const Vx& x, Vx& lx, Mxx& lxx) const noexcept {
    lx << 10.0 * (x(0) - gx), 10.0 * (x(1) - gy), 0.0;
    lxx.setZero();
    lxx(0, 0) = lxx(1, 1) = 10.0;
  }
  void stage_constraints(int, const Vx& x, const Vu& u, Vc& c) const noexcept {
    const double dx = x(0) - cx, dy = x(1) - cy;
    c << u(0) / v_max - 1.0, -u(0) / v_max - 1.0, u(1) / w_max - 1.0, -u(1) / w_max - 1.0,
        1.0 - (dx * dx + dy * dy) / (radius * radius);
  }
  void stage_constraint_jacobians(int k, const Vx& x, const Vu& u, Vc& c, Mcx& jx,
                                  Mcu& ju) const noexcept {
    stage_constraints(k, x, u, c);
    jx.setZero();
    ju.setZero();
    ju(0, 0) = 1.0 / v_max;
    ju(1, 0) = -1.0 / v_max;
    ju(2, 1) = 1.0 / w_max;
    ju(3, 1) = -1.0 / w_max;
    jx(4, 0) = -2.0 * (x(0) - cx) / (radius * radius);
    jx(4, 1) = -2.0 * (x(1) - cy) / (radius * radius);
  }
  void terminal_constraints(const Vx& x, Vct& c) const noexcept {
    c << (x(0) - gx) / box - 1.0, (gx - x(0)) / box - 1.0, (x(1) - gy) / box - 1.0,
        (gy - x(1)) / box - 1.0;
  }
  void terminal_constraint_jacobian(const Vx& x, Vct& c, Mctx& jx) const noexcept {
    terminal_constraints(x, c);
    jx.setZero();
    jx(0, 0) = 1.0 / box;
    jx(1, 0) = -1.0 / box;
    jx(2, 1) = 1.0 / box;
    jx(3, 1) = -1.0 / box;
  }
  int stage_family(int i) const noexcept { return i < 4 ? 0 : 1; }
  int terminal_family(int) const noexcept { return 2; }
};

int* volatile g_probe = nullptr;
long g_callbacks = 0;
void on_iteration(const excaplan::solver::IterationRecord&, void*) noexcept { ++g_callbacks; }

/// Runs f with heap allocation forbidden (Eigen) and counted (allocations and releases alike);
/// returns the number of violations.
template <class F>
long heap_events(F&& f) {
  const long eigen0 = g_eigen_assert_failures.load();
  Eigen::internal::set_is_malloc_allowed(false);
  excaplan::test::AllocationScope scope;
  f();
  scope.stop();
  Eigen::internal::set_is_malloc_allowed(true);
  return scope.allocations() + scope.deallocations() + (g_eigen_assert_failures.load() - eigen0);
}

}  // namespace

EXCAPLAN_TEST_ALLOCATION_COUNTER_IS_LIVE("[solver][no_malloc]")

TEST_CASE("The allocation checks of this test are live", "[solver][no_malloc]") {
  // Proves the detectors fire here, so that zero counts below mean something. The operator-new
  // counter must; Eigen's check only fires when the linker kept this TU's copy of Eigen's inline
  // aligned_malloc (optimised builds inline it; unoptimised ones may merge it with another TU's
  // copy compiled without EIGEN_RUNTIME_NO_MALLOC), so it is reported, not required.
  // Through a volatile pointer: GCC may drop a new/delete pair it can see whole.
  CHECK(heap_events([] { delete (g_probe = new int(3)); }) > 0);
  const long eigen_events = heap_events([] {
    Eigen::VectorXd v(64);
    v.setZero();
  });
  if (eigen_events == 0) WARN("Eigen's runtime malloc check is not live in this build");
}

TEST_CASE("AlDdp::solve allocates nothing", "[solver][no_malloc]") {
  const Unicycle problem;
  AlDdp<Unicycle>::Options options;
  options.max_iterations = 200;
  options.max_time = 10.0;  // exercises the clock path
  AlDdp<Unicycle> solver(problem, 40, options);
  solver.set_callback(&on_iteration);
  Unicycle::Vx x0(0.0, 0.0, 0.0);

  AlDdp<Unicycle>::Result cold, warm;
  CHECK(heap_events([&] {
          solver.set_initial_inputs(Unicycle::Vu(0.5, 0.0));
          cold = solver.solve(x0);
        }) == 0);
  INFO("cold: " << cold.status << " after " << cold.iterations << " iterations");
  CHECK(cold.status == Status::solved);
  CHECK(cold.iterations >= 5);  // line searches, multiplier and penalty updates all ran
  CHECK(cold.outer_iterations >= 2);
  CHECK(g_callbacks > 0);
  CHECK(cold.family_violation[1] <= options.constraint_tolerance);

  CHECK(heap_events([&] {
          x0 = solver.state(1);
          solver.shift();
          warm = solver.solve(x0);
          solver.solve(Unicycle::Vx(std::nan(""), 0.0, 0.0));  // invalid_input path
        }) == 0);
  CHECK(warm.status == Status::solved);

  CHECK(heap_events([&] {
          solver.reset();
          AlDdp<Unicycle>::Options tight = options;
          tight.max_time = 1e-6;
          solver.set_options(tight);
          solver.solve(Unicycle::Vx(0.0, 0.0, 0.0));  // max_time path
        }) == 0);
}
