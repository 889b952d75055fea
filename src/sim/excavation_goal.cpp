// excavation_goal.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/excavation_goal.hxx"
