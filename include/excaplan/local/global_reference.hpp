#pragma once
/// @file global_reference.hpp
/// @brief The stitched global trajectory as the local planner's reference (eq. (14)):
///        an adapter implementing local::Reference. It lives with the local planner, which
///        depends on trajectory/, so that trajectory/ stays free of the local planner's headers.

#include "excaplan/local/reference.hpp"
#include "excaplan/trajectory/global_trajectory.hpp"

namespace excaplan {

/// @brief local::Reference over a GlobalTrajectory: evaluate(t) = trajectory.sample(t − t₀)
///        with q̈_L as the feed-forward. Holds a reference to the trajectory, which must
///        outlive it. noexcept and allocation-free like GlobalTrajectory::sample().
class GlobalReference final : public local::Reference {
 public:
  /// @param trajectory the global plan (not copied)
  /// @param start_time planner time at which the trajectory's t = 0 is reached
  explicit GlobalReference(const GlobalTrajectory& trajectory, double start_time = 0.0) noexcept
      : trajectory_(&trajectory), start_time_(start_time) {}

  local::ReferencePoint evaluate(double t) const noexcept override {
    const TrajectorySample s = trajectory_->sample(t - start_time_);
    local::ReferencePoint r;
    r.q = s.q_L;
    r.qdot = s.qdot_L;
    r.qddot = s.qddot_L;
    return r;
  }
  bool has_acceleration() const noexcept override { return true; }

  const GlobalTrajectory& trajectory() const noexcept { return *trajectory_; }
  double start_time() const noexcept { return start_time_; }

 private:
  const GlobalTrajectory* trajectory_;
  double start_time_;
};

}  // namespace excaplan
