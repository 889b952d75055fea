#!/usr/bin/env bash
# Installs what is missing, builds the examples and runs the demo: the global plan and the
# closed-loop excavation of the paper's two scenarios, with figures, into ./out/.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O2 -DNDEBUG" -DEXCAPLAN_BUILD_TESTS=OFF -DEXCAPLAN_BUILD_BENCHMARKS=OFF
cmake --build build -j"$(nproc)"

# A failed step stops the demo. A closed loop that ran but exceeded a limit, or an excavation
# that stalled before its goal (exit 1, status limits_exceeded or stalled in its summary, with
# the reason), is reported and the demo goes on.
run_sim() {  # run_sim OUT_DIR ARGS...
  local out=$1 rc=0
  shift
  ./build/examples/excaplan_sim --out "$out" "$@" || rc=$?
  if [ "$rc" -ne 0 ]; then
    local status
    status=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["status"])' "$out/summary.json" 2>/dev/null || echo none)
    if [ "$status" != "limits_exceeded" ] && [ "$status" != "stalled" ]; then
      echo "demo: excaplan_sim failed (exit $rc, status $status)" >&2
      exit "$rc"
    fi
    echo "   WARNING: $status: $(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["message"])' "$out/summary.json")"
  fi
}

echo "== the default machine at the scenarios' start pose =="
./build/examples/excaplan_inspect --q-theta 1.2,-0.761,2.096,-0.134 | head -12
for scenario in shallow deep; do
  echo "== ${scenario}: global plan =="
  ./build/examples/excaplan_plan --scenario "examples/scenarios/${scenario}.json" --backend ipopt --out "out/${scenario}/plan"
  echo "== ${scenario}: closed loop, one pass over the whole region (the paper's single dig) =="
  run_sim "out/${scenario}/sim" --scenario "examples/scenarios/${scenario}.json" --passes 1 --whole-region
  /usr/bin/python3 examples/plot_sim.py "out/${scenario}/sim"
  echo "   summary: out/${scenario}/sim/summary.json, figures: out/${scenario}/sim/*.png"
done
echo "== deep: pass after pass to the achievable goal =="
run_sim out/deep/passes --scenario examples/scenarios/deep.json --passes auto --log-every 50
/usr/bin/python3 examples/plot_sim.py out/deep/passes
echo "   summary: out/deep/passes/summary.json, terrain after each pass: out/deep/passes/terrain.png and terrain.gif"
