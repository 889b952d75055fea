// Plant::step allocates nothing: friction, soil (in contact), end stops, the terrain cut and its
// commit, payload bookkeeping and sensor noise included. The allocation counter replaces the
// global allocation functions of this test executable (one TU only).
#include "support/allocation_counter.hpp"
#include "sim/loop_fixture.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/sim/plant.hpp>

#include <catch2/catch.hpp>

#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

namespace {
std::vector<double>* volatile g_sink = nullptr;  // keeps the compiler from eliding the allocation
}

EXCAPLAN_TEST_ALLOCATION_COUNTER_IS_LIVE("[plant][malloc]")

TEST_CASE("the allocation counter sees heap allocations", "[plant][malloc]") {
  long by_new = 0, by_eigen = 0;
  double sum = 0.0;
  {
    test::AllocationScope scope;
    g_sink = new std::vector<double>(10, 1.0);
    by_new = scope.allocations();
  }
  delete g_sink;
  {
    test::AllocationScope scope;
    Eigen::VectorXd v(50);
    v.setConstant(1.0);
    sum = v.sum();
    by_eigen = scope.allocations();
  }
  CHECK(by_new >= 1);
  // Eigen allocates through std::malloc, counted unless ASan owns malloc (the live-counter test
  // above says so with a WARN then).
  if (test::counts_malloc()) CHECK(by_eigen >= 1);
  CHECK(sum == 50.0);
}

TEST_CASE("Plant::step does not allocate, digging included", "[plant][malloc]") {
  const Model& m = default_model();
  test::CosineWaypoints ref;
  ref.poses = {test::pose_at(m, 8.0, 0.3, 1.3), test::pose_at(m, 7.3, -0.5, 1.8), test::pose_at(m, 6.3, 0.4, 2.6)};
  ref.segment_time = 1.5;  // faster than this the pumps cannot follow and the tip misses the ground
  PlantOptions o;
  o.noise.position_std = Eigen::Vector4d::Constant(1e-5);
  o.external.step_value = Eigen::Vector4d(0.0, 1e4, 0.0, 0.0);
  o.external.step_time = 0.3;
  Plant plant(m, o, ref.poses.front());
  MomentumObserver observer(m);
  FeedbackLinearizingPid pid(m);
  observer.reset(plant.q_theta(), plant.qdot_theta());
  Eigen::Vector4d u_applied = Eigen::Vector4d::Zero();
  bool dug = false, committed = false;
  long allocations = 0;
  {
    test::AllocationScope scope;
    for (int k = 0; k < 3000; ++k) {
      const Vector8d x = plant.measured_state();
      if (k > 0) observer.update(x.head<4>(), x.tail<4>(), u_applied, 1e-3);
      const JointReference d = ref.at(plant.time());
      const ControlOutput c = pid.compute(x.head<4>(), x.tail<4>(), d, observer.estimate(), 1e-3);
      const bool was_digging = plant.digging();
      const PlantStepResult r = plant.step(c.u);
      u_applied = r.u_applied;
      dug = dug || plant.digging();
      committed = committed || (was_digging && !plant.digging());
    }
    allocations = scope.allocations();
  }
  CHECK(dug);
  CHECK(committed);
  CHECK(plant.removed_volume() > 0.0);
  CHECK(allocations == 0);
}
