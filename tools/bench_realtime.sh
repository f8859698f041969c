#!/bin/sh
# Benchmark: real time across processes on udp_multicast, the exhaust valve at 1 kHz opening
# every 100 ms for the whole run (the LEG 10 Hz sequence, repeated by the sequencer).
#   tools/bench_realtime.sh [SECONDS] [SCENARIO]   (default 60 exhaust-1khz; 600 for the memory
#                                                   check; exhaust-3khz for the drive's rate)
# First the transport alone (tools/bench_transport.py: two processes echoing one frame at the
# loops' rate and priority), the floor the loops' latency is printed against as a ratio.
# Runs controller (--spin unless LVVA_SPIN=), sequencer (--repeat) and plant as three processes
# inside a private namespace (tools/netns-run.sh) and prints the plant's report: command
# latency, missed deadlines, late/lost frames, stalls, faults and resets, openings against
# cycles, start and end RSS, the load average, and what tools/stall_probe.py (an idle task per
# CPU, under SCHED_FIFO above the nodes, so only the machine can delay it) saw meanwhile. LVVA_RT=N runs the three under
# SCHED_FIFO (--rt-priority; needs root or CAP_SYS_NICE): the controller at N+10 (it answers,
# the plant spins for the answer), the plant at N, the sequencer at N-10. LVVA_HOG=N runs N
# CPU-bound processes beside them for the whole run. The last line is JSON.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
seconds=${1:-60}
scenario=${2:-exhaust-1khz}
spin=${LVVA_SPIN---spin}  # the controller polls without sleeping; LVVA_SPIN= to let it sleep
python=${LVVA_PYTHON:-$(command -v python3)}
case "$python" in /*) ;; *) python=$(command -v "$python") ;; esac
"$python" -c "import lvvactl" 2>/dev/null || {
    echo "$0: $python cannot import lvvactl; set LVVA_PYTHON to the venv's python" >&2; exit 2; }
rt_c=""; rt_p=""; rt_s=""; probe=""
if [ -n "${LVVA_RT:-}" ]; then
    rt_c="--rt-priority $((LVVA_RT + 10))"; rt_p="--rt-priority $LVVA_RT"
    rt_s="--rt-priority $((LVVA_RT - 10))"; probe="--fifo $((LVVA_RT + 20))"  # above them all
fi
work=$(mktemp -d)
# the transport alone first (tools/bench_transport.py), at the loops' rate and priority: the
# floor their command latency is printed against
rate=$("$python" -c "from lvvactl.hil import assemble; from lvvactl.hil.scenario import load_scenario; print(round(1 / assemble.setups_for(load_scenario('$scenario'))[0].ctrl_consts.dt))")
floor_s=$("$python" -c "print(min(10.0, float('$seconds')))")
rt_t=""; [ -n "${LVVA_RT:-}" ] && rt_t="--rt-priority $LVVA_RT"
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
hogs=${LVVA_HOG:-0}
cat > "$work/run.sh" <<SH
B=udp_multicast:239.74.163.2
S=$scenario
"$python" "$here/bench_transport.py" --seconds $floor_s --rate $rate $rt_t > transport.out 2>transport.err || { cat transport.err >&2; exit 1; }
tail -1 transport.out > transport.json
hog_pids=""; i=0
while [ \$i -lt $hogs ]; do "$python" -c "while True: pass" & hog_pids="\$hog_pids \$!"; i=\$((i+1)); done
probe_pids=""  # started first; counting from the run's start (SIGUSR1): start-ups are no stall
for cpu in \$("$python" -c "import os; print(*sorted(os.sched_getaffinity(0)))"); do
    "$python" "$here/stall_probe.py" --cpu \$cpu $probe > stall\$cpu.json & probe_pids="\$probe_pids \$!"
done
"$python" -m lvvactl.cli controller --bus \$B --realtime --scenario \$S $spin $rt_c --json > ctrl.json 2>ctrl.err &
"$python" -m lvvactl.cli sequence --bus \$B --realtime --scenario \$S --repeat $rt_s --json > seq.json 2>seq.err &
"$python" -m lvvactl.cli plant --bus \$B --realtime --scenario \$S --duration $seconds $rt_p --json > plant.json 2>plant.err &
plant_pid=\$!
while ! grep -q running plant.err 2>/dev/null && kill -0 \$plant_pid 2>/dev/null; do sleep 0.05; done
kill -USR1 \$probe_pids
wait \$plant_pid
[ -n "\$hog_pids" ] && kill \$hog_pids
kill \$probe_pids
wait
SH
cd "$work"
"$here/netns-run.sh" sh run.sh || { tail -3 ./*.err >&2; exit 1; }
load_after=$(cut -d' ' -f1-3 /proc/loadavg)
"$python" - "$load_before" "$load_after" "$scenario" "$hogs" "${LVVA_RT:-}" <<'PY'
import json, sys
p = json.load(open("plant.json")); c = json.load(open("ctrl.json")); s = json.load(open("seq.json"))
import glob
probes = [json.load(open(f)) for f in sorted(glob.glob("stall*.json"))]
m = {"max_s": max(q["max_s"] for q in probes), "p999_s": max(q["p999_s"] for q in probes),
     "over_2ms": sum(q["over_2ms"] for q in probes), "over_5ms": sum(q["over_5ms"] for q in probes)}
rt = p["realtime"]; lat = rt["command_latency"]
hz = round(rt["ticks"] / p["simulated_s"]) if p["simulated_s"] else 0
# the misses an idle probe met too (the machine's), per kind (lvvactl.hil.stalls)
from lvvactl.hil import assemble
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.stalls import OwnTime, attribute
stalls = sorted(x for q in probes for x in q.get("stalls", []))
cc = assemble.setups_for(load_scenario(sys.argv[3]))[0].ctrl_consts
node = next(iter(c["faults_latched"]))
# both witnesses: the loops' own time (their CPU and voluntary switches), and the probes
why = attribute(rt, c["faults_latched_at_s"][node], c["faults_latched"][node], stalls, cc.dt,
                cc.fb_timeout_ticks * cc.dt, OwnTime.of_reports(p, c, cc.dt))
ca, pw = c["own_time"]["answers"], rt["own_time"]
openings = sum(p["openings"].values())
cycles = round(p["simulated_s"] / 0.1)
print(f"{sys.argv[3]}: {p['simulated_s']:.0f} s at {hz} Hz, {rt['ticks']} ticks; "
      f"{'SCHED_FIFO ' + sys.argv[5] if sys.argv[5] else 'default scheduler'}, "
      f"{sys.argv[4]} CPU hog(s); load average {sys.argv[1]} before, {sys.argv[2]} after")
print(f"command latency: median {lat['median_s']*1e6:.0f} us, p99 {lat['p99_s']*1e6:.0f} us, "
      f"max {lat['max_s']*1e6:.0f} us (goal p99 <= 300 us)")
t = json.load(open("transport.json"))  # the same namespace, rate and priority, just before
floor = {"median": t["rtt_median_s"], "p99": t["rtt_p99_s"]}
ratio = {k: lat[f"{k}_s"] / v for k, v in floor.items()}
print(f"transport alone (tools/bench_transport.py, {t['seconds']:g} s before the run): round "
      f"trip median {floor['median']*1e6:.0f} us, p99 {floor['p99']*1e6:.0f} us; the loops' "
      f"latency over it: median {ratio['median']:.2f}x, p99 {ratio['p99']:.2f}x (goal p99 <= 1.5x)")
print(f"missed deadlines {rt['missed_deadlines']} ({rt['missed_pct']:.3f} %, goal <= 0.5 %), "
      f"late commands {rt['late_commands']} ({rt['late_pct']:.3f} %), stalls {rt['stalls']} "
      f"({rt['stalls_s']*1e3:.1f} ms in all)")
print("the loops' own doing (own CPU over budget, a sleep, an answer not sent): "
      + ", ".join(f"{k} {v['own']}" for k, v in why.items() if isinstance(v, dict))
      + f"; own CPU per answer p99 {ca['cpu_p99_s']*1e6:.0f} us, max {ca['cpu_max_s']*1e6:.0f}"
      f" us; per stretch of plant work p99 {pw['cpu_p99_s']*1e6:.0f} us, max "
      f"{pw['cpu_max_s']*1e6:.0f} us; unanswered {c['own_time']['unanswered']}")
print("off the CPU and an idle probe above the nodes held at the same moment (the machine's): "
      + ", ".join(f"{k} {v['all'] - v['unexplained']} of {v['all']}"
                  for k, v in why.items() if isinstance(v, dict))
      + f"; the rest: missed {100 * why['missed']['unexplained'] / why['ticks']:.3f} %, "
      f"late {100 * why['late']['unexplained'] / why['ticks']:.3f} %, "
      f"{why['faults']['unexplained']} fault(s) (blind, a late command would have been "
      f"excused in {100 * why['chance']:.1f} %, a fault in {100 * why['fault_chance']:.1f} % "
      "of the run)")
print(f"frames lost: plant {p['counters']['lost']}, controller {c['counters']['lost']} (goal 0)")
print(f"openings {openings} of {cycles} cycles; triggers sent {s['sent']}; faults seen "
      f"{s['faults_seen']} {[f['causes'] for f in s['faults'][:5]]}, resets {s['resets_sent']}, "
      f"recoveries {s['recoveries']}; controller now {c['modes']} {c['fault_names']}")
print(f"plant RSS {p['rss_start_MB']:.1f} MB at start, {p['rss_end_MB']:.1f} MB at end")
who = "an idle FIFO task per CPU above the nodes" if sys.argv[5] else \
    "an idle task per CPU, default scheduler"
print(f"the machine ({who}): worst wake-up {m['max_s']*1e3:.1f} ms, "
      f"p99.9 {m['p999_s']*1e6:.0f} us, {m['over_2ms']} over 2 ms, {m['over_5ms']} over 5 ms")
print(json.dumps({"scenario": sys.argv[3], "seconds": p["simulated_s"], "rate_hz": hz,
                  "rt_priority": sys.argv[5] or None, "cpu_hogs": int(sys.argv[4]),
                  "load_before": sys.argv[1], "load_after": sys.argv[2],
                  "latency_median_s": lat["median_s"], "latency_p99_s": lat["p99_s"],
                  "latency_max_s": lat["max_s"], "missed_pct": rt["missed_pct"],
                  "transport_rtt_median_s": floor["median"], "transport_rtt_p99_s": floor["p99"],
                  "latency_over_transport_median": ratio["median"],
                  "latency_over_transport_p99": ratio["p99"],
                  "late_commands": rt["late_commands"], "late_pct": rt["late_pct"],
                  "stalls": rt["stalls"], "stalls_s": rt["stalls_s"],
                  "lost_plant": p["counters"]["lost"], "lost_controller": c["counters"]["lost"],
                  "openings": openings, "cycles": cycles, "faults_seen": s["faults_seen"],
                  "faults": s["faults"][:20], "resets_sent": s["resets_sent"],
                  "recoveries": s["recoveries"], "controller_faults": c["faults"],
                  "rss_start_MB": p["rss_start_MB"], "rss_end_MB": p["rss_end_MB"],
                  "machine_stall_max_s": m["max_s"], "machine_p999_s": m["p999_s"],
                  "machine_over_2ms": m["over_2ms"], "machine_over_5ms": m["over_5ms"],
                  "unexplained_missed_pct": 100 * why["missed"]["unexplained"] / why["ticks"],
                  "unexplained_late_pct": 100 * why["late"]["unexplained"] / why["ticks"],
                  "unexplained_faults": why["faults"]["unexplained"],
                  "own_late": why["late"]["own"], "own_missed": why["missed"]["own"],
                  "own_faults": why["faults"]["own"], "answer_cpu_max_s": ca["cpu_max_s"],
                  "plant_work_cpu_max_s": pw["cpu_max_s"],
                  "unanswered": c["own_time"]["unanswered"],
                  "excused_blind_share": why["chance"],
                  "fault_excused_blind_share": why["fault_chance"]}))
PY
