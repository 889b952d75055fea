// terrain_curve.hpp, compiled once for excaplan::compiled.
#include "excaplan/env/terrain_curve.hxx"
