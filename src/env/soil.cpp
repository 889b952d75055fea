// soil.hpp, compiled once for excaplan::compiled.
#include "excaplan/env/soil.hxx"
