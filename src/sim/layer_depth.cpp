// layer_depth.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/layer_depth.hxx"
