#pragma once
/// @file layer_depth.hxx
/// @brief Definitions of layer_depth.hpp.
#include "excaplan/sim/layer_depth.hpp"

#include "excaplan/model/kinematics.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

namespace excaplan {

EXCAPLAN_INLINE void LayerDepthOptions::check() const {
  if (!(force_fraction > 0.0 && force_fraction <= 1.0))
    detail::raise("LayerDepthOptions: force_fraction must lie in (0, 1]");
  if (!(std::isfinite(min_depth) && min_depth > 0.0)) detail::raise("LayerDepthOptions: min_depth must be positive");
  if (!(std::isfinite(spacing) && spacing > 0.0)) detail::raise("LayerDepthOptions: spacing must be positive");
  if (!(rake >= 0.0 && rake < M_PI / 2)) detail::raise("LayerDepthOptions: rake must lie in [0, pi/2) rad");
  if (bisections < 1 || bisections > 60) detail::raise("LayerDepthOptions: bisections must lie in [1, 60]");
}

EXCAPLAN_INLINE double static_force_usage(const Model& model, const SoilModel& soil, const Eigen::Vector4d& q_theta,
                                          double depth, double payload_volume) {
  const Eigen::Vector4d q_L = model.cylinder_lengths(q_theta);
  const Eigen::Vector4d zero = Eigen::Vector4d::Zero();
  const Eigen::Vector4d u_gravity =
      model.cylinder_dynamics().inverse_dynamics(q_L, zero, zero, model.payload_mass(payload_volume));
  const double rho = soil.clamp_rake(soil.rake_angle(q_theta));
  const FeeResult fee = soil.resistance(depth, rho, soil.surcharge(payload_volume));
  const Eigen::Vector2d force = fee.resistance * soil.force_direction(rho);
  // What the soil does to the joints, J_xz^T F, the cylinders must hold: u = u_g - J_L^T tau.
  const Eigen::Vector4d tau = tip_jacobian(model.geometry(), q_theta).topRows<2>().transpose() * force;
  const Eigen::Vector4d u = u_gravity - model.linkage().evaluate_lengths(q_L).dtheta_dL().cwiseProduct(tau);
  const Limits& limits = model.limits();
  double usage = 0.0;
  for (int j = 1; j < 4; ++j)
    usage = std::max(usage, u(j) >= 0.0 ? u(j) / limits.force_max(j) : u(j) / limits.force_min(j));
  return usage;
}

EXCAPLAN_INLINE double dig_force_usage(const Model& model, const SoilModel& soil, const HeightProfile& ground,
                                       const std::vector<Eigen::Vector3d>& L, const std::vector<Eigen::Vector3d>& tip) {
  if (L.empty() || L.size() != tip.size()) return 0.0;
  const double v_max = model.parameters().bucket_capacity.volume_max, width = model.geometry().bucket_width;
  HeightProfile cut = ground;
  double payload = 0.0, worst = 0.0;
  for (std::size_t k = 0; k < L.size(); ++k) {
    if (k > 0) {
      Eigen::Matrix2d segment;
      segment << tip[k - 1](0), tip[k](0), tip[k - 1](1), tip[k](1);  // columns: the two points
      payload = std::min(v_max, payload + width * cut.cut(segment));
    }
    const double depth = ground.height(tip[k](0)) - tip[k](1);
    if (!(depth > 0.0)) continue;
    Eigen::Vector4d q = model.joint_angles(Eigen::Vector4d(0.0, L[k](0), L[k](1), L[k](2)));
    q(0) = 0.0;  // the swing does not load the pitch cylinders at rest
    worst = std::max(worst, static_force_usage(model, soil, q, depth, payload));
  }
  return worst;
}

EXCAPLAN_INLINE HeightProfile force_limited_layer_depth(const Model& model, const SoilModel& soil,
                                                        const HeightProfile& ground, double x_min, double x_max,
                                                        double max_depth, const LayerDepthOptions& o) {
  o.check();
  if (!(std::isfinite(x_min) && std::isfinite(x_max) && x_max > x_min))
    detail::raise("force_limited_layer_depth: x_max must exceed x_min");
  if (!(std::isfinite(max_depth) && max_depth > 0.0))
    detail::raise("force_limited_layer_depth: max_depth must be positive");
  const double v_max = model.parameters().bucket_capacity.volume_max;
  // The bottom line is fixed in the bucket: its inclination is ± the tip pose's angle plus a
  // constant (the sign is the convention of the angle), found from two poses.
  const Eigen::Vector4d q_a(0.0, -0.5, 1.5, -0.5), q_b(0.0, -0.5, 1.5, -0.4);
  const double slope = (soil.rake_angle(q_b) - soil.rake_angle(q_a)) / (model.tip_pose(q_b)(2) - model.tip_pose(q_a)(2));
  const double s = slope >= 0.0 ? 1.0 : -1.0;
  const double theta = s * (o.rake - soil.rake_angle(q_a)) + model.tip_pose(q_a)(2);
  const double top = std::max(max_depth, o.min_depth);
  const double unreached = std::numeric_limits<double>::infinity();
  const auto usage_at = [&](double x, double depth) {
    const InverseKinematicsResult ik = model.inverse_kinematics(Eigen::Vector3d(x, ground.height(x) - depth, theta), 0.0);
    return ik.ok() ? static_force_usage(model, soil, ik.q_theta, depth, v_max) : unreached;
  };
  const Eigen::Index cells = std::max<Eigen::Index>(1, Eigen::Index(std::ceil((x_max - x_min) / o.spacing - 1e-9)));
  const double h = (x_max - x_min) / double(cells);
  Eigen::VectorXd depth(cells + 1);
  for (Eigen::Index i = 0; i <= cells; ++i) {
    const double x = x_min + h * double(i);
    const double deepest = usage_at(x, top);
    if (deepest == unreached || deepest <= o.force_fraction) {
      depth(i) = top;  // out of the pose search's reach the reach limits decide instead
      continue;
    }
    double lo = o.min_depth, hi = top;
    if (usage_at(x, lo) > o.force_fraction) {  // an unreached pose counts as overloaded
      depth(i) = o.min_depth;
      continue;
    }
    for (int k = 0; k < o.bisections; ++k) {
      const double mid = 0.5 * (lo + hi);
      (usage_at(x, mid) <= o.force_fraction ? lo : hi) = mid;
    }
    depth(i) = lo;
  }
  return HeightProfile(x_min, h, depth);
}

}  // namespace excaplan
