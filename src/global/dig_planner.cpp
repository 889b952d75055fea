// Compiled definitions of excaplan/global/dig_planner.hpp (the excaplan::compiled library).
#include "excaplan/global/dig_planner.hxx"
