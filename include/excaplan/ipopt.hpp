#pragma once
/// @file ipopt.hpp
/// @brief The Ipopt back end of the NLPs (component excaplan::ipopt): including it
///        makes nlp::Backend::ipopt available to nlp::solve() and the global planner.

#include "excaplan/ipopt/ipopt_solver.hpp"
#include "excaplan/nlp/solve.hpp"
