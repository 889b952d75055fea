#pragma once
/// @file soil.hpp
/// @brief The soil's resistance to the bucket, a disturbance of the plant simulator only:
///        `Soil`, the soil data (plant truth: PlantParameters, sim/plant_parameters.hpp), and
///        `SoilModel`, the Fundamental Earthmoving Equation (FEE; McKyes 1985, as used for
///        excavators by Luengo, Singh & Cannon 1998) at the bucket tip, and its joint-space
///        image. The equation, how it is applied to a bucket, and why: docs/plant.md, The soil
///        force.

#include "excaplan/common.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/polynomial.hpp"
#include "excaplan/model/kinematics.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <ostream>

namespace excaplan {

/// @brief Soil data of the FEE: plant truth (PlantParameters, sim/plant_parameters.hpp; the
///        "soil" section of a machine file, which a scenario file may override). The defaults
///        are the `hx300l_class` machine file's (data/hx300l_class.json).
struct Soil {
  double density = 1800.0;             ///< rho_soil, kg/m³ (gamma = rho_soil g)
  double cohesion = 15000.0;           ///< c, Pa
  double friction_angle = 0.5236;      ///< phi, rad
  double tool_friction_angle = 0.3491; ///< delta, rad
  double adhesion = 5000.0;            ///< c_a, Pa
  /// The surcharge q is the weight of the soil in the bucket over its chord × width; else 0.
  bool surcharge_from_bucket_fill = true;
};

/// @brief Checks a soil: every number finite, the density positive, cohesion and adhesion
///        non-negative, both friction angles in [0, 1.5) rad.
/// @throws excaplan::invalid_argument naming the first offending key ("soil.density", …).
void validate(const Soil& s);

/// @brief Settings of SoilModel.
struct SoilModelOptions {
  /// v_m: the loading speed at which the FEE force is fully mobilised, m/s (docs/plant.md).
  double loading_speed = 0.02;
  double max_depth = 3.0;        ///< depth clamp, m
  double rake_min = 0.1745;      ///< lower clamp of rho, rad (10°)
  double beta_min = 0.02;        ///< smallest failure angle searched, rad
  double wedge_margin = 0.02;    ///< keeps rho + delta + beta + phi ≤ π − wedge_margin, rad
  int scan_points = 24;          ///< samples of the coarse beta scan (≥ 3)
  int refine_iterations = 32;    ///< golden-section iterations after the scan
};

/// @brief Outcome of a soil evaluation.
enum class SoilStatus {
  ok,            ///< the tip is below the surface and the force was computed
  above_surface, ///< d ≤ 0: no contact, zero force
  not_finite,    ///< an input was NaN or infinite: zero force
};

inline const char* to_string(SoilStatus s) {
  switch (s) {
    case SoilStatus::ok: return "ok";
    case SoilStatus::above_surface: return "above_surface";
    case SoilStatus::not_finite: return "not_finite";
  }
  return "unknown";
}
inline std::ostream& operator<<(std::ostream& os, SoilStatus s) { return os << to_string(s); }

/// @brief The McKyes factors and the cutting resistance at one failure angle.
struct FeeFactors {
  double N_gamma = 0.0, N_c = 0.0, N_q = 0.0, N_a = 0.0;
};

/// @brief The minimum of P over beta.
struct FeeResult {
  double resistance = 0.0;  ///< P, N (≥ 0)
  double beta = 0.0;        ///< minimising failure angle, rad
  FeeFactors factors;       ///< at beta
};

/// @brief Soil force at the tip for one state (for logging).
struct SoilForce {
  SoilStatus status = SoilStatus::above_surface;
  Eigen::Vector2d force = Eigen::Vector2d::Zero();  ///< [F_x, F_z] on the bucket at the tip, F_C, N
  /// e = (sin(rho + delta), −cos(rho + delta)): the unit direction of the force (docs/plant.md)
  Eigen::Vector2d direction = Eigen::Vector2d::Zero();
  double loading_speed = 0.0;  ///< s = −e·v, m/s
  double mobilisation = 0.0;   ///< m(s) in [0, 1]; |force| = P m(s)
  Eigen::Vector4d joint = Eigen::Vector4d::Zero();  ///< Delta_soil = J_E,xz^T F, joint space
  double depth = 0.0;       ///< z_surf(E_x) − E_z (unclamped; ≤ 0 above the surface), m
  double rake = 0.0;        ///< rho used (clamped), rad
  double beta = 0.0;        ///< failure angle, rad
  double resistance = 0.0;  ///< P, N
  double surcharge = 0.0;   ///< q, N/m²
  bool in_contact() const noexcept { return status == SoilStatus::ok; }
};

/// @brief The FEE soil model (docs/design.md, Plant; double only: plant side).
class SoilModel {
 public:
  using Options = SoilModelOptions;

