// MomentumObserver::update and the cylinder-space estimate allocate nothing. The allocation
// counter replaces the global allocation functions of this test executable (one TU only).
#include "support/allocation_counter.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/estimation/momentum_observer.hpp>

#include <catch2/catch.hpp>

#include <limits>
#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

EXCAPLAN_TEST_ALLOCATION_COUNTER_IS_LIVE("[observer][malloc]")

TEST_CASE("MomentumObserver::update does not allocate", "[observer][malloc]") {
  const Model& m = default_model();
  MomentumObserver observer(m);
  const std::vector<Eigen::Vector4d> poses = test::random_joint_angles(64, 9, 1e-2);
  observer.reset(poses.front(), Eigen::Vector4d::Zero());
  const Eigen::Vector4d u(1e3, -2e5, 1e5, 3e4);
  Eigen::Vector4d nan_q = poses.front();
  nan_q(0) = std::numeric_limits<double>::quiet_NaN();
  Eigen::Vector4d acc = Eigen::Vector4d::Zero();
  int ok = 0;
  long allocations = 0;
  {
    test::AllocationScope scope;
    for (int k = 0; k < 1000; ++k) {
      const Eigen::Vector4d& q = poses[size_t(k % 64)];
      const Eigen::Vector4d qd = Eigen::Vector4d::Constant(0.01 * (k % 7));
      if (observer.update(q, qd, u, 1e-3, k % 2 ? 0.0 : 500.0) == ObserverStatus::ok) ++ok;
      observer.update(nan_q, qd, u, 1e-3);  // the rejection path too
      acc += observer.estimate() + observer.estimate_cylinder_at_angles(q);
      acc += observer.estimate_cylinder(Eigen::Vector4d(0.1, 3.0, 3.5, 2.2));
    }
    allocations = scope.allocations();
  }
  CHECK(ok == 1000);
  CHECK(acc.allFinite());
  CHECK(allocations == 0);
}
