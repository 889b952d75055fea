// cylinder_friction.hpp, compiled once for excaplan::compiled.
#include "excaplan/env/cylinder_friction.hxx"
