// plant.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/plant.hxx"
