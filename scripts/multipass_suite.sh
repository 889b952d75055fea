#!/usr/bin/env bash
# Digs the five shipped scenarios pass after pass (excaplan_sim --passes auto), two at a time, one
# per core, and prints one line per scenario: status, passes against the issue's 1.25 ⌈V/V_max⌉,
# |z - goal| mean and max, passes beyond a limit, plan times, and a second line with the plan
# time's split (dig NLP, transfers) and iterations. The deep job's far wall makes single
# runs noisy: compare variants on all five, and run twice.
#
#   [BUILD_DIR=build] scripts/multipass_suite.sh OUT_DIR [excaplan_sim arguments, e.g. --deterministic]
#
# The bound on the passes takes V_max = 1.27 m³, the bucket of the shipped machine file.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: [BUILD_DIR=build] scripts/multipass_suite.sh OUT_DIR [excaplan_sim arguments]}
shift
sim="${BUILD_DIR:-build}/examples/excaplan_sim"
[ -x "$sim" ] || { echo "multipass_suite: $sim not found (build first)" >&2; exit 2; }
mkdir -p "$out"
scenarios="deep shallow curved_floor sloped_ground trench_sampled"
i=0
for s in $scenarios; do
  taskset -c $((i % 2)) "$sim" --scenario "examples/scenarios/$s.json" --out "$out/$s" --passes auto \
    --log-every 50 "$@" > "$out/$s.log" 2>&1 &
  i=$((i + 1))
  if (( i % 2 == 0 )); then wait || true; fi
done
wait || true
for s in $scenarios; do
  /usr/bin/python3 - "$out/$s" <<'PY'
import json, math, sys
d = sys.argv[1]
name = d.rstrip('/').split('/')[-1]
try:
    s = json.load(open(d + '/summary.json'))
except (OSError, ValueError):
    print(f'{name:15s} no summary.json (see {d}.log)')
    sys.exit()
passes = s['per_pass']
times = sorted(p['plan_time_s'] for p in passes) or [float('nan')]
beyond = sum(1 for p in passes
             if max(p['max_violation'].values()) > 1e-3 or max(p['max_applied_violation'].values()) > 1e-3)
g = s['final_gap_to_goal_m']
limit = 1.25 * math.ceil(s['volume_m3'] / 1.27 - 1e-9)
print(f"{name:15s} {s['status']:15s} passes {len(passes):2d} (<= {limit:4.1f})  |z - goal| mean {g['mean_abs']:.3f}"
      f" max {g['max_abs']:.3f} m (above {g['max_above']:.3f}, below {g['max_below']:.3f})  beyond a limit {beyond}"
      f"  plan median {times[len(times) // 2]:.2f} max {times[-1]:.2f} first {passes[0]['plan_time_s'] if passes else float('nan'):.2f} s")
if passes and 'dig_time_s' in passes[0]:
    def median(key):
        v = sorted(p[key] for p in passes)
        return v[len(v) // 2]
    print(f"{'':15s} per pass, median: dig {median('dig_time_s'):.2f} s ({median('dig_iterations')} iterations,"
          f" max {max(p['dig_iterations'] for p in passes)}), transfers {median('transfer_time_s'):.2f} s"
          f" ({median('transfer_iterations')} iterations); re-plans {sum(p['replans'] for p in passes)}"
          f" (volume check {sum(1 for p in passes if p.get('replan_cause') == 'volume')},"
          f" failed plan {sum(1 for p in passes if p.get('replan_cause') == 'failed')},"
          f" force {sum(1 for p in passes if p.get('replan_cause') == 'force')} passes)")
PY
done
