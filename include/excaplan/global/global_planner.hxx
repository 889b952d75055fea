#pragma once
/// @file global_planner.hxx
/// @brief Definitions of global_planner.hpp (included by it in header-only mode; compiled by
///        src/global/global_planner.cpp into excaplan::compiled otherwise).

#include "excaplan/global/global_planner.hpp"

#include "excaplan/global/transfer_ground.hpp"
#include "excaplan/global/transfer_problem.hpp"
#include "excaplan/model/pump_flow.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <exception>
#include <string>
#include <utility>
#include <vector>

namespace excaplan::global {

EXCAPLAN_INLINE GlobalPlanner::GlobalPlanner(const Model& model, GlobalPlannerOptions options)
    : model_(model), options_(std::move(options)) {
  if (!(options_.join_room_duration > 0.0 && std::isfinite(options_.join_room_duration)))
    excaplan::detail::raise("global planner: join_room_duration must be finite and positive");
  excaplan::detail::validate_dig_options(options_.dig);
  segment_durations({Eigen::Vector4d::Zero(), Eigen::Vector4d::Ones()}, model_.limits(), options_.timing);
}

EXCAPLAN_INLINE Eigen::Vector4d GlobalPlanner::start_lengths(const GlobalTask& task) const {
  Eigen::Vector4d q_L;
  const LinkageStatus s = model_.linkage().try_cylinder_lengths(task.start_q_theta, q_L);
  if (s != LinkageStatus::ok)
    excaplan::detail::raise(std::string("global planner: start_q_theta is ") + to_string(s) +
                            " (outside the joint ranges the cylinder strokes reach)");
  return q_L;
}

EXCAPLAN_INLINE Eigen::Vector4d GlobalPlanner::dump_lengths(const GlobalTask& task) const {
  if (!task.dump_tip.allFinite() || !std::isfinite(task.dump_swing))
    excaplan::detail::raise("global planner: the dump pose must be finite");
  if (task.dump_tip(2) > M_PI)
    excaplan::detail::raise("global planner: the dump pose has theta > pi (the bucket would spill onto the wrist)");
  const InverseKinematicsResult ik = model_.inverse_kinematics(task.dump_tip, task.dump_swing);
  if (!ik.ok())
    excaplan::detail::raise(std::string("global planner: the dump pose [") + std::to_string(task.dump_tip(0)) +
                            ", " + std::to_string(task.dump_tip(1)) + ", " + std::to_string(task.dump_tip(2)) +
                            "] at swing " + std::to_string(task.dump_swing) + " is " + to_string(ik.status) +
                            " (inverse kinematics)");
  return ik.q_L;
}

EXCAPLAN_INLINE GlobalPlan GlobalPlanner::plan(const GlobalTask& task, nlp::Backend backend) const {
  const auto start = Clock::now();
  check_task(task);
  GlobalPlan out;
  out.q_start = start_lengths(task);
  out.q_dump = dump_lengths(task);
  const auto t_dig = Clock::now();
  out.dig = plan_dig(model_, task.terrain, task.swing_dig, backend, options_.dig);
  out.phase_times[1] = seconds(t_dig);
  finish(task, backend, out, start);
  return out;
}

EXCAPLAN_INLINE GlobalPlan GlobalPlanner::plan_transfers(const GlobalTask& task, const DigPlan& dig,
                                             nlp::Backend backend) const {
  const auto start = Clock::now();
  check_task(task);
  GlobalPlan out;
  out.q_start = start_lengths(task);
  out.q_dump = dump_lengths(task);
  out.dig = dig;
  out.phase_times[1] = dig.solve_time;
  finish(task, backend, out, start);
  return out;
}

EXCAPLAN_INLINE void GlobalPlanner::join_velocities(const std::vector<Eigen::Vector4d>& waypoints,
                                                    Eigen::Vector4d& v_start, Eigen::Vector4d& v_end) const {
  v_start.setZero();
  v_end.setZero();
  if (options_.join_velocity == JoinVelocity::zero) return;
  const Limits& lim = model_.limits();
  const CubicSpline4 natural =
      CubicSpline4::natural(knot_times(segment_durations(waypoints, lim, options_.timing)), waypoints);
  v_start = natural.velocities().front();
  v_end = natural.velocities().back();
  const Eigen::Vector4d vmin = options_.timing.speed_factor * lim.velocity_min;
  const Eigen::Vector4d vmax = options_.timing.speed_factor * lim.velocity_max;
  const Eigen::Vector4d q_min = lim.q_L_min(), q_max = lim.q_L_max();
  const double n = TransferProblem::kDegree, T = options_.join_room_duration;
  double flow_factor = options_.timing.flow_factor;
  if (options_.approach.flow_limits) flow_factor = std::min(flow_factor, options_.approach.flow_fraction);
  if (options_.carry.flow_limits) flow_factor = std::min(flow_factor, options_.carry.flow_fraction);
  for (Eigen::Vector4d* v : {&v_start, &v_end}) {
    (*v)(0) = 0.0;  // the cabin does not turn while digging
    const double r = std::max(excaplan::detail::velocity_ratio(*v, vmin, vmax),
                              pump_flow_ratio(lim, *v) / flow_factor);
    if (r > 1.0) *v /= r;
  }
  // Phase 1 ends at L_0 with β₇ = L_0 − T v/n, phase 3 starts at L_n with β₁ = L_n + T v/n.
  const Eigen::Vector4d& L0 = waypoints.front();
  const Eigen::Vector4d& Ln = waypoints.back();
  for (int i = 1; i < 4; ++i) {
    v_start(i) = std::clamp(v_start(i), n * (L0(i) - q_max(i)) / T, n * (L0(i) - q_min(i)) / T);
    v_end(i) = std::clamp(v_end(i), n * (q_min(i) - Ln(i)) / T, n * (q_max(i) - Ln(i)) / T);
  }
  const Eigen::Vector4d dtheta = model_.linkage().evaluate_lengths(Ln).dtheta_dL();
  if (dtheta.tail<3>().dot(v_end.tail<3>()) < 0.0) v_end.setZero();
  // Eq. (9) bounds θ(β₁) ≤ π with β₁ = L_n + T v/n, which a curling bucket reaches within
  // the ≈ 7 s a flow-limited carry lasts: scale v down (bisection, θ(β₁) grows with it)
  // until it stays below π for T up to join_room_duration.
  const auto theta_at = [&](double scale) { return bucket_angle(Ln + (scale * T / n) * v_end); };
  if (theta_at(1.0) > M_PI) {
    double lo = 0.0, hi = 1.0;
    for (int it = 0; it < 40; ++it) {
      const double mid = 0.5 * (lo + hi);
      (theta_at(mid) > M_PI ? hi : lo) = mid;
    }
    v_end *= lo;
  }
}

EXCAPLAN_INLINE double GlobalPlanner::seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

EXCAPLAN_INLINE void GlobalPlanner::check_task(const GlobalTask& task) const {
  task.terrain.check();
  const Limits& lim = model_.limits();
  const auto swing_ok = [&](double psi) {
    return std::isfinite(psi) && psi >= lim.swing_angle_min && psi <= lim.swing_angle_max;
  };
  if (!swing_ok(task.swing_dig)) excaplan::detail::raise("global planner: swing_dig is outside the swing limits");
  if (!swing_ok(task.dump_swing)) excaplan::detail::raise("global planner: the dump swing is outside the swing limits");
}

EXCAPLAN_INLINE void GlobalPlanner::finish(const GlobalTask& task, nlp::Backend backend, GlobalPlan& out,
                                   Clock::time_point start) const {
  const DigPlan& dig = out.dig;
  out.volume = dig.volume;
  out.swept_volume = dig.swept_volume;
  out.capacity = model_.parameters().bucket_capacity.volume_max;
  if (!dig.success()) {
    out.status = dig.status;
    out.message = "phase 2 (dig): " + (dig.message.empty() ? std::string(nlp::to_string(dig.status)) : dig.message);
    out.plan_time = seconds(start);
    return;
  }
  if (dig.L.size() < 2) excaplan::detail::raise("global planner: the dig plan has fewer than two waypoints");
  std::vector<Eigen::Vector4d> wp(dig.L.size());
  for (std::size_t k = 0; k < dig.L.size(); ++k) {
    wp[k] << task.swing_dig, dig.L[k];
    if (!wp[k].allFinite()) excaplan::detail::raise("global planner: a dig waypoint is not finite");
  }
  join_velocities(wp, out.join_velocity_dig_start, out.join_velocity_dig_end);
  out.dig_spline = time_waypoints(wp, model_.limits(), out.join_velocity_dig_start, out.join_velocity_dig_end,
                                  options_.timing);

  // The transfers' ground: the task's wider one where it has one (its target is unused).
  const Terrain ground = task.ground ? ground_terrain(*task.ground) : task.terrain;
  TransferTask approach;
  approach.q_start = out.q_start;
  approach.q_end = wp.front();
  approach.qdot_end = out.join_velocity_dig_start;
  approach.ground.enabled = true;
  approach.ground.terrain = ground;
  approach.ground.swing_dig = task.swing_dig;
  approach.ground.contact = GroundContact::end;
  const auto t1 = Clock::now();
  out.approach = plan_transfer(model_, approach, backend, options_.approach);
  out.phase_times[0] = seconds(t1);

  TransferTask carry;
  carry.q_start = wp.back();
  carry.qdot_start = out.join_velocity_dig_end;
  carry.q_end = out.q_dump;
  carry.payload_mass = model_.payload_mass(dig.volume);
  carry.bound_bucket_angle = true;
  carry.ground.enabled = true;
  carry.ground.terrain = ground;
  carry.ground.swing_dig = task.swing_dig;
  carry.ground.contact = GroundContact::start;
  for (const Eigen::Vector3d& tip : dig.tip) carry.ground.trench.emplace_back(tip(0), tip(1));
  const double theta_end = bucket_angle(wp.back());
  out.theta_lower = std::min(theta_end, task.dump_tip(2));
  carry.theta_min = out.theta_lower;
  carry.theta_max = M_PI;
  const auto t3 = Clock::now();
  out.carry = plan_transfer(model_, carry, backend, options_.carry);
  out.phase_times[2] = seconds(t3);

  out.durations = {out.approach.duration, out.dig_spline.duration(), out.carry.duration};
  out.objective = out.approach.objective + dig.objective + out.carry.objective;
  try {
    out.trajectory = GlobalTrajectory(out.approach.curve, out.dig_spline, out.carry.curve, 1e-6);
    out.has_trajectory = true;
  } catch (const std::exception& e) {
    out.message = std::string("stitching: ") + e.what();
  }
  if (!out.approach.success()) {
    out.status = out.approach.status;
    out.message = "phase 1 (approach): " + out.approach.message;
  } else if (!out.carry.success()) {
    out.status = out.carry.status;
    out.message = "phase 3 (carry): " + out.carry.message;
  } else if (!out.has_trajectory) {
    out.status = nlp::Status::invalid_problem;
  } else {
    out.status = (dig.status == nlp::Status::solved && out.approach.status == nlp::Status::solved &&
                  out.carry.status == nlp::Status::solved)
                     ? nlp::Status::solved
                     : nlp::Status::acceptable;
  }
  out.plan_time = seconds(start);
}

EXCAPLAN_INLINE double GlobalPlanner::bucket_angle(const Eigen::Vector4d& q_L) const {
  const Eigen::Vector4d th = model_.joint_angles(q_L);
  return th(1) + th(2) + th(3);
}

}  // namespace excaplan::global
