#!/usr/bin/env python3
"""Benchmark: a CANopen master drives the valve in cyclic synchronous position, in real time.

Issue 21's figure: CSP (CiA 402 mode 8) at 1 kHz on udp_multicast for a minute, the valve
opening every 100 ms the whole run, and the SYNC-to-TPDO latency the master sees. Three
processes, as a user runs them: `lvvactl controller` (the drive's firmware, a CANopen device,
started switch-on disabled) and `lvvactl plant` (the valve), both real time under SCHED_FIFO,
and this master (python `canopen` for SDO, NMT, PDO mapping and EMCY; examples/canopen_csp.py's
mapping: RPDO1 controlword + target, synchronous; TPDO4 position + following error every
SYNC). Each millisecond it sends one set-point and a SYNC; a minimum-jerk opening (--lift in
--rise-ms, held --hold-ms, closed the same way) every --cycle-ms.

First the transport alone (tools/bench_transport.py: two processes echoing one frame at the
same rate and priority), so the latency is printed beside the floor of the same run.

    tools/netns-run.sh python tools/bench_csp.py --seconds 60

Prints SYNC-to-TPDO4 latency (median, p99, max; the master's own clock: from its SYNC's send
to its TPDO4's arrival in its receive thread), the master's own lateness (SYNC gaps), the
drive's faults (EMCY), the drive guard's trips, the openings the plant saw against those sent,
lift and seating speed over all openings (the plant's trace), and the load; the last line is
JSON. Exit 1 when the run could not be made (a process failed), 0 otherwise, whatever the
figures: they are the result.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
import canopen_csp  # noqa: E402  (the example's mapping and profile, not copied)

EDS = ROOT / "src" / "lvvactl" / "protocol" / "acj055.eds"
SCENARIO = "exhaust-1khz"  # one exhaust valve at 1 kHz: drive 2, controller node 0x12
NODE = 0x12


def _lvvactl(args: list[str], work: Path, name: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *args, "--json"], cwd=work,
                            stdout=open(work / f"{name}.json", "w"),
                            stderr=open(work / f"{name}.err", "w"))


def _wait_for(path: Path, text: str, proc: subprocess.Popen, seconds: float) -> None:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if path.exists() and text in path.read_text():
            return
        if proc.poll() is not None:
            raise SystemExit(f"bench_csp: {path.stem} exited {proc.returncode}: "
                             f"{path.read_text()[-2000:]}")
        time.sleep(0.05)
    raise SystemExit(f"bench_csp: no '{text}' from {path.stem} in {seconds:.0f} s")


def floor(bus: str, seconds: float, priority: int | None) -> dict | None:
    """tools/bench_transport.py in this namespace: the round trip of one frame, alone."""
    prio = ["--rt-priority", str(priority)] if priority else []
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "bench_transport.py"),
                          "--bus", bus, "--seconds", str(seconds), *prio],
                         capture_output=True, text=True, timeout=120 + seconds)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if out.returncode == 0 and lines else None


def master(channel: str, seconds: float, lift: int, rise_s: float, hold_s: float,
           cycle_s: float, priority: int | None) -> dict:
    """Map, enable mode 8, and send one set-point and SYNC a period for `seconds`."""
    import can
    import canopen

    bus = can.Bus(interface="udp_multicast", channel=channel)
    net = canopen.Network(bus)
    net.connect()
    try:
        node, rpdo, tpdo = canopen_csp.map_for_csp(net, NODE, str(EDS), 1)
        node.nmt.state = "OPERATIONAL"
        time.sleep(0.1)
        if node.sdo[0x6041].raw & canopen_csp.SW_FAULT:
            canopen_csp.sdo_state(node, [0x80])
        sw = canopen_csp.sdo_state(node, [0x06, 0x07, 0x0F])
        if sw & 0x6F != 0x27:
            raise SystemExit(f"bench_csp: the drive is not operation enabled (0x{sw:04x})")
        node.sdo[0x6060].raw = 8
        rpdo["Controlword"].raw = 0x0F
        period = 1e-3
        one = canopen_csp.profile(lift, rise_s, hold_s, period)
        per_cycle = round(cycle_s / period)
        one = (one + [0] * per_cycle)[:per_cycle]  # an opening a cycle, seated between
        n = round(seconds / period)
        cycles = n // per_cycle
        if priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        sent = np.zeros(n)
        first = len(tpdo.times)
        faulted: list[float] = []  # an EMCY with a fault code: reset at the next cycle
        node.emcy.add_callback(lambda e: faulted.append(time.perf_counter()) if e.code else None)
        resets = sdo_timeouts = 0
        next_at = time.perf_counter()
        for k in range(cycles * per_cycle):
            if k % per_cycle == 0 and len(faulted) > resets:
                # the way back, as a master takes it: fault reset, enable, mode 8 again (the
                # drive hands the valve back once its fault's close has landed: retried)
                for _ in range(50):
                    try:
                        sw = canopen_csp.sdo_state(node, [0x80, 0x06, 0x07, 0x0F])
                        if sw & 0x6F == 0x27:
                            node.sdo[0x6060].raw = 8
                            break
                    except canopen.SdoCommunicationError:
                        sdo_timeouts += 1  # counted, and tried again (a master does)
                    time.sleep(0.01)
                resets = len(faulted)
                next_at = time.perf_counter()  # the SYNCs missed meanwhile are not caught up
            rpdo["Target position"].raw = one[k % per_cycle]
            rpdo.transmit()
            net.sync.transmit()
            sent[k] = time.perf_counter()
            next_at += period
            # sleep, not spin: a spinning master takes the CPU the drive's and the plant's
            # loops need on a small machine (examples/canopen_csp.py)
            time.sleep(max(0.0, next_at - time.perf_counter()))
        if priority:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        time.sleep(0.2)
        got = np.array(tpdo.times[first:])
        sent = sent[:cycles * per_cycle]
        # each TPDO4 answers the last SYNC sent before it came
        idx = np.searchsorted(sent, got, side="right") - 1
        ok = idx >= 0
        lat = got[ok] - sent[idx[ok]]
        answered = np.unique(idx[ok]).size
        gaps = np.diff(sent)
        node.sdo[0x6060].raw = 1
        return {"syncs": int(sent.size), "tpdo4": int(got.size), "answered": int(answered),
                "resets": resets, "sdo_timeouts": sdo_timeouts,
                "latency_s": lat, "gaps_s": gaps, "openings_sent": int(cycles),
                "emcy": [hex(e.code) for e in node.emcy.log],
                "fault": bool(node.sdo[0x6041].raw & canopen_csp.SW_FAULT)}
    finally:
        net.disconnect()


def landings(x: np.ndarray, v: np.ndarray, half: float) -> tuple[list[float], list[float]]:
    """Per opening of the plant's trace (each rise through `half`, the set-point's half):
    the lift it reached and the speed it seated at (the velocity as the position crosses zero
    from above), up to the next rise."""
    rises = np.nonzero((x[:-1] <= half) & (x[1:] > half))[0]
    lifts, seats = [], []
    for a, b in zip(rises, [*rises[1:], x.size - 1], strict=True):
        xs, vs = x[a:b + 1], v[a:b + 1]
        lifts.append(float(xs.max()))
        cross = np.nonzero((xs[:-1] > 0) & (xs[1:] <= 0))[0]
        seats.append(float(max((-vs[i + 1] for i in cross), default=0.0)))
    return lifts, seats


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--seconds", type=float, default=60.0, help="CSP time (default 60)")
    ap.add_argument("--group", default="239.74.163.11", help="udp_multicast group")
    ap.add_argument("--lift", type=int, default=5000, help="counts, 1 um each (5000)")
    ap.add_argument("--rise-ms", type=float, default=20.0)
    ap.add_argument("--hold-ms", type=float, default=40.0)
    ap.add_argument("--cycle-ms", type=float, default=100.0, help="an opening every (100)")
    ap.add_argument("--rt-priority", type=int, default=50,
                    help="SCHED_FIFO: plant N, controller N+10, master N-10; 0 for none")
    ap.add_argument("--floor-seconds", type=float, default=10.0,
                    help="the transport floor's run first (0 to leave it out)")
    a = ap.parse_args()
    if not (a.seconds > 0 and a.lift > 0 and a.rise_ms > 0 and a.hold_ms >= 0
            and 2 * a.rise_ms + a.hold_ms + 10 < a.cycle_ms):
        ap.error("--seconds, --lift, --rise-ms > 0; an opening (2 rises + hold + 10 ms of "
                 "rest) must fit in --cycle-ms")
    prio = a.rt_priority or None
    bus = f"udp_multicast:{a.group}"
    fl = floor(bus, a.floor_seconds, prio) if a.floor_seconds > 0 else None
    work = Path(tempfile.mkdtemp(prefix="bench_csp-"))
    pace = lambda p: ["--realtime", *(["--rt-priority", str(p)] if prio else [])]  # noqa: E731
    load_before = os.getloadavg()
    ctrl = _lvvactl(["controller", "--bus", bus, "--scenario", SCENARIO,
                     *pace((prio or 0) + 10), "--cia402-start", "disabled"], work, "controller")
    # the plant's own run is longer than the master's (setup, mapping); interrupted after it
    plant = _lvvactl(["plant", "--bus", bus, "--scenario", SCENARIO, *pace(prio or 0),
                      "--no-sequencer", "--duration", str(a.seconds + 60), "--trace", "t.npz"],
                     work, "plant")
    try:
        _wait_for(work / "plant.err", "running", plant, 180)
        m = master(a.group, a.seconds, a.lift, a.rise_ms / 1000, a.hold_ms / 1000,
                   a.cycle_ms / 1000, (prio - 10) if prio else None)
    finally:
        plant.send_signal(signal.SIGINT)  # the plant's STOPPED ends the controller
        for proc in (plant, ctrl):
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()  # a node that did not end: the run is over regardless
    rep = json.loads((work / "plant.json").read_text())
    from lvvactl.hil.trace import load_traces
    tr = load_traces(work / "t.npz")["exhaust"]
    lifts, seats = landings(tr["x"], tr["v"], 0.5 * a.lift * 1e-6)
    lat, gaps = m.pop("latency_s"), m.pop("gaps_s")
    guard = rep["drive_guard"]["exhaust"]
    out = {
        "seconds": a.seconds, "rate_hz": 1000, "bus": bus, "rt_priority": prio,
        "load_before": [round(x, 2) for x in load_before],
        "load_after": [round(x, 2) for x in os.getloadavg()],
        "sync_to_tpdo4_s": {"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99)),
                            "max": float(lat.max()), "n": int(lat.size)},
        "transport_floor_rtt_s": None if fl is None else
        {"median": fl["rtt_median_s"], "p99": fl["rtt_p99_s"], "max": fl["rtt_max_s"]},
        "master_sync_gap_s": {"p99": float(np.percentile(gaps, 99)), "max": float(gaps.max()),
                              "late_over_1_5_periods": int((gaps > 1.5e-3).sum())},
        **m,
        "drive_guard_trips": guard["trips"], "plant_missed_commands": rep["counters"]["missed"],
        "openings_seen": len(lifts),
        "lift_m": {"min": min(lifts), "max": max(lifts)} if lifts else None,
        "seat_speed_max_m_per_s": max(seats) if seats else None,
        "work": str(work)}
    s = out["sync_to_tpdo4_s"]
    ratio = (f", {s['p99'] / fl['rtt_p99_s']:.1f}x the transport floor's p99 "
             f"{fl['rtt_p99_s'] * 1e6:.0f} us (median {fl['rtt_median_s'] * 1e6:.0f})"
             if fl and fl["rtt_p99_s"] else "")
    print(f"CSP at 1 kHz for {a.seconds:g} s on {bus}, "
          f"{'SCHED_FIFO ' + str(prio) if prio else 'default scheduler'}, "
          f"load {load_before[0]:.2f} -> {out['load_after'][0]:.2f}")
    print(f"  SYNC -> TPDO4: median {s['median'] * 1e6:.0f} us, p99 {s['p99'] * 1e6:.0f} us, "
          f"max {s['max'] * 1e6:.0f} us over {s['n']} answers of {m['syncs']} SYNCs{ratio}")
    g = out["master_sync_gap_s"]
    print(f"  master's SYNC gaps: p99 {g['p99'] * 1e3:.2f} ms, max {g['max'] * 1e3:.2f} ms, "
          f"{g['late_over_1_5_periods']} over 1.5 periods")
    print(f"  faults: EMCY {m['emcy'] or 'none'}, master resets {m['resets']} ({m['sdo_timeouts']}"
          f" SDO timeouts), drive guard trips {guard['trips']} {guard['by_reason']}, plant "
          f"missed {rep['counters']['missed']} commands (controller late)")
    if lifts:
        print(f"  openings: {len(lifts)} seen of {m['openings_sent']} sent, lift "
              f"{min(lifts) * 1e3:.3f}-{max(lifts) * 1e3:.3f} mm (set-point "
              f"{a.lift / 1000:.3f}), seated at most {max(seats):.3f} m/s")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