  /// @brief The default soil (Soil{}) on the default machine's bucket.
  SoilModel();

  /// @brief A soil acting on the bucket of a machine (its geometry and gravity).
  /// @throws excaplan::invalid_argument for bad soil data or options.
  SoilModel(const Soil& soil, const MachineParameters& machine, const Options& options = Options{});

  /// @brief The McKyes factors at rake rho and failure angle beta (no clamping; the caller keeps
  ///        the wedge closed).
  FeeFactors factors(double rho, double beta) const noexcept;

  /// @brief P(beta) = w (gamma d² N_gamma + c d N_c + q d N_q + c_a d N_a), N, at a given beta
  ///        (no clamping: for tests and plots).
  double resistance_at(double beta, double depth, double rho, double surcharge) const noexcept;

  /// @brief The admissible failure-angle interval [beta_min, beta_max(rho)] searched by
  ///        resistance().
  double beta_lower() const noexcept { return options_.beta_min; }
  double beta_max(double rho) const noexcept {
    return std::min(0.5 * M_PI, M_PI - rho - soil_.tool_friction_angle - soil_.friction_angle - options_.wedge_margin);
  }

  /// @brief The rake clamp [rake_min, rake_max].
  double clamp_rake(double rho) const noexcept {
    if (std::isnan(rho)) return options_.rake_min;
    return std::clamp(rho, options_.rake_min, rake_max_);
  }

  /// @brief min over beta of P for a depth (clamped to [0, max_depth]), rake (clamped) and
  ///        surcharge (≥ 0): coarse scan plus golden section. Zero for d ≤ 0 or non-finite input.
  FeeResult resistance(double depth, double rho, double surcharge) const noexcept;

  /// @brief Surcharge q = rho_soil g V / (bucket_length w) from the soil in the bucket, N/m²
  ///        (0 unless `surcharge_from_bucket_fill`; negative or NaN volumes count as 0).
  double surcharge(double payload_volume) const noexcept {
    if (!soil_.surcharge_from_bucket_fill || !(payload_volume > 0.0)) return 0.0;
    return soil_.density * gravity_ * payload_volume / (geometry_.bucket_length * geometry_.bucket_width);
  }

  /// @brief e(rho) = (sin(rho + delta), −cos(rho + delta)), the unit direction of the soil force
  ///        on the bucket at (clamped) rake rho.
  Eigen::Vector2d force_direction(double rho) const noexcept {
    const double a = rho + soil_.tool_friction_angle;
    return Eigen::Vector2d(std::sin(a), -std::cos(a));
  }

  /// @brief The mobilisation m(s): 0 for s ≤ 0, smoothstep 3x² − 2x³ of x = s/v_m, 1 for s ≥ v_m.
  double mobilisation(double s) const noexcept {
    const double x = s / options_.loading_speed;
    if (!(x > 0.0)) return 0.0;
    if (x >= 1.0) return 1.0;
    return x * x * (3.0 - 2.0 * x);
  }

