// feasibility_filter.hpp, compiled once for excaplan::compiled.
#include "excaplan/local/feasibility_filter.hxx"
