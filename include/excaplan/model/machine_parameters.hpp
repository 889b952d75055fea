#pragma once
/// @file machine_parameters.hpp
/// @brief Everything that describes one excavator (docs/design.md, The machine): geometry, rigid
///        bodies, limits, bucket capacity. What only the simulated plant knows, the cylinder
///        friction and the soil, is not here: it is PlantParameters (sim/plant_parameters.hpp).

#include "excaplan/common.hpp"

#include <array>
#include <cmath>
#include <string>

namespace excaplan {

/// Pin positions and link lengths. Planar points are [x, z] in the frame the name gives.
struct Geometry {
  Eigen::Vector2d boom_foot_in_cabin{0.2, 2.1};
  double boom_length = 6.25;
  double arm_length = 3.05;
  double bucket_length = 1.55;
  Eigen::Vector2d boom_cylinder_base_in_cabin{0.75, 1.35};
  Eigen::Vector2d boom_cylinder_rod_in_boom{2.75, 0.8};
  Eigen::Vector2d arm_cylinder_base_in_boom{3.2, 1.4};
  Eigen::Vector2d arm_cylinder_rod_in_arm{-0.9, 0.3};
  Eigen::Vector2d bucket_cylinder_base_in_arm{0.4, 0.4};
  Eigen::Vector2d guide_link_pivot_in_arm{2.55, 0.05};
  double guide_link_length = 0.8;
  double h_link_length = 0.8;
  Eigen::Vector2d h_link_pin_in_bucket{-0.0165, 0.4497};
  Eigen::Vector2d bucket_heel_in_bucket{0.9, 0.55};
  double bucket_width = 1.4;
};

/// A rigid body: mass, centre of mass [x, y, z] in its link frame, principal inertias about the
/// centre of mass with axes aligned with the link frame.
struct RigidBody {
  double mass = 0.0;
  Eigen::Vector3d com = Eigen::Vector3d::Zero();
  Eigen::Vector3d inertia_about_com = Eigen::Vector3d::Zero();
};

struct Inertia {
  RigidBody upper{13000.0, {-0.85, 0.0, 1.55}, {20000.0, 30000.0, 40600.0}};
  RigidBody boom{2400.0, {2.8, 0.0, 0.45}, {500.0, 7500.0, 7500.0}};
  RigidBody arm{1300.0, {1.1, 0.0, 0.15}, {120.0, 1100.0, 1100.0}};
  RigidBody bucket{1050.0, {0.75, 0.0, 0.35}, {200.0, 300.0, 380.0}};
};

/// Soil carried in the bucket: a point mass in the bucket frame.
struct Payload {
  double soil_density = 1800.0;
  Eigen::Vector3d com_in_bucket{0.8, 0.0, 0.4};
};

/// Physical limits (docs/design.md, eq. (10)). Vectors of four are [swing, boom, arm, bucket]; of
/// three [boom, arm, bucket].
struct Limits {
  Eigen::Vector3d cylinder_length_min{2.02, 2.5, 1.7};
  Eigen::Vector3d cylinder_length_max{3.5, 4.2, 2.85};
  double swing_angle_min = -3.1416;
  double swing_angle_max = 3.1416;
  Eigen::Vector4d force_min{-100000.0, -518000.0, -364000.0, -259000.0};
  Eigen::Vector4d force_max{100000.0, 1056000.0, 690000.0, 528000.0};
  Eigen::Vector4d velocity_min{-1.05, -0.35, -0.4, -0.5};
  Eigen::Vector4d velocity_max{1.05, 0.28, 0.4, 0.45};
  double power_max = 170000.0;
  Eigen::Vector2d pump_flow_max{0.004333, 0.004333};
  /// Row i: pump i's area (m^2, swing: m^3/rad) per extending coordinate.
  Eigen::Matrix<double, 2, 4> pump_area_extend =
      (Eigen::Matrix<double, 2, 4>() << 0.0, 0.015394, 0.0, 0.015394,  //
       0.004138, 0.015394, 0.020106, 0.0)
          .finished();
  /// Row i: pump i's area per retracting coordinate.
  Eigen::Matrix<double, 2, 4> pump_area_retract =
      (Eigen::Matrix<double, 2, 4>() << 0.0, 0.0075398, 0.0, 0.0075398,  //
       0.004138, 0.0075398, 0.0106029, 0.0)
          .finished();

