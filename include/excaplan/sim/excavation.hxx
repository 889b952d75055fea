#pragma once
/// @file excavation.hxx
/// @brief Definitions of excavation.hpp (included by it in header-only mode; compiled by
///        src/sim/excavation.cpp into excaplan::compiled otherwise).
#include "excaplan/sim/excavation.hpp"

#include "excaplan/trajectory/global_reference.hpp"

#include <algorithm>
#include <memory>
#include <string>
#include <utility>

namespace excaplan {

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

EXCAPLAN_INLINE Terrain refit_terrain(const HeightProfile& profile, const Terrain& region, int degree) {
  const PolynomialFit fit = profile.to_polynomial_fit(degree, region.x_min, region.x_max);
  Polynomial surface = fit.raised(0.01);
  double lift = 0.0;
  for (int i = 0; i <= 400; ++i) {
    const double x = region.x_min + (region.x_max - region.x_min) * i / 400.0;
    lift = std::max(lift, region.target.value(x) - surface.value(x));
  }
  if (lift > 0.0) {
    Eigen::VectorXd c = surface.coefficients();
    c(0) += lift + 1e-6;
    surface = Polynomial(c, "surface");
  }
  return Terrain(surface, region.target, region.x_min, region.x_max);
}

EXCAPLAN_INLINE ExcavationResult simulate_excavation(const Model& model, const global::GlobalTask& first_task,
                                                     const ExcavationOptions& options,
                                                     const std::function<void(const PassResult&, int)>& on_pass) {
  ExcavationResult result;
  const Terrain& region = first_task.terrain;
  const double x_lo = std::min(0.0, region.x_min - 1.0), x_hi = std::max(12.0, region.x_max + 1.0);
  Plant plant(model, region.surface.to_profile(x_lo, x_hi, options.terrain_spacing), options.plant,
              first_task.start_q_theta);
  result.surfaces.push_back(plant.terrain());
  global::GlobalTask task = first_task;
  const global::GlobalPlanner planner(model, options.planner);
  std::unique_ptr<GlobalReference> reference;
  std::unique_ptr<ClosedLoop> loop;
  double t = 0.0;
  for (int pass = 1; pass <= options.passes; ++pass) {
    PassResult r;
    r.start_time = t;
    r.plan = planner.plan(task, options.backend);
    if (!r.plan.success() || !r.plan.has_trajectory) {
      result.status = "plan_failed";
      result.message = "pass " + std::to_string(pass) + ": " + nlp::to_string(r.plan.status) + ": " + r.plan.message;
      result.passes.push_back(std::move(r));
      break;
    }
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
    const std::size_t log_start = result.log.size();
    loop->run(t + p.plan.trajectory.duration() + options.settle_time, result.stats,
              options.keep_log ? &result.log : nullptr);
    result.log_pass.resize(result.log.size(), pass);
    (void)log_start;
    t = loop->time();
    p.volume = plant.payload_volume();
    plant.commit_cut();
    plant.set_payload_volume(0.0);  // dumped
    result.surfaces.push_back(plant.terrain());
    p.gap_after = gap_to_target(plant.terrain(), region);
    if (on_pass) on_pass(p, pass);
    if (result.stats.plant_failures > 0) {
      result.status = "plant_failed";
      result.message = "the plant rejected a command in pass " + std::to_string(pass);
      break;
    }
    if (p.gap_after <= options.target_tolerance) {
      result.status = "target_reached";
      break;
    }
    if (pass == options.passes) break;
    task.start_q_theta = plant.q_theta();
    task.terrain = refit_terrain(plant.terrain(), region, options.refit_degree);
  }
  // A run that exceeded a limit does not say ok, whatever else it reached.
  if (result.ok()) {
    const std::string limits = result.stats.limit_report(ClosedLoop::kLimitTolerance);
    if (!limits.empty()) {
      result.message = (result.status == "target_reached" ? "target reached, but " : "") + limits;
      result.status = "limits_exceeded";
    }
  }
  return result;
}

}  // namespace excaplan
