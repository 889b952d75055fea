// scenario_generator.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/scenario_generator.hxx"
