// momentum_observer.hpp, compiled once for excaplan::compiled.
#include "excaplan/estimation/momentum_observer.hxx"
