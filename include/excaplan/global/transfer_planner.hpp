#pragma once
/// @file transfer_planner.hpp
/// @brief Plans one transfer (phase 1 or 3 of the global planner, paper section III-B): builds
///        the TransferProblem NLP, solves it and reports the curve with its diagnostics.

#include "excaplan/common.hpp"
#include "excaplan/global/transfer_options.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/global/backends.hpp"

namespace excaplan::global {

/// @brief Solves one transfer (phase 1 or 3) with the chosen back end. Bad inputs throw
///        excaplan::invalid_argument (from TransferProblem); a failing solve never throws and
///        comes back as a status with the last iterate.
TransferPlan plan_transfer(const Model& model, const TransferTask& task, nlp::Backend backend,
                           const TransferOptions& options = {});

}  // namespace excaplan::global

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/global/transfer_planner.hxx"
#endif
