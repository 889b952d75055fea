// The back-end registry, compiled once for excaplan::compiled, with the back ends the library
// was built with: their registrations live here, in the object that defines nlp::solve, so a
// program that calls solve() always links them.
#include "excaplan/nlp/solve.hxx"

#if defined(EXCAPLAN_HAS_IPOPT)
#include "excaplan/ipopt/ipopt_solver.hpp"
#endif
#if defined(EXCAPLAN_HAS_NLOPT)
#include "excaplan/nlopt/nlopt_solver.hpp"
#endif
