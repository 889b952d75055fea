#pragma once
/// @file model_fixtures.hpp
/// @brief Seeded random configurations over the whole bijective region of the default machine.

#include "excaplan/model/model.hpp"

#include <random>
#include <vector>

namespace excaplan::test {

inline const Model& default_model() {
  static const Model model;
  return model;
}

/// The default machine with every centre of mass off the boom plane (com(1) != 0 on the upper
/// structure, boom, arm, bucket and payload) and three distinct principal inertias on every body
/// (Ixx != Iyy != Izz), so that the lateral-COM swing-pitch coupling and the Ixx/Izz swing terms
/// of the dynamics are exercised. The parameters hold principal moments only (axes aligned with
/// the link frame): there are no products of inertia to set. Geometry, masses and limits are the
/// default machine's, so `random_joint_angles` covers the same region. Passes `validate`.
inline MachineParameters lateral_com_machine() {
  MachineParameters m = hx300l_class();
  m.name = "hx300l_class_lateral_com";
  Inertia& in = m.inertia;
  in.upper.com(1) = 0.35;
  in.upper.inertia_about_com = Eigen::Vector3d(21000.0, 32000.0, 43500.0);
  in.boom.com(1) = 0.12;
  in.boom.inertia_about_com = Eigen::Vector3d(650.0, 7300.0, 7800.0);
  in.arm.com(1) = -0.08;
  in.arm.inertia_about_com = Eigen::Vector3d(150.0, 1050.0, 1150.0);
  in.bucket.com(1) = 0.06;
  in.bucket.inertia_about_com = Eigen::Vector3d(230.0, 310.0, 410.0);
  m.payload.com_in_bucket(1) = -0.1;
  return m;
}

inline const Model& lateral_com_model() {
  static const Model model(lateral_com_machine());  // validates
  return model;
}

/// The machine a model test case runs on: set by ON_BOTH_MACHINES(), the default one otherwise.
/// The lateral-COM machine has lateral centres of mass and three distinct principal inertias
/// per body, so that the lateral terms reach every check that runs on both.
inline const Model* g_machine_under_test = nullptr;
inline const Model& machine() { return g_machine_under_test != nullptr ? *g_machine_under_test : default_model(); }

/// Sections the test case once per machine (Catch re-runs it for each GENERATE value).
#define ON_BOTH_MACHINES()                                                                       \
  const int which_machine = GENERATE(0, 1);                                                      \
  ::excaplan::test::g_machine_under_test =                                                       \
      which_machine == 0 ? &::excaplan::test::default_model() : &::excaplan::test::lateral_com_model(); \
  INFO("machine " << ::excaplan::test::machine().parameters().name)

/// n joint-angle vectors, uniform over the angle ranges that the strokes reach (shrunk by
/// `margin` rad so that finite differences stay inside).
inline std::vector<Eigen::Vector4d> random_joint_angles(int n, unsigned seed, double margin = 1e-3) {
  const Linkage& l = default_model().linkage();
  std::mt19937 rng(seed);
  std::vector<Eigen::Vector4d> out;
  for (int i = 0; i < n; ++i) {
    Eigen::Vector4d q;
    for (int j = 0; j < 4; ++j) {
      const double lo = j == 0 ? -3.0 : l.theta_min()(j) + margin;
      const double hi = j == 0 ? 3.0 : l.theta_max()(j) - margin;
      q(j) = std::uniform_real_distribution<double>(lo, hi)(rng);
    }
    out.push_back(q);
  }
  return out;
}

/// n cylinder-length vectors, uniform over the strokes (shrunk by `margin` m).
inline std::vector<Eigen::Vector4d> random_cylinder_lengths(int n, unsigned seed, double margin = 1e-4) {
  const Limits& lim = default_model().limits();
  std::mt19937 rng(seed);
  std::vector<Eigen::Vector4d> out;
  const Eigen::Vector4d lo = lim.q_L_min(), hi = lim.q_L_max();
  for (int i = 0; i < n; ++i) {
    Eigen::Vector4d q;
    for (int j = 0; j < 4; ++j) q(j) = std::uniform_real_distribution<double>(lo(j) + margin, hi(j) - margin)(rng);
    out.push_back(q);
  }
  return out;
}

/// A random velocity of the given scale per coordinate.
inline Eigen::Vector4d random_velocity(std::mt19937& rng, double scale = 0.5) {
  std::uniform_real_distribution<double> u(-scale, scale);
  return Eigen::Vector4d(u(rng), u(rng), u(rng), u(rng));
}

}  // namespace excaplan::test
