// Compiled definitions of excaplan/global/global_planner.hpp (the excaplan::compiled library).
#include "excaplan/global/global_planner.hxx"
