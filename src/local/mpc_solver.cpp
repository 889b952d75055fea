// AlDdp<FlMpcProblem>, the local planner's solver, instantiated once for excaplan::compiled.
#include "excaplan/local/mpc_problem.hpp"

template class excaplan::solver::AlDdp<excaplan::local::FlMpcProblem>;
