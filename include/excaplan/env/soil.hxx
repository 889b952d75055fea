#pragma once
/// @file soil.hxx
/// @brief Definitions of soil.hpp (included by it in header-only mode; compiled by
///        src/env/soil.cpp into excaplan::compiled otherwise).
#include "excaplan/env/soil.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace excaplan {

EXCAPLAN_INLINE void validate(const Soil& s) {
  const auto require = [](bool ok, const char* key, const char* what) {
    if (!ok) detail::raise(std::string("plant parameter '") + key + "' " + what);
  };
  const auto angle = [](double a) { return std::isfinite(a) && a >= 0.0 && a < 1.5; };
  require(std::isfinite(s.density) && s.density > 0.0, "soil.density", "must be finite and positive");
  require(std::isfinite(s.cohesion) && s.cohesion >= 0.0, "soil.cohesion", "must be finite and non-negative");
  require(angle(s.friction_angle), "soil.friction_angle", "must lie in [0, 1.5) rad");
  require(angle(s.tool_friction_angle), "soil.tool_friction_angle", "must lie in [0, 1.5) rad");
  require(std::isfinite(s.adhesion) && s.adhesion >= 0.0, "soil.adhesion", "must be finite and non-negative");
}

EXCAPLAN_INLINE SoilModel::SoilModel() : SoilModel(Soil{}, hx300l_class()) {}

EXCAPLAN_INLINE SoilModel::SoilModel(const Soil& soil, const MachineParameters& m, const Options& options)
    : soil_(soil), geometry_(m.geometry), gravity_(m.gravity), options_(options) {
  const Soil& s = soil_;
  const bool ok = std::isfinite(s.density) && s.density > 0.0 && std::isfinite(s.cohesion) &&
                  s.cohesion >= 0.0 && std::isfinite(s.adhesion) && s.adhesion >= 0.0 &&
                  std::isfinite(s.friction_angle) && s.friction_angle >= 0.0 &&
                  std::isfinite(s.tool_friction_angle) && s.tool_friction_angle >= 0.0;
  if (!ok) detail::raise("SoilModel: soil density must be positive, cohesion, adhesion and angles "
                         "finite and non-negative");
  if (!(std::isfinite(gravity_) && gravity_ > 0.0)) detail::raise("SoilModel: gravity must be positive");
  if (!(geometry_.bucket_width > 0.0 && geometry_.bucket_length > 0.0))
    detail::raise("SoilModel: bucket width and length must be positive");
  const Options& o = options_;
  if (!(std::isfinite(o.loading_speed) && o.loading_speed > 0.0))
    detail::raise("SoilModel: loading_speed must be finite and positive");
  if (!(std::isfinite(o.max_depth) && o.max_depth > 0.0)) detail::raise("SoilModel: max_depth must be positive");
  if (!(o.beta_min > 0.0 && o.wedge_margin > 0.0 && o.rake_min > 0.0))
    detail::raise("SoilModel: rake_min, beta_min and wedge_margin must be positive");
  if (o.scan_points < 3 || o.refine_iterations < 0)
    detail::raise("SoilModel: scan_points must be >= 3 and refine_iterations >= 0");
  rake_max_ = M_PI - s.tool_friction_angle - s.friction_angle - 0.2;
  rake_max_ = std::min(rake_max_, M_PI - o.rake_min);
  if (!(rake_max_ > o.rake_min + 1e-3) ||
      !(beta_max(rake_max_) > o.beta_min + 1e-3))
    detail::raise("SoilModel: friction_angle + tool_friction_angle leave no admissible rake angle");
}

EXCAPLAN_INLINE FeeFactors SoilModel::factors(double rho, double beta) const noexcept {
  const double phi = soil_.friction_angle, delta = soil_.tool_friction_angle;
  const double s_bp = std::sin(beta + phi);
  const double D = std::sin(rho + delta + beta + phi) / s_bp;
  const double cot_rho = std::cos(rho) / std::sin(rho), cot_beta = std::cos(beta) / std::sin(beta);
  const double cot_bp = std::cos(beta + phi) / s_bp;
  FeeFactors f;
  f.N_gamma = (cot_rho + cot_beta) / (2.0 * D);
  f.N_c = (1.0 + cot_beta * cot_bp) / D;
  f.N_q = (cot_rho + cot_beta) / D;
  f.N_a = (1.0 - cot_rho * cot_bp) / D;
  return f;
}

EXCAPLAN_INLINE double SoilModel::resistance_at(double beta, double depth, double rho, double surcharge) const noexcept {
  const FeeFactors f = factors(rho, beta);
  const double gamma = soil_.density * gravity_;
  return geometry_.bucket_width * depth *
         (gamma * depth * f.N_gamma + soil_.cohesion * f.N_c + surcharge * f.N_q + soil_.adhesion * f.N_a);
}

EXCAPLAN_INLINE FeeResult SoilModel::resistance(double depth, double rho, double surcharge) const noexcept {
  FeeResult r;
  if (!std::isfinite(depth) || !std::isfinite(surcharge) || !(depth > 0.0)) return r;
  const double d = std::min(depth, options_.max_depth);
  const double q = std::max(surcharge, 0.0);
  const double rk = clamp_rake(rho);
  const double lo = beta_lower(), hi = beta_max(rk);
  auto P = [&](double b) { return resistance_at(b, d, rk, q); };
  const int n = options_.scan_points;
  int best = 0;
  double best_value = P(lo);
  for (int i = 1; i < n; ++i) {
    const double v = P(lo + (hi - lo) * double(i) / double(n - 1));
    if (v < best_value) {
      best_value = v;
      best = i;
    }
  }
  double best_beta = lo + (hi - lo) * double(best) / double(n - 1);
  // Golden section on the bracket of the best sample (P is unimodal in beta there).
  double a = lo + (hi - lo) * double(std::max(best - 1, 0)) / double(n - 1);
  double c = lo + (hi - lo) * double(std::min(best + 1, n - 1)) / double(n - 1);
  constexpr double kInvPhi = 0.6180339887498949;
  double x1 = c - kInvPhi * (c - a), x2 = a + kInvPhi * (c - a);
  double f1 = P(x1), f2 = P(x2);
  for (int it = 0; it < options_.refine_iterations; ++it) {
    if (f1 < f2) {
      c = x2;
      x2 = x1;
      f2 = f1;
      x1 = c - kInvPhi * (c - a);
      f1 = P(x1);
    } else {
      a = x1;
      x1 = x2;
      f1 = f2;
      x2 = a + kInvPhi * (c - a);
      f2 = P(x2);
    }
  }
  if (f1 < best_value) {
    best_value = f1;
    best_beta = x1;
  }
  if (f2 < best_value) {
    best_value = f2;
    best_beta = x2;
  }
  r.beta = best_beta;
  r.factors = factors(rk, best_beta);
  r.resistance = std::isfinite(best_value) ? std::max(best_value, 0.0) : 0.0;
  return r;
}

}  // namespace excaplan
