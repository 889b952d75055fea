// Compiled definitions of excaplan/global/transfer_planner.hpp (the excaplan::compiled library).
#include "excaplan/global/transfer_planner.hxx"
