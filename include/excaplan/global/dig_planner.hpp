#pragma once
/// @file dig_planner.hpp
/// @brief Phase-2 (dig) global planning (section III-A): builds the dig NLP, its starting
///        point, solves it with Ipopt or NLopt and reports the waypoints, the tip path, the
///        volume terms and the solver's verdict.

#include "excaplan/common.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/global/dig_problem.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/global/backends.hpp"
#include "excaplan/nlp/status.hpp"

#include <Eigen/Core>

#include <array>
#include <limits>
#include <string>
#include <vector>

namespace excaplan::global {

/// @brief The planned dig. Only status solved/acceptable (nlp::is_success) means the plan is
///        usable; otherwise L and tip hold the back end's last (Ipopt) or best (NLopt) point.
struct DigPlan {
  nlp::Status status = nlp::Status::backend_error;
  std::string message;             ///< why this status (empty when solved)
  std::vector<Eigen::Vector3d> L;    ///< n₂+1 waypoints [L_B, L_A, L_K]
  std::vector<Eigen::Vector3d> tip;  ///< n₂+1 tip poses [x, z, θ] in F_C
  double volume = 0.0;        ///< the epigraph variable V at the solution, m³
  double swept_volume = 0.0;  ///< V_swept of the path, m³
  double capacity = 0.0;      ///< V_cap(θ_n₂), m³
  double objective = std::numeric_limits<double>::quiet_NaN();  ///< eq. (4)
  double solve_time = 0.0;    ///< wall-clock seconds of plan_dig (set-up, guess and solve)
  double guess_time = 0.0;    ///< of which the starting point (set-up and dig_initial_guess), s
  int iterations = 0;         ///< back-end iterations (summed over the solves)
  int solves = 0;             ///< 1, or 2 when the heel screening had to re-solve

  double travel = 0.0;               ///< n₂ Σ ‖ΔL‖²_W, m² (the travel term without w_d)
  double violation = nlp::infinity;  ///< max bound/constraint violation of the returned point
  double initial_violation = nlp::infinity;  ///< the same for the starting point
  /// Largest violation per constraint family (DigConstraint order), bounds excluded.
  std::array<double, kDigConstraintFamilies> family_violation{};
  Eigen::VectorXd x;          ///< raw decision vector [L_0; …; L_n₂; V]
  std::string backend;        ///< "ipopt" or "nlopt"

  bool success() const noexcept { return nlp::is_success(status); }
};

/// @brief Plans the dig (phase 2) at a fixed swing angle.
/// @param swing ψ during the dig (the cabin does not turn, section III-A)
/// @throws excaplan::invalid_argument at set-up: bad options, a malformed polynomial or a
///         target above the surface in the region (Terrain::check), a swing outside its
///         limits, or a region where the tip cannot reach the surface. Numerical outcomes
///         (not converged, infeasible, back end missing) come back as DigPlan::status.
DigPlan plan_dig(const Model& model, const Terrain& terrain, double swing, nlp::Backend backend,
                 const DigOptions& options = {});

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/dig_planner.hxx"
#endif
