// feedback_linearizing_pid.hpp, compiled once for excaplan::compiled.
#include "excaplan/control/feedback_linearizing_pid.hxx"
