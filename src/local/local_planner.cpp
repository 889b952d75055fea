// local_planner.hpp, compiled once for excaplan::compiled.
#include "excaplan/local/local_planner.hxx"
