#!/usr/bin/env bash
# Installs what is missing, builds everything in ./build and runs the whole test suite with ctest.
# Extra arguments go to the CMake configure step.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
# The library, examples and benchmarks at -O2; the tests' own code at -O0, a quarter less compile
# time, linked so that they run the library's optimised code (docs/build-time.md).
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O2 -DNDEBUG" \
  -DEXCAPLAN_TEST_COMPILE_OPTIONS=-O0 -DEXCAPLAN_TEST_COMPILE_AREAS=all "$@"
cmake --build build -j"$(nproc)"
ctest --test-dir build --output-on-failure -j"$(nproc)"