  /// @brief The largest slope dm/ds over the loading speeds [s_lo, s_hi], 1/(m/s) (0 outside
  ///        (0, v_m); at most 1.5/v_m): the plant's stiffness estimate.
  double max_mobilisation_slope(double s_lo, double s_hi) const noexcept {
    const double vm = options_.loading_speed;
    const double lo = std::max(s_lo / vm, 0.0), hi = std::min(s_hi / vm, 1.0);
    if (!(lo < hi)) return 0.0;
    const double x = std::clamp(0.5, lo, hi);  // the slope 6x(1 − x)/v_m peaks at x = 1/2
    return 6.0 * x * (1.0 - x) / vm;
  }

  /// @brief Unclamped rake angle rho = atan2(H_z − T_z, H_x − T_x) of a configuration.
  template <typename D>
  double rake_angle(const Eigen::MatrixBase<D>& q_theta) const noexcept {
    const ChainPose<double> p = chain_pose(geometry_, q_theta.template cast<double>().eval());
    const Eigen::Vector2d b = p.heel - p.tip;
    return std::atan2(b(1), b(0));
  }

  /// @brief The soil force on the bucket and its joint-space image at (q_theta, qdot_theta)
  ///        under the surface `surface` (a HeightProfile or Polynomial: anything with
  ///        `height(x)` or `value(x)`), with `payload_volume` m³ of soil in the bucket for the
  ///        surcharge. Zero force with status `above_surface` or `not_finite` otherwise.
  template <typename Surface, typename D1, typename D2>
  SoilForce evaluate(const Eigen::MatrixBase<D1>& q_theta, const Eigen::MatrixBase<D2>& qdot_theta,
                     const Surface& surface, double payload_volume = 0.0) const noexcept {
    SoilForce out;
    const Eigen::Vector4d q = q_theta.template cast<double>();
    const Eigen::Vector4d qd = qdot_theta.template cast<double>();
    if (!detail::all_finite(q) || !detail::all_finite(qd) || std::isnan(payload_volume)) {
      out.status = SoilStatus::not_finite;
      return out;
    }
    const ChainPose<double> pose = chain_pose(geometry_, q);
    const double z_surf = surface_height(surface, pose.tip(0));
    if (!std::isfinite(z_surf)) {
      out.status = SoilStatus::not_finite;
      return out;
    }
    out.depth = z_surf - pose.tip(1);
    if (!(out.depth > 0.0)) {
      out.status = SoilStatus::above_surface;
      return out;
    }
    const Eigen::Vector2d bottom = pose.heel - pose.tip;
    out.rake = clamp_rake(std::atan2(bottom(1), bottom(0)));
    out.surcharge = surcharge(payload_volume);
    const FeeResult fee = resistance(out.depth, out.rake, out.surcharge);
    out.beta = fee.beta;
    out.resistance = fee.resistance;
    const Matrix34<double> J = tip_jacobian(geometry_, q);
    const Eigen::Vector2d v = J.topRows<2>() * qd;
    out.direction = force_direction(out.rake);
    out.loading_speed = -out.direction.dot(v);
    out.mobilisation = mobilisation(out.loading_speed);
    out.force = (fee.resistance * out.mobilisation) * out.direction;
    out.joint = J.topRows<2>().transpose() * out.force;
    out.status = SoilStatus::ok;
    return out;
  }

  const Soil& soil() const noexcept { return soil_; }
  const Options& options() const noexcept { return options_; }
  double rake_max() const noexcept { return rake_max_; }

 private:
  static double surface_height(const HeightProfile& s, double x) noexcept { return s.height(x); }
  static double surface_height(const Polynomial& s, double x) noexcept { return s.value(x); }

  Soil soil_;
  Geometry geometry_;
  double gravity_ = 9.81;
  Options options_;
  double rake_max_ = 1.5;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/env/soil.hxx"
#endif
