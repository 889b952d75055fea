// mpc_problem.hpp, compiled once for excaplan::compiled.
#include "excaplan/local/mpc_problem.hxx"
