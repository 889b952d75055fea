// terrain.hpp, compiled once for excaplan::compiled.
#include "excaplan/env/terrain.hxx"
