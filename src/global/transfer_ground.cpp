// Compiled definitions of excaplan/global/transfer_ground.hpp (the excaplan::compiled library).
#include "excaplan/global/transfer_ground.hxx"
