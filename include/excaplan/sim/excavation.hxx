#pragma once
/// @file excavation.hxx
/// @brief Definitions of excavation.hpp (included by it in header-only mode; compiled by
///        src/sim/excavation.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/excavation.hpp"

#include "excaplan/env/height_field.hpp"
#include "excaplan/local/global_reference.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <utility>

namespace excaplan {

EXCAPLAN_INLINE const char* to_string(ExcavationStatus status) noexcept {
  switch (status) {
    case ExcavationStatus::target_reached: return "target_reached";
    case ExcavationStatus::stalled: return "stalled";
    case ExcavationStatus::max_passes: return "max_passes";
    case ExcavationStatus::plan_failed: return "plan_failed";
    case ExcavationStatus::plant_failed: return "plant_failed";
    case ExcavationStatus::limits_exceeded: return "limits_exceeded";
  }
  return "unknown";
}

EXCAPLAN_INLINE void ExcavationOptions::check() const {
  const auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  const auto non_negative = [](double v) { return std::isfinite(v) && v >= 0.0; };
  if (passes < 0 || passes > 10000) detail::raise("ExcavationOptions: passes must lie in [0, 10000] (0: until done)");
  if (max_auto_passes < 1 || max_auto_passes > 10000)
    detail::raise("ExcavationOptions: max_auto_passes must lie in [1, 10000]");
  if (!non_negative(settle_time)) detail::raise("ExcavationOptions: settle_time must be non-negative");
  if (!positive(grade_tolerance)) detail::raise("ExcavationOptions: grade_tolerance must be positive");
  if (!non_negative(remaining_fraction)) detail::raise("ExcavationOptions: remaining_fraction must be non-negative");
  if (!non_negative(stall_fraction)) detail::raise("ExcavationOptions: stall_fraction must be non-negative");
  if (!positive(volume_check)) detail::raise("ExcavationOptions: volume_check must be positive");
  if (!(guard_depth >= 0.0 && guard_outside_depth >= 0.0 && guard_offset >= 0.0 && guard_tracking_error > 0.0 &&
        non_negative(guard_hold_time)))
    detail::raise("ExcavationOptions: guard_depth, guard_outside_depth and guard_offset must be non-negative, "
                  "guard_tracking_error positive (infinity: off) and guard_hold_time finite and non-negative");
  if (!(guard_speed_factor > 0.0 && guard_speed_factor <= 1.0))
    detail::raise("ExcavationOptions: guard_speed_factor must lie in (0, 1]");
  if (window_retries < 0 || window_retries > 100)
    detail::raise("ExcavationOptions: window_retries must lie in [0, 100]");
  if (force_replans < 0 || force_replans > 10) detail::raise("ExcavationOptions: force_replans must lie in [0, 10]");
  if (!(force_check_fraction > 0.0))
    detail::raise("ExcavationOptions: force_check_fraction must be positive (infinity: no check)");
  if (!(positive(terrain_spacing) && terrain_spacing >= 1e-3))
    detail::raise("ExcavationOptions: terrain_spacing must be at least 1 mm");
  if (!(dig_max_step > 0.0)) detail::raise("ExcavationOptions: dig_max_step must be positive (infinity: unbounded)");
  if (!(dig_max_rake > 0.0)) detail::raise("ExcavationOptions: dig_max_rake must be positive (infinity: unbounded)");
  if (approach_contact_samples < 0 || approach_contact_samples > 50)
    detail::raise("ExcavationOptions: approach_contact_samples must lie in [0, 50]");
  if (!(pass_dig_mu_strategy.empty() || pass_dig_mu_strategy == "monotone" || pass_dig_mu_strategy == "adaptive"))
    detail::raise("ExcavationOptions: pass_dig_mu_strategy must be \"monotone\", \"adaptive\" or empty");
  goal.check();
  pass.check();
  layer_force.check();
}

EXCAPLAN_INLINE double ExcavationResult::total_volume() const {
  double v = 0.0;
  for (const PassResult& p : passes) v += p.volume;
  return v;
}

EXCAPLAN_INLINE double gap_to_target(const HeightProfile& surface, const Terrain& terrain) {
  double gap = 0.0;
  for (int i = 0; i <= 200; ++i) {
    const double x = terrain.x_min + (terrain.x_max - terrain.x_min) * i / 200.0;
    gap = std::max(gap, surface.height(x) - terrain.target.value(x));
  }
  return gap;
}

namespace detail {

// Ground + bucket + dumped + spilled away from the profile's plane, m³ (the plant's profile
// over its whole grid): constant but for rounding.
EXCAPLAN_INLINE double soil_total(const Plant& plant, double width) {
  const HeightProfile& g = plant.terrain();
  const SoilLedger& ledger = plant.soil_ledger();
  return width * g.integral(g.x_start(), g.x_end()) + plant.payload_volume() + ledger.dumped +
         ledger.spilled_off_profile;
}

// What the dig's tip path cuts from `ground`, m³ (capped at the plan's capacity).
EXCAPLAN_INLINE double cut_volume(HeightProfile ground, const global::DigPlan& dig, double width) {
  Eigen::Matrix2Xd path(2, Eigen::Index(dig.tip.size()));
  for (size_t k = 0; k < dig.tip.size(); ++k) path.col(Eigen::Index(k)) = dig.tip[k].head<2>();
  return width * ground.cut(path);
}

// The ground as cut over the whole region, with the target kept at least 1 mm below it.
EXCAPLAN_INLINE Terrain whole_region(const HeightProfile& ground, const Terrain& region, double spacing) {
  const HeightField surface = HeightField::resample(ground, region.x_min, region.x_max, spacing);
  Eigen::VectorXd floor(surface.size());
  for (Eigen::Index i = 0; i < floor.size(); ++i)
    floor(i) = std::min(region.target_height(surface.knots()(i)), surface.heights()(i) - 1e-3);
  Terrain t;
  t.surface = surface;
  t.target = HeightField(surface.knots(), floor, "target");
  t.x_min = region.x_min;
  t.x_max = region.x_max;
  const double gap = t.smallest_gap().second;
  if (gap < 0.0) t.target = HeightField(surface.knots(), floor.array() - (2.0 * -gap + 1e-3), "target");
  t.check();
  return t;
}

// The plant's cylinders give a little at their end stops; a plan starts within the strokes.
EXCAPLAN_INLINE Eigen::Vector4d within_strokes(const Model& model, const Eigen::Vector4d& q_theta) {
  return model.joint_angles(model.linkage().clamped_lengths(model.cylinder_lengths(q_theta)));
}

// How the pass guard gets the bucket out (ExcavationOptions::guard_depth): hold still where it
// stopped, lift the tip straight up at its bucket angle until it clears the ground within a
// bucket length, then carry to the dump pose like phase 3.
struct Retreat {
  GlobalTrajectory trajectory;  // hold, lift (the phase-2 slot), carry
  global::TransferPlan carry;
  double plan_time = 0.0;
};

EXCAPLAN_INLINE Retreat plan_retreat(const Model& model, const Plant& plant, const global::GlobalPlanner& planner,
                                     const WaypointTimingOptions& lift_timing, const global::GlobalTask& task,
                                     const Terrain& region, const Eigen::Vector4d& q_dump, nlp::Backend backend,
                                     double hold_time) {
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  Retreat out;
  const Eigen::Vector4d q0 = within_strokes(model, plant.measured_state().head<4>());
  const Eigen::Vector3d e0 = model.tip_pose(q0);
  const HeightProfile& cut = plant.cut_surface();
  const global::TransferOptions& carry_options = planner.options().carry;
  double top = -std::numeric_limits<double>::infinity();
  const double reach = model.geometry().bucket_length;
  for (int k = -8; k <= 8; ++k) top = std::max(top, cut.height(e0(0) + reach * k / 8.0));
  top += carry_options.clearance_margin + 0.1;
  std::vector<Eigen::Vector4d> lift{model.cylinder_lengths(q0)};
  for (int k = 1; k <= 400; ++k) {  // 5 cm apart
    const double z = std::min(e0(1) + 0.05 * k, top);
    const InverseKinematicsResult ik = model.inverse_kinematics(Eigen::Vector3d(e0(0), z, e0(2)), q0(0));
    if (!ik.ok()) break;  // as high as this bucket angle reaches
    lift.push_back(ik.q_L);
    if (z >= top) break;
  }
  if (lift.size() < 2) lift.push_back(lift.back());
  const Eigen::Vector4d rest = Eigen::Vector4d::Zero();
  const CubicSpline4 lift_path = time_waypoints(lift, model.limits(), rest, rest, lift_timing);

  global::TransferTask carry;
  carry.q_start = lift.back();
  carry.q_end = q_dump;
  carry.payload_mass = plant.payload_mass();
  carry.bound_bucket_angle = true;
  carry.theta_min = std::min(e0(2), task.dump_tip(2));
  carry.theta_max = M_PI;
  const double a = std::max(cut.x_start(), region.x_min - 3.0), b = std::min(cut.x_end(), region.x_max + 3.0);
  carry.ground.enabled = true;
  carry.ground.terrain = global::ground_terrain(HeightField::resample(cut, a, b, 0.05));
  carry.ground.swing_dig = task.swing_dig;
  carry.ground.contact = global::GroundContact::start;
  out.carry = global::plan_transfer(model, carry, backend, carry_options);
  if (out.carry.success()) {
    GlobalTrajectory::Curve::ControlPoints still;
    still.colwise() = lift.front();
    out.trajectory =
        GlobalTrajectory(GlobalTrajectory::Curve(still, std::max(hold_time, 1e-3)), lift_path, out.carry.curve, 1e-6);
  }
  out.plan_time = std::chrono::duration<double>(Clock::now() - start).count();
  return out;
}

}  // namespace detail

EXCAPLAN_INLINE HeightField pass_transfer_ground(const HeightProfile& ground, const Terrain& pass, const Terrain& region) {
  const double a = std::max(ground.x_start(), std::min(region.x_min, pass.x_min) - 3.0);
  const double b = std::min(ground.x_end(), std::max(region.x_max, pass.x_max) + 3.0);
  const Eigen::Index n = std::max<Eigen::Index>(2, Eigen::Index(std::ceil((b - a) / 0.05)) + 1);
  Eigen::VectorXd x = Eigen::VectorXd::LinSpaced(n, a, b), z(n);
  for (Eigen::Index i = 0; i < n; ++i)
    z(i) = x(i) >= pass.x_min && x(i) <= pass.x_max ? pass.surface_height(x(i)) : ground.height(x(i));
  return HeightField(x, z, "transfer ground");
}

EXCAPLAN_INLINE global::GlobalPlannerOptions pass_planner_options(const ExcavationOptions& options) {
  global::GlobalPlannerOptions o = options.planner;
  if (!options.pass_planning) return o;
  o.dig.max_step = std::min(o.dig.max_step, options.dig_max_step);
  o.dig.max_rake = std::min(o.dig.max_rake, options.dig_max_rake);
  o.approach.clearance_contact_samples = std::max(o.approach.clearance_contact_samples, options.approach_contact_samples);
  o.timing.shape_preserving = o.timing.shape_preserving || options.shape_preserving_dig;
  if (!options.pass_dig_mu_strategy.empty()) {
    auto& strings = o.dig.solver.ipopt_string_options;
    strings.erase(std::remove_if(strings.begin(), strings.end(), [](const auto& e) { return e.first == "mu_strategy"; }),
                  strings.end());
    strings.emplace_back("mu_strategy", options.pass_dig_mu_strategy);
  }
  if (options.pass_dig_heel_screen >= 0) o.dig.heel_screen = options.pass_dig_heel_screen;
  return o;
}

EXCAPLAN_INLINE ExcavationResult simulate_excavation(const Model& model, const global::GlobalTask& first_task,
                                                     const ExcavationOptions& options,
                                                     const std::function<void(const PassResult&, int)>& on_pass) {
  options.check();
  {
    Eigen::Vector4d q_L;
    const Linkage& linkage = model.linkage();
    if (linkage.try_cylinder_lengths(first_task.start_q_theta, q_L) != LinkageStatus::ok ||
        linkage.check_lengths(q_L) != LinkageStatus::ok)
      detail::raise("simulate_excavation: the task's start_q_theta lies outside the strokes or the swing limits");
  }
  ExcavationResult result;
  const Terrain& region = first_task.terrain;
  const double width = model.geometry().bucket_width;
  const double v_max = model.parameters().bucket_capacity.volume_max;
  const double x_lo = std::min(0.0, region.x_min - 1.0), x_hi = std::max(12.0, region.x_max + 1.0);
  Plant plant(model, region.surface.to_profile(x_lo, x_hi, options.terrain_spacing), options.plant,
              first_task.start_q_theta);
  result.surfaces.push_back(plant.terrain());
  result.goal = achievable_goal(model, region, plant.terrain(), first_task.swing_dig, options.goal);
  const double soil_before = detail::soil_total(plant, width);

  global::GlobalTask task = first_task;
  const global::GlobalPlannerOptions planner_options = pass_planner_options(options);
  const global::GlobalPlanner planner(model, planner_options);
  // Over a window the pass guard stopped: slower, and into the soil from rest.
  global::GlobalPlannerOptions careful_options = planner_options;
  careful_options.timing.speed_factor *= options.guard_speed_factor;
  careful_options.join_velocity = global::JoinVelocity::zero;
  const global::GlobalPlanner careful_planner(model, careful_options);
  std::vector<PassWindow> guarded;  // windows of passes the guard stopped
  const auto was_guarded = [&guarded](const PassWindow& w) {
    return std::any_of(guarded.begin(), guarded.end(), [&](const PassWindow& g) { return w.x_lo < g.x_hi && g.x_lo < w.x_hi; });
  };
  std::unique_ptr<GlobalReference> reference;
  std::unique_ptr<GlobalTrajectory> retreat_path;  // the pass guard's way out
  std::unique_ptr<ClosedLoop> loop;
  const int pass_limit = options.passes > 0 ? options.passes : options.max_auto_passes;
  int small_passes = 0, last_small_pass = 0;
  std::vector<PassWindow> avoid;  // windows whose plans failed, set aside until a pass succeeds
  // Windows whose last pass removed less than stall_fraction of a bucket (the dig's local
  // optimum there is poor, or the soil is out of its reach): dig elsewhere first, until a pass
  // removes more; when nothing else is left they come back.
  std::vector<PassWindow> unproductive;
  const auto set_aside = [&]() {
    std::vector<PassWindow> all = avoid;
    all.insert(all.end(), unproductive.begin(), unproductive.end());
    return all;
  };
  // The next pass's window away from the unproductive ones, or among them when nothing else
  // is left.
  const auto next_window = [&](PassWindow& w, Terrain& t, const HeightProfile* cap) {
    if (plan_next_pass(plant.terrain(), result.goal, v_max / width, options.pass, w, t, unproductive, cap)) return true;
    if (unproductive.empty()) return false;
    unproductive.clear();
    return plan_next_pass(plant.terrain(), result.goal, v_max / width, options.pass, w, t, {}, cap);
  };
  // The dig's terrain, and the ground the transfers keep clear of, for a pass's window.
  const auto use_window = [&](const Terrain& t) {
    task.terrain = t;
    if (options.pass_planning) task.ground = pass_transfer_ground(plant.terrain(), t, region);
  };
  const SoilModel site_soil(options.planning_soil.value_or(options.plant.parameters.soil), model.parameters());
  std::optional<HeightProfile> depth_cap;  // this pass's force-limited layer depth
  double t = 0.0;
  bool done = false;
  for (int pass = 1; pass <= pass_limit && !done; ++pass) {
    PassResult r;
    r.start_time = t;
    Terrain pass_terrain;
    if (options.force_limited_layers && options.pass_planning)
      depth_cap = force_limited_layer_depth(model, site_soil, plant.terrain(), region.x_min, region.x_max,
                                            options.pass.layer_depth, options.layer_force);
    const HeightProfile* cap = depth_cap ? &*depth_cap : nullptr;
    if (!options.pass_planning) {
      pass_terrain = pass == 1 ? region : detail::whole_region(plant.terrain(), region, options.pass.spacing);
      r.window.x_lo = region.x_min;
      r.window.x_hi = region.x_max;
      r.window.layer_depth = std::numeric_limits<double>::infinity();
    } else if (!next_window(r.window, pass_terrain, cap)) {
      // Nothing thicker than done_tolerance is left above the goal; only over-digging can
      // still put the grade out of tolerance, and no pass can fill it.
      const GoalGap gap = goal_gap(plant.terrain(), result.goal);
      if (gap.max_abs <= options.grade_tolerance) {
        result.status = ExcavationStatus::target_reached;
      } else {
        result.status = ExcavationStatus::stalled;
        result.message = "no soil is left above the goal, but the ground lies " + detail::format_number(gap.max_below) +
                         " m below it at worst (dug too deep)";
      }
      break;
    }
    use_window(pass_terrain);
    task.start_q_theta = detail::within_strokes(model, plant.q_theta());
    // Every global plan of the pass, kept or not, counts in its plan time.
    const auto account = [&r](const global::GlobalPlan& g) {
      r.plan_time += g.plan_time;
      r.dig_time += g.phase_times[1];
      r.dig_guess_time += g.dig.guess_time;
      r.transfer_time += g.phase_times[0] + g.phase_times[2];
      r.dig_iterations += g.dig.iterations;
      r.transfer_iterations += g.approach.iterations + g.carry.iterations;
    };
    // A task the planner rejects (it throws on bad input) fails the plan, not the job's caller:
    // the pass's task comes from the ground as cut and the state as measured.
    const auto plan_with = [&](const global::GlobalPlanner& p) {
      try {
        return p.plan(task, options.backend);
      } catch (const std::exception& e) {
        global::GlobalPlan rejected;
        rejected.status = nlp::Status::invalid_problem;
        rejected.message = std::string("the planner rejected the pass's task: ") + e.what();
        return rejected;
      }
    };
    const auto plan_window = [&](const PassWindow& w) { return plan_with(was_guarded(w) ? careful_planner : planner); };
    r.plan = plan_window(r.window);
    account(r.plan);
    // The plan's volume against what its path cuts from the real ground.
    const auto volume_agrees = [&]() {
      r.planned_volume = r.plan.swept_volume;
      r.predicted_volume = std::min(detail::cut_volume(plant.terrain(), r.plan.dig, width), r.plan.capacity);
      const double reference_volume = std::max(std::min(r.planned_volume, r.plan.capacity), 1e-9);
      return std::abs(r.predicted_volume - reference_volume) <= options.volume_check * reference_volume;
    };
    const auto succeeded = [](const global::GlobalPlan& g) { return g.success() && g.has_trajectory; };
    // Re-plans: on a finer height field when the volumes disagree; without the overlap and on a
    // coarser, smoother one when the plan failed.
    // A re-plan counts, and says why it happened.
    const auto replanned = [&](const global::GlobalPlan& g, ReplanCause cause) {
      account(g);
      ++r.replans;
      r.replan_cause = cause;
    };
    const auto replan = [&](const PassPlannerOptions& po, ReplanCause cause) {
      PassWindow w;
      if (!plan_next_pass(plant.terrain(), result.goal, v_max / width, po, w, pass_terrain, set_aside(), cap)) return;
      use_window(pass_terrain);
      global::GlobalPlan again = plan_window(w);
      replanned(again, cause);
      if (succeeded(again) || !succeeded(r.plan)) {
        r.plan = std::move(again);
        r.window = w;
      }
    };
    if (succeeded(r.plan) && !volume_agrees() && options.pass_planning) {
      PassPlannerOptions finer = options.pass;
      finer.spacing = std::min(finer.spacing, options.terrain_spacing);
      replan(finer, ReplanCause::volume);
    } else if (!succeeded(r.plan) && options.pass_planning) {
      PassPlannerOptions plain = options.pass;
      plain.overlap = 0.0;
      plain.spacing = std::max(plain.spacing, 0.1);
      replan(plain, ReplanCause::failed);
      if (!succeeded(r.plan) && r.plan.status == nlp::Status::max_iterations) {
        // A cut ground can leave the dig NLP slow rather than infeasible: a longer budget once.
        global::GlobalPlannerOptions patient = planner_options;
        patient.dig.solver.max_iterations *= 4;
        global::GlobalPlan again = plan_with(global::GlobalPlanner(model, patient));
        replanned(again, ReplanCause::failed);
        if (succeeded(again)) r.plan = std::move(again);
      }
      // A dig that starts at the foot of a wall can have its heel inside the wall, where no
      // approach reaches it: once more with the bucket entering from the air. Only now: such a
      // dig starts higher and dives down the wall, which the pass guard often stops.
      if (!succeeded(r.plan) && nlp::is_success(r.plan.dig.status) && !r.plan.approach.success()) {
        global::GlobalPlannerOptions entering = was_guarded(r.window) ? careful_options : planner_options;
        entering.dig.entry_heel = true;
        global::GlobalPlan again = plan_with(global::GlobalPlanner(model, entering));
        replanned(again, ReplanCause::failed);
        if (succeeded(again)) r.plan = std::move(again);
      }
      // An operator digs elsewhere when one spot is awkward: the failed window waits until
      // the ground around it has changed.
      for (int k = 0; k < options.window_retries && !succeeded(r.plan); ++k) {
        avoid.push_back(r.window);
        PassWindow w;
        if (!plan_next_pass(plant.terrain(), result.goal, v_max / width, options.pass, w, pass_terrain, set_aside(),
                            cap))
          break;
        use_window(pass_terrain);
        global::GlobalPlan again = plan_window(w);
        replanned(again, ReplanCause::failed);
        r.window = w;
        r.plan = std::move(again);
      }
    }
    // The kept dig against the site's soil at its own waypoints: where the cap's single rake
    // was optimistic, a thinner layer (the usage grows about as the depth).
    const auto force_usage = [&]() {
      return dig_force_usage(model, site_soil, plant.terrain(), r.plan.dig.L, r.plan.dig.tip);
    };
    if (depth_cap && succeeded(r.plan)) {
      r.force_usage = force_usage();
      for (int k = 0; k < options.force_replans && r.force_usage > options.force_check_fraction; ++k) {
        const double f = std::max(0.5, options.layer_force.force_fraction / r.force_usage);
        const Eigen::VectorXd thinner =
            (f * depth_cap->heights().cwiseMin(options.pass.layer_depth)).cwiseMax(options.layer_force.min_depth);
        depth_cap = HeightProfile(depth_cap->x_start(), depth_cap->spacing(), thinner);
        cap = &*depth_cap;
        replan(options.pass, ReplanCause::force);  // keeps the plan it has when the new one fails
        r.force_usage = force_usage();
      }
    }
    if (succeeded(r.plan)) volume_agrees();
    if (!r.plan.success() || !r.plan.has_trajectory) {
      result.status = ExcavationStatus::plan_failed;
      result.message = "pass " + std::to_string(pass) + ": " + nlp::to_string(r.plan.status) + ": " + r.plan.message;
      if (!avoid.empty())
        result.message += " (the plans of " + std::to_string(avoid.size()) + " window" +
                          (avoid.size() > 1 ? "s" : "") + " tried before it failed too)";
      result.passes.push_back(std::move(r));
      break;
    }
    avoid.clear();
    result.passes.push_back(std::move(r));
    PassResult& p = result.passes.back();
    auto next_reference = std::make_unique<GlobalReference>(p.plan.trajectory, t);
    if (!loop) {
      loop = std::make_unique<ClosedLoop>(model, plant, *next_reference, options.loop);
    } else {
      loop->set_reference(*next_reference);
      loop->restart(t);
    }
    reference = std::move(next_reference);
    const double ground_before = width * plant.terrain().integral(plant.terrain().x_start(), plant.terrain().x_end());
    std::vector<ClosedLoopSample>* log = options.keep_log ? &result.log : nullptr;
    // The pass guard watches the measured tip while it cuts: below the ground as it was before
    // this dig (a site's survey, not the plant's truth).
    const ClosedLoopStopTest guard = [&](const ClosedLoopProbe& probe) {
      const Eigen::Vector3d e = model.tip_pose(probe.q_theta), e_ref = model.tip_pose(probe.q_theta_reference);
      if (!(e(1) < plant.terrain().height(e(0)))) return false;
      const double below = result.goal.height(e(0)) - e(1), below_ref = result.goal.height(e_ref(0)) - e_ref(1);
      const bool inside = e(0) >= region.x_min && e(0) <= region.x_max;
      if (below > (inside ? options.guard_depth : options.guard_outside_depth) && below - below_ref > options.guard_offset)
        p.stop = PassStop::below_goal;
      else if ((probe.tip - probe.tip_reference).norm() > options.guard_tracking_error)
        p.stop = PassStop::off_reference;
      else return false;
      p.stop_time = probe.t;
      return true;
    };
    const bool guard_on = std::isfinite(options.guard_depth) || std::isfinite(options.guard_outside_depth) ||
                          std::isfinite(options.guard_tracking_error);
    const bool stopped = loop->run(t + p.plan.trajectory.duration() + options.settle_time, p.stats, log,
                                   guard_on ? guard : ClosedLoopStopTest{});
    // A first stop over a window is not the window's fault yet: the careful plan tries again.
    bool excused = false;
    if (stopped) {
      excused = !was_guarded(p.window);
      guarded.push_back(p.window);
      detail::Retreat retreat = detail::plan_retreat(model, plant, planner, careful_options.timing, task, region,
                                                     p.plan.q_dump, options.backend, options.guard_hold_time);
      p.retreat = retreat.carry;
      p.plan_time += retreat.plan_time;
      p.transfer_time += retreat.plan_time;
      p.transfer_iterations += retreat.carry.iterations;
      if (retreat.carry.success()) {
        retreat_path = std::make_unique<GlobalTrajectory>(std::move(retreat.trajectory));
        reference = std::make_unique<GlobalReference>(*retreat_path, loop->time());
        loop->set_reference(*reference);
        loop->restart(loop->time());
        loop->run(loop->time() + retreat_path->duration() + options.settle_time, p.stats, log);
      } else {
        result.status = ExcavationStatus::plan_failed;
        result.message = "pass " + std::to_string(pass) + ": the lift out after the pass guard stopped it (" +
                         to_string(p.stop) + "): " + nlp::to_string(p.retreat.status) + ": " + p.retreat.message;
        done = true;
      }
    }
    result.log_pass.resize(result.log.size(), pass);
    result.stats.merge(p.stats);
    t = loop->time();
    p.end_time = t;
    plant.commit_cut();
    p.volume = plant.dump_payload();  // at the dump pose, outside the dig region
    p.removed_volume = ground_before - width * plant.terrain().integral(plant.terrain().x_start(), plant.terrain().x_end());
    result.surfaces.push_back(plant.terrain());
    p.gap = goal_gap(plant.terrain(), result.goal);
    p.remaining_volume = width * p.gap.remaining_area;
    if (on_pass) on_pass(p, pass);
    if (done) break;  // the lift out failed: the bucket is still where the guard stopped it
    if (p.stats.plant_failures > 0) {
      result.status = ExcavationStatus::plant_failed;
      result.message = "the plant rejected a command in pass " + std::to_string(pass);
      break;
    }
    if (p.remaining_volume < options.remaining_fraction * v_max && p.gap.max_abs <= options.grade_tolerance) {
      result.status = ExcavationStatus::target_reached;
      done = true;
    } else if (p.removed_volume < options.stall_fraction * v_max) {
      if (!excused) {
        unproductive.push_back(p.window);
        if (++small_passes >= 2) {
          result.status = ExcavationStatus::stalled;
          result.message = "passes " + std::to_string(last_small_pass) + " and " + std::to_string(pass) +
                           " each removed less than " + detail::format_number(options.stall_fraction) + " of a bucket";
          done = true;
        }
        last_small_pass = pass;
      }
    } else {
      small_passes = 0;
      unproductive.clear();
    }
    if (!done && pass == pass_limit) result.status = ExcavationStatus::max_passes;
  }
  result.volume_balance = detail::soil_total(plant, width) - soil_before;
  // A run that exceeded a limit does not say ok, whatever else it reached.
  if (result.ok()) {
    const std::string limits = result.stats.limit_report(ClosedLoop::kLimitTolerance);
    if (!limits.empty()) {
      result.message = (result.status == ExcavationStatus::target_reached ? "target reached, but " : "") + limits;
      result.status = ExcavationStatus::limits_exceeded;
    }
  }
  return result;
}

}  // namespace excaplan
