#pragma once
/// @file backends.hpp
/// @brief The NLP back ends the global planner solves with. In the header-only mode a
///        translation unit built with a component (EXCAPLAN_HAS_IPOPT, EXCAPLAN_HAS_NLOPT)
///        registers that back end here, so that including a planner is enough; in the compiled
///        mode excaplan::compiled registers the back ends it was built with. Here, above nlp/
///        and the back ends, rather than in nlp/solve.hpp, which they include.

#include "excaplan/nlp/solve.hpp"

#if EXCAPLAN_HEADER_ONLY
#if defined(EXCAPLAN_HAS_IPOPT)
#include "excaplan/ipopt/ipopt_solver.hpp"
#endif
#if defined(EXCAPLAN_HAS_NLOPT)
#include "excaplan/nlopt/nlopt_solver.hpp"
#endif
#endif
