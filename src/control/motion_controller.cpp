// motion_controller.hpp, compiled once for excaplan::compiled.
#include "excaplan/control/motion_controller.hxx"
