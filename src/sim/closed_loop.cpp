// closed_loop.hpp, compiled once for excaplan::compiled.
#include "excaplan/sim/closed_loop.hxx"
