#pragma once
/// @file dig_initial_guess.hxx
/// @brief Definitions of dig_initial_guess.hpp (included by it in header-only mode; compiled by
///        src/global/dig_initial_guess.cpp into excaplan::compiled otherwise).

#include "excaplan/global/dig_initial_guess.hpp"

#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/nlp/check.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

namespace excaplan::detail {

EXCAPLAN_INLINE bool dig_reachable(const Model& model, double swing, double x, double z) {
  for (double th = 0.2; th <= 3.2; th += 0.1)
    if (model.inverse_kinematics(Eigen::Vector3d(x, z, th), swing).ok()) return true;
  return false;
}

}  // namespace excaplan::detail

namespace excaplan::global {

EXCAPLAN_INLINE DigGuess dig_initial_guess(DigProblem& problem, const DigGuessOptions& go) {
  const Model& model = problem.model();
  const Terrain& terrain = problem.terrain();
  const DigOptions& opt = problem.options();
  const double swing = problem.swing();
  const int n = problem.segments();
  const BucketCapacity& cap = model.parameters().bucket_capacity;
  const Geometry& geo = model.geometry();

  DigGuess out;
  // Where the tip reaches the surface (the region may extend beyond reach on either side).
  const int samples = std::max(2, int(std::ceil((terrain.x_max - terrain.x_min) / go.reach_step)) + 1);
  double lo = nlp::infinity, hi = -nlp::infinity;
  for (int i = 0; i < samples; ++i) {
    const double x = terrain.x_min + (terrain.x_max - terrain.x_min) * double(i) / double(samples - 1);
    if (excaplan::detail::dig_reachable(model, swing, x, terrain.surface_height(x))) {
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
  }
  if (!(hi > lo))
    excaplan::detail::raise("dig: the bucket tip cannot reach the surface inside the region [x_min, x_max] = [" +
                  excaplan::detail::format_number(terrain.x_min) + ", " + excaplan::detail::format_number(terrain.x_max) +
                  "] m");
  out.reach_min = lo;
  out.reach_max = hi;

  const Eigen::Vector2d u0 = geo.bucket_heel_in_bucket - Eigen::Vector2d(geo.bucket_length, 0.0);
  const double area_goal = go.fill_factor * cap.volume_max / geo.bucket_width;
  const double theta_end = std::min(cap.theta_full + go.end_theta_margin, M_PI - 0.02);
  const int N = n + 1;

  Eigen::VectorXd x(problem.num_variables()), best;
  Eigen::VectorXd xl(problem.num_variables()), xu(problem.num_variables());
  Eigen::VectorXd g(problem.num_constraints()), gl(problem.num_constraints()), gu(problem.num_constraints());
  problem.bounds(xl, xu, gl, gu);
  double best_score = nlp::infinity;

  std::vector<Eigen::Vector2d> tips(static_cast<size_t>(N));
  std::vector<double> thetas(static_cast<size_t>(N));
  const double kappa = problem.bottom_length() * std::sin(opt.clearance_min + go.clearance_margin);
  // Clearance (to the next tip) and heel (to every line cut so far) of waypoint k at angle th,
  // in tip space: H = T + rotate(θ, u0). Returns the worst shortfall in metres (≤ 0: fine).
  auto shortfall = [&](int k, double th) {
    const Eigen::Vector2d T = tips[size_t(k)];
    const Eigen::Vector2d H = T + rotate(th, u0);
    double worst = -nlp::infinity;
    if (k < n) {
      const Eigen::Vector2d d = tips[size_t(k + 1)] - T;
      worst = std::max(worst, kappa - cross2(Eigen::Vector2d(H - T), d) / std::max(d.norm(), 1e-12));
    }
    for (int j = 1; j <= k; ++j) {
      const Eigen::Vector2d d = tips[size_t(j)] - tips[size_t(j - 1)];
      worst = std::max(worst, go.heel_margin -
                                  cross2(Eigen::Vector2d(H - tips[size_t(j - 1)]), d) / std::max(d.norm(), 1e-12));
    }
    return worst;
  };

  for (double offset : go.entry_offsets) {
    const double x0 = std::max(lo, hi - offset);
    for (double depth : go.depths) {
      for (double dive : go.dive_angles) {
        // Trapezoid in (u = x_0 − x, depth): dive, bottom, rise; aimed at fill_factor · V_max.
        const double h_in = depth / std::tan(dive), h_out = depth / std::tan(go.rise_angle);
        const double bottom = std::max(0.05, (area_goal - 0.5 * depth * (h_in + h_out)) / depth);
        const double length = std::min(h_in + bottom + h_out, x0 - std::max(lo, terrain.x_min));
        if (!(length > 2.0 * opt.min_advance * n)) continue;
        auto depth_at = [&](double u) {
          return depth * std::clamp(std::min(u / h_in, (length - u) / h_out), 0.0, 1.0);
        };
        // Corner u's, then equal arc length along the (u, −depth) polyline.
        const double ua = std::min(h_in, length), ub = std::max(ua, length - h_out);
        const std::array<double, 4> us{0.0, ua, ub, length};
        std::array<double, 4> arc{0.0, 0.0, 0.0, 0.0};
        for (int i = 1; i < 4; ++i)
          arc[size_t(i)] = arc[size_t(i - 1)] + std::hypot(us[size_t(i)] - us[size_t(i - 1)],
                                                           depth_at(us[size_t(i)]) - depth_at(us[size_t(i - 1)]));
        for (int k = 0; k < N; ++k) {
          const double s = arc[3] * double(k) / double(n);
          int piece = 0;
          while (piece < 2 && s > arc[size_t(piece + 1)]) ++piece;
          const double seg = arc[size_t(piece + 1)] - arc[size_t(piece)];
          const double f = seg > 0.0 ? (s - arc[size_t(piece)]) / seg : 0.0;
          const double u = us[size_t(piece)] + f * (us[size_t(piece + 1)] - us[size_t(piece)]);
          const double xk = x0 - u;
          const double surface = terrain.surface_height(xk);
          double zk = surface - depth_at(u);
          zk = std::min(surface, std::max(zk, terrain.target_height(xk) + go.target_margin));
          if (k == 0 || k == n) zk = surface;
          tips[size_t(k)] = Eigen::Vector2d(xk, zk);
        }
        for (double theta0 : go.entry_angles) {
          ++out.candidates;
          // θ_k: the largest angle in [θ_{k−1}, ramp_k] that keeps clearance and heel (and is
          // reachable); the ramp ends at θ_end, which fills the bucket.
          bool ok = true;
          for (int k = 0; k < N && ok; ++k) {
            const double ramp = theta0 + (theta_end - theta0) * double(k) / double(n);
            const double floor_theta = k == 0 ? 0.0 : thetas[size_t(k - 1)];
            double chosen = std::numeric_limits<double>::quiet_NaN();
            double fallback = std::numeric_limits<double>::quiet_NaN(), fallback_short = nlp::infinity;
            const double top = k == n ? std::max(theta_end, floor_theta) : std::max(ramp, floor_theta);
            for (double th = top; th >= floor_theta - 1e-12; th -= go.theta_step) {
              if (!model.inverse_kinematics(Eigen::Vector3d(tips[size_t(k)](0), tips[size_t(k)](1), th), swing).ok())
                continue;
              const double sf = shortfall(k, th);
              if (sf <= 0.0 || k == n) {
                chosen = th;
                break;
              }
              if (sf < fallback_short) {
                fallback_short = sf;
                fallback = th;
              }
            }
            if (std::isnan(chosen)) chosen = fallback;
            if (std::isnan(chosen)) ok = false;
            thetas[size_t(k)] = chosen;
          }
          if (!ok) continue;
          for (int k = 0; k < N; ++k) {
            const InverseKinematicsResult ik = model.inverse_kinematics(
                Eigen::Vector3d(tips[size_t(k)](0), tips[size_t(k)](1), thetas[size_t(k)]), swing);
            x.segment<3>(3 * k) = ik.q_L.tail<3>();
          }
          x(problem.volume_index()) = 0.0;
          const double v = std::min(problem.swept_volume(x), problem.capacity(x));
          if (!std::isfinite(v)) continue;
          x(problem.volume_index()) = std::max(0.0, 0.99 * v);
          if (!problem.constraints(x, g)) continue;
          const double viol = std::max(nlp::detail::max_violation(g, gl, gu), nlp::detail::max_violation(x, xl, xu));
          double f = 0.0;
          if (!problem.objective(x, f)) continue;
          // Cost (which includes the volume shortfall) plus a violation penalty.
          const double score = f + go.violation_weight * viol;
          if (score < best_score) {
            best_score = score;
            best = x;
            out.violation = viol;
            out.objective = f;
          }
        }
      }
    }
  }
  if (best.size() == 0) {
    // No trapezoid could be mapped to the strokes: a straight shallow pass at the far reach.
    for (int k = 0; k < N; ++k) {
      const double xk = hi - (hi - lo) * double(k) / double(n);
      const InverseKinematicsResult ik = model.inverse_kinematics(
          Eigen::Vector3d(xk, terrain.surface_height(xk), 1.6 + 1.2 * double(k) / double(n)), swing);
      const Eigen::Vector3d mid = 0.5 * (model.limits().cylinder_length_min + model.limits().cylinder_length_max);
      x.segment<3>(3 * k) = ik.ok() ? Eigen::Vector3d(ik.q_L.tail<3>()) : mid;
    }
    x(problem.volume_index()) = 0.0;
    best = x;
    out.violation = nlp::max_violation(problem, best).max();
    problem.objective(best, out.objective);
  }
  out.x = best;
  return out;
}

}  // namespace excaplan::global
