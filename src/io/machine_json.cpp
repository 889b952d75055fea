// machine_json.hpp, compiled once for excaplan::compiled.
#include "excaplan/io/machine_json.hxx"
