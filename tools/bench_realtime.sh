#!/bin/sh
# Benchmark: real time across processes on udp_multicast, one valve at 1 kHz.
#   tools/bench_realtime.sh [SECONDS]        (default 60; 600 for the memory-flat check)
# Runs controller (with --spin), sequencer and plant as three processes inside a private namespace
# (tools/netns-run.sh) and prints the plant's report: command latency (median, p99, max),
# missed deadlines, late/lost/stale frames, start and end RSS. The last line is JSON.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
seconds=${1:-60}
spin=${LVVA_SPIN---spin}  # the controller polls without sleeping; LVVA_SPIN= to let it sleep
python=${LVVA_PYTHON:-python3}
work=$(mktemp -d)
cat > "$work/run.sh" <<SH
B=udp_multicast:239.74.163.2
S=exhaust-1khz
$python -m lvvactl.cli controller --bus \$B --realtime --scenario \$S $spin --json > ctrl.json 2>/dev/null &
$python -m lvvactl.cli sequence --bus \$B --realtime --scenario \$S --json > seq.json 2>/dev/null &
$python -m lvvactl.cli plant --bus \$B --realtime --scenario \$S --duration $seconds --json > plant.json
wait
SH
cd "$work"
"$here/netns-run.sh" sh run.sh
$python - <<PY
import json
p = json.load(open("plant.json")); c = json.load(open("ctrl.json"))
rt = p["realtime"]; lat = rt["command_latency"]
print(f"{p['simulated_s']:.0f} s at 1 kHz, {rt['ticks']} ticks")
print(f"command latency: median {lat['median_s']*1e6:.0f} us, p99 {lat['p99_s']*1e6:.0f} us, "
      f"max {lat['max_s']*1e6:.0f} us (goal p99 <= 300 us)")
print(f"missed deadlines {rt['missed_deadlines']} ({rt['missed_pct']:.3f} %, goal <= 0.5 %), "
      f"late commands {rt['late_commands']}, stalls {rt['stalls']}")
print(f"frames lost: plant {p['counters']['lost']}, controller {c['counters']['lost']} (goal 0)")
print(f"plant RSS {p['rss_start_MB']:.1f} MB at start, {p['rss_end_MB']:.1f} MB at end")
print(json.dumps({"seconds": p["simulated_s"], "latency_median_s": lat["median_s"],
                  "latency_p99_s": lat["p99_s"], "latency_max_s": lat["max_s"],
                  "missed_pct": rt["missed_pct"], "late_commands": rt["late_commands"],
                  "lost_plant": p["counters"]["lost"], "lost_controller": c["counters"]["lost"],
                  "rss_start_MB": p["rss_start_MB"], "rss_end_MB": p["rss_end_MB"],
                  "controller_faults": c["faults"]}))
PY
