// Compiled definitions of excaplan/global/dig_initial_guess.hpp (the excaplan::compiled library).
#include "excaplan/global/dig_initial_guess.hxx"
