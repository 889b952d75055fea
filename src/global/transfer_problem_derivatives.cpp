// Compiled definitions of excaplan/global/transfer_problem.hpp (the excaplan::compiled library).
#include "excaplan/global/transfer_problem_derivatives.hxx"
