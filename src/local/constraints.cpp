// constraints.hpp, compiled once for excaplan::compiled.
#include "excaplan/local/constraints.hxx"
