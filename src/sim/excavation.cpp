// excavation.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/excavation.hxx"
