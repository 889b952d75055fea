// Compiled definitions of excaplan/global/dig_problem.hpp (the excaplan::compiled library).
#include "excaplan/global/dig_problem.hxx"
