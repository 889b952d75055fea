// plant_options.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/plant_options.hxx"
