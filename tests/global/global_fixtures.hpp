#pragma once
// Fixtures the global-planner tests share.
#include "excaplan/env/terrain.hpp"

namespace excaplan::test {

/// Flat ground at z = 0 over the paper's dig region [4.5, 9.5] m, the target `depth` below it.
inline Terrain flat(double depth) { return Terrain(Polynomial{0.0}, Polynomial{depth}, 4.5, 9.5); }

}  // namespace excaplan::test
