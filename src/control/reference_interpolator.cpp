// reference_interpolator.hpp, compiled once for excaplan::compiled.
#include "excaplan/control/reference_interpolator.hxx"
