// cylinder_dynamics.hpp, compiled once for excaplan::compiled.
#include "excaplan/model/cylinder_dynamics.hxx"
