// scenario_json.hpp, compiled once for excaplan::compiled.
#include "excaplan/io/scenario_json.hxx"
