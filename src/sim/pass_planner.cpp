// pass_planner.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/pass_planner.hxx"
