// height_field.hpp, compiled once for excaplan::compiled.
#include "excaplan/env/height_field.hxx"