  /// Lower/upper bound of q_L = [psi, L_B, L_A, L_K].
  Eigen::Vector4d q_L_min() const {
    return {swing_angle_min, cylinder_length_min(0), cylinder_length_min(1), cylinder_length_min(2)};
  }
  Eigen::Vector4d q_L_max() const {
    return {swing_angle_max, cylinder_length_max(0), cylinder_length_max(1), cylinder_length_max(2)};
  }
};

/// Bucket capacity curve V_cap(theta) (Fig. 4).
struct BucketCapacity {
  double volume_max = 1.27;
  double theta_empty = 1.6;
  double theta_full = 2.9;
};

/// One excavator. The default-constructed value is the `hx300l_class` machine of
/// `data/hx300l_class.json` (docs/design.md, The machine), number for number; that file's
/// "friction" and "soil" sections are the plant's and are read into PlantParameters.
struct MachineParameters {
  std::string name = "hx300l_class";
  std::string description =
      "30-t class hydraulic excavator (Hyundai HX300L class). Boom and arm lengths and bucket "
      "capacity follow the HX300-series data sheet; pin positions, masses and inertias are "
      "engineering estimates consistent with a 30-t machine. SI units, angles in radians. Planar "
      "points are [x, z] in the named frame; see docs/design.md, Frames and signs.";
  double gravity = 9.81;
  Geometry geometry;
  Inertia inertia;
  Payload payload;
  Limits limits;
  BucketCapacity bucket_capacity;
};

/// The default machine (docs/design.md, The machine).
inline MachineParameters hx300l_class() { return MachineParameters{}; }

namespace detail {

inline void require_finite(double v, const std::string& key) {
  if (!std::isfinite(v)) raise("machine parameter '" + key + "' is not finite");
}
template <typename Derived>
inline void require_finite(const Eigen::MatrixBase<Derived>& v, const std::string& key) {
  if (!all_finite(v)) raise("machine parameter '" + key + "' has a non-finite entry");
}
inline void require_positive(double v, const std::string& key) {
  require_finite(v, key);
  if (!(v > 0.0)) raise("machine parameter '" + key + "' must be positive");
}

inline void validate_body(const RigidBody& b, const std::string& key) {
  require_positive(b.mass, key + ".mass");
  require_finite(b.com, key + ".com");
  require_finite(b.inertia_about_com, key + ".inertia_about_com");
  const Eigen::Vector3d& I = b.inertia_about_com;
  for (int i = 0; i < 3; ++i) require_positive(I(i), key + ".inertia_about_com");
  // Principal moments of a real body obey the triangle inequality.
  const double slack = 1e-9 * I.sum();
  if (I(0) + I(1) < I(2) - slack || I(1) + I(2) < I(0) - slack || I(0) + I(2) < I(1) - slack)
    raise("machine parameter '" + key + ".inertia_about_com' violates the triangle inequality");
}

}  // namespace detail

/// Checks every number of a machine: finite, masses and inertias positive, min < max.
/// @throws excaplan::invalid_argument naming the first offending key.
inline void validate(const MachineParameters& m) {
  using namespace detail;
  require_positive(m.gravity, "gravity");
  const Geometry& g = m.geometry;
  require_finite(g.boom_foot_in_cabin, "geometry.boom_foot_in_cabin");
  require_positive(g.boom_length, "geometry.boom_length");
  require_positive(g.arm_length, "geometry.arm_length");
  require_positive(g.bucket_length, "geometry.bucket_length");
  require_finite(g.boom_cylinder_base_in_cabin, "geometry.boom_cylinder_base_in_cabin");
  require_finite(g.boom_cylinder_rod_in_boom, "geometry.boom_cylinder_rod_in_boom");
  require_finite(g.arm_cylinder_base_in_boom, "geometry.arm_cylinder_base_in_boom");
  require_finite(g.arm_cylinder_rod_in_arm, "geometry.arm_cylinder_rod_in_arm");
  require_finite(g.bucket_cylinder_base_in_arm, "geometry.bucket_cylinder_base_in_arm");
  require_finite(g.guide_link_pivot_in_arm, "geometry.guide_link_pivot_in_arm");
  require_positive(g.guide_link_length, "geometry.guide_link_length");
  require_positive(g.h_link_length, "geometry.h_link_length");
  require_finite(g.h_link_pin_in_bucket, "geometry.h_link_pin_in_bucket");
  require_finite(g.bucket_heel_in_bucket, "geometry.bucket_heel_in_bucket");
  require_positive(g.bucket_width, "geometry.bucket_width");

  validate_body(m.inertia.upper, "inertia.upper");
  validate_body(m.inertia.boom, "inertia.boom");
  validate_body(m.inertia.arm, "inertia.arm");
  validate_body(m.inertia.bucket, "inertia.bucket");

  require_positive(m.payload.soil_density, "payload.soil_density");
  require_finite(m.payload.com_in_bucket, "payload.com_in_bucket");

  const Limits& l = m.limits;
  require_finite(l.cylinder_length_min, "limits.cylinder_length_min");
  require_finite(l.cylinder_length_max, "limits.cylinder_length_max");
  for (int i = 0; i < 3; ++i) {
    require_positive(l.cylinder_length_min(i), "limits.cylinder_length_min");
    if (!(l.cylinder_length_min(i) < l.cylinder_length_max(i)))
      raise("machine parameter 'limits.cylinder_length_min' must be below 'limits.cylinder_length_max'");
  }
  require_finite(l.swing_angle_min, "limits.swing_angle_min");
  require_finite(l.swing_angle_max, "limits.swing_angle_max");
  if (!(l.swing_angle_min < l.swing_angle_max))
    raise("machine parameter 'limits.swing_angle_min' must be below 'limits.swing_angle_max'");
  require_finite(l.force_min, "limits.force_min");
  require_finite(l.force_max, "limits.force_max");
  require_finite(l.velocity_min, "limits.velocity_min");
  require_finite(l.velocity_max, "limits.velocity_max");
  for (int i = 0; i < 4; ++i) {
    if (!(l.force_min(i) < 0.0 && l.force_max(i) > 0.0))
      raise("machine parameter 'limits.force_min'/'limits.force_max' must bracket zero");
    if (!(l.velocity_min(i) < 0.0 && l.velocity_max(i) > 0.0))
      raise("machine parameter 'limits.velocity_min'/'limits.velocity_max' must bracket zero");
  }
  require_positive(l.power_max, "limits.power_max");
  for (int i = 0; i < 2; ++i) require_positive(l.pump_flow_max(i), "limits.pump_flow_max");
  require_finite(l.pump_area_extend, "limits.pump_area_extend");
  require_finite(l.pump_area_retract, "limits.pump_area_retract");
  if ((l.pump_area_extend.array() < 0.0).any())
    raise("machine parameter 'limits.pump_area_extend' must not be negative");
  if ((l.pump_area_retract.array() < 0.0).any())
    raise("machine parameter 'limits.pump_area_retract' must not be negative");

  const BucketCapacity& c = m.bucket_capacity;
  require_positive(c.volume_max, "bucket_capacity.volume_max");
  require_finite(c.theta_empty, "bucket_capacity.theta_empty");
  require_finite(c.theta_full, "bucket_capacity.theta_full");
  if (!(c.theta_empty < c.theta_full))
    raise("machine parameter 'bucket_capacity.theta_empty' must be below 'bucket_capacity.theta_full'");
}

}  // namespace excaplan
