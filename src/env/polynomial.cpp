// polynomial.hpp, compiled once for excaplan::compiled.
#include "excaplan/env/polynomial.hxx"
