// FeedbackLinearizingPid::compute and the plan interpolator allocate nothing. The allocation
// counter replaces the global allocation functions of this test executable (one TU only).
#include "support/allocation_counter.hpp"
#include "support/model_fixtures.hpp"

#include <excaplan/control/feedback_linearizing_pid.hpp>
#include <excaplan/control/reference_interpolator.hpp>

#include <catch2/catch.hpp>

#include <limits>
#include <vector>

using namespace excaplan;
using excaplan::test::default_model;

EXCAPLAN_TEST_ALLOCATION_COUNTER_IS_LIVE("[controller][malloc]")

TEST_CASE("the controller and the interpolator do not allocate", "[controller][interpolator][malloc]") {
  const Model& m = default_model();
  FeedbackLinearizingPid pid(m);
  ReferenceInterpolator interp(m.linkage(), 51);
  // An MPC-sized plan (N = 50) in fixed-size storage and in dynamic storage.
  Eigen::Matrix<double, 8, 51> X;
  Eigen::Matrix<double, 4, 50> V;
  const Limits& lim = m.limits();
  for (int k = 0; k <= 50; ++k) X.col(k) << 0.5 * (lim.q_L_min() + lim.q_L_max()), Eigen::Vector4d::Constant(0.01);
  V.setZero();
  const ReferenceInterpolator::States Xd = X;
  const ReferenceInterpolator::Inputs Vd = V;
  const std::vector<Eigen::Vector4d> poses = test::random_joint_angles(32, 3, 1e-2);
  Eigen::Vector4d acc = Eigen::Vector4d::Zero();
  int ok = 0;
  long allocations = 0;
  {
    test::AllocationScope scope;
    for (int k = 0; k < 1000; ++k) {
      const auto s = k % 2 ? interp.set_plan(0.02 * k, 0.02, X, V) : interp.set_plan(0.02 * k, 0.02, Xd, Vd);
      JointReference ref;
      if (s == ReferenceStatus::ok && interp.joint(0.02 * k + 0.5, ref) == ReferenceStatus::ok) ++ok;
      const Eigen::Vector4d& q = poses[size_t(k % 32)];
      const ControlOutput c = pid.compute(q, Eigen::Vector4d::Constant(0.01), ref, Eigen::Vector4d::Constant(100.0), 1e-3);
      acc += c.u;
      Eigen::Vector4d bad = q;
      bad(0) = std::numeric_limits<double>::quiet_NaN();
      acc += pid.compute(bad, Eigen::Vector4d::Zero(), ref, Eigen::Vector4d::Zero(), 1e-3).u;
    }
    allocations = scope.allocations();
  }
  CHECK(ok == 1000);
  CHECK(acc.allFinite());
  CHECK(allocations == 0);
}
