// pump_limit.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/pump_limit.hxx"
