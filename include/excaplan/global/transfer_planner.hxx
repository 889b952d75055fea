#pragma once
/// @file transfer_planner.hxx
/// @brief Definitions of transfer_planner.hpp (included by it in header-only mode; compiled by
///        src/global/transfer_planner.cpp into excaplan::compiled otherwise).

#include "excaplan/global/transfer_planner.hpp"

#include "excaplan/global/transfer_problem.hpp"

#include <algorithm>

namespace excaplan::global {

EXCAPLAN_INLINE TransferPlan plan_transfer(const Model& model, const TransferTask& task, nlp::Backend backend,
                                          const TransferOptions& options) {
  TransferProblem problem(model, task, options);
  TransferPlan plan;
  const nlp::Result r = nlp::solve(problem, backend, options.solver);
  plan.status = r.status;
  plan.message = r.message;
  plan.solve_time = r.solve_time;
  plan.iterations = r.iterations;
  plan.constraint_violation = r.max_violation();
  nlp::VectorXd x = r.x.size() == TransferProblem::kVariables ? r.x : problem.initial_guess_vector();
  x(TransferProblem::kT) = std::clamp(x(TransferProblem::kT), problem.duration_min(), problem.duration_max());
  if (!x.allFinite()) x = problem.initial_guess_vector();
  plan.curve = problem.curve(x);
  plan.duration = x(TransferProblem::kT);
  problem.objective(x, plan.objective);
  problem.force_report(plan.curve, plan.force_cost, plan.max_force_ratio);
  problem.flow_and_clearance_report(plan.curve, plan.max_flow_ratio, plan.min_clearance);
  return plan;
}

}  // namespace excaplan::global
