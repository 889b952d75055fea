#pragma once
/// @file dig_initial_guess.hpp
/// @brief Starting point of the phase-2 (dig) NLP: a trapezoidal cut (dive, bottom, rise)
///        under the surface with a bucket angle that ramps up within the clearance limit,
///        mapped to cylinder lengths by Model::inverse_kinematics. A few shapes are tried and
///        the best (feasible first, then cheapest) is kept.

#include "excaplan/common.hpp"
#include "excaplan/global/dig_problem.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/nlp/problem.hpp"

#include <Eigen/Core>

#include <array>
#include <cmath>

namespace excaplan::global {

/// @brief Settings of the starting-point search (defaults suit any machine of the HX300 class).
struct DigGuessOptions {
  double fill_factor = 1.1;               ///< aim the trapezoid at fill_factor · V_max
  std::array<double, 2> dive_angles{45.0 * M_PI / 180, 65.0 * M_PI / 180};  ///< descents tried, rad
  double rise_angle = 50.0 * M_PI / 180;  ///< ascent at the end, rad (θ_full needs > ~31°)
  double target_margin = 0.02;            ///< stay this far above the target, m
  double clearance_margin = 5.0 * M_PI / 180;  ///< keep α this far above α_min, rad
  double end_theta_margin = 0.0;          ///< θ_n₂ = θ_full + this (capped below π), rad
  double heel_margin = 0.01;              ///< keep the heel this far above the cut lines, m
  double theta_step = 0.02;               ///< search step of θ_k below its ramp, rad
  double violation_weight = 100.0;        ///< score = objective + this · violation
  std::array<double, 5> depths{0.3, 0.5, 0.8, 1.1, 1.5};       ///< cut depths tried, m
  std::array<double, 4> entry_offsets{0.0, 0.3, 0.6, 1.0};     ///< x_0 = far reach − this, m
  std::array<double, 2> entry_angles{1.1, 1.4};                ///< θ_0 ramps tried, rad
  double reach_step = 0.1;                ///< x sampling of the surface reach, m
};

/// @brief The chosen starting point.
struct DigGuess {
  Eigen::VectorXd x;                      ///< [L_0; …; L_n₂; V]
  double violation = nlp::infinity;       ///< max bound/constraint violation of x
  double objective = nlp::infinity;       ///< DigProblem::objective() at x
  double reach_min = 0.0, reach_max = 0.0;  ///< x-interval where the tip reaches the surface
  int candidates = 0;                     ///< shapes tried
};

}  // namespace excaplan::global

namespace excaplan::detail {

/// @brief True if the tip can be placed at [x, z] with some bucket angle (coarse θ scan).
bool dig_reachable(const Model& model, double swing, double x, double z);

}  // namespace excaplan::detail

namespace excaplan::global {

/// @brief Builds a starting point for `problem` (which it also uses to score candidates).
/// @throws excaplan::invalid_argument if the tip cannot reach the surface anywhere in
///         [x_min, x_max] (a region beyond reach).
DigGuess dig_initial_guess(DigProblem& problem, const DigGuessOptions& go = {});

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/dig_initial_guess.hxx"
#endif
