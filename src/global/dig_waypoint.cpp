// Compiled definitions of excaplan/global/dig_waypoint.hpp (the excaplan::compiled library).
#include "excaplan/global/dig_waypoint.hxx"
