#pragma once
/// @file nlopt.hpp
/// @brief The NLopt (SLSQP) back end of the NLPs (component excaplan::nlopt): including it
///        makes nlp::Backend::nlopt available to nlp::solve() and the global planner.

#include "excaplan/nlopt/nlopt_solver.hpp"
#include "excaplan/nlp/solve.hpp"
