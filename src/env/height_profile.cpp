// height_profile.hpp, compiled once for excaplan::compiled.
#include "excaplan/env/height_profile.hxx"
