#!/usr/bin/env python3
"""Benchmark: lockstep over the virtual bus, one process, one valve at 3 kHz.

Measures, in one run (so the ratios hold on a shared machine): the compiled in-process loop,
the bus run (controller on its own can.Bus; plant and sequencer sharing the rig side's), the
same with the sequencer on a bus connection of its own, and with a recorder writing a .blf.
Prints real-time factors and µs per control tick; the last line is JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.lockstep import run_over_bus
from lvvactl.hil.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds a run")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each; the best is kept")
    args = ap.parse_args()
    sc = load_scenario("leg-10hz")
    sc = dataclasses.replace(
        sc, valves=[sc.valve("exhaust")], duration_s=args.seconds,
        sequence=dataclasses.replace(sc.sequence, cycles=round(args.seconds / 0.1),
                                     events=[e for e in sc.sequence.events
                                             if e.valve == "exhaust"]))
    ticks = round(args.seconds * 3000)
    tmp = Path(tempfile.mkdtemp())

    def inprocess() -> float:
        t0 = time.perf_counter()
        run_scenario(sc)
        return time.perf_counter() - t0

    def bus() -> float:
        return run_over_bus(sc).wall_s

    def bus_own() -> float:
        return run_over_bus(sc, sequencer_bus="own").wall_s

    def bus_canopen() -> float:  # the controller as a CANopen device (its statusword TPDO)
        return run_over_bus(sc, canopen=True).wall_s

    def bus_recorded() -> float:
        return run_over_bus(sc, record=tmp / "bench.blf").wall_s

    cases = {"inprocess": inprocess, "bus": bus, "bus_sequencer_own_connection": bus_own,
             "bus_with_recorder": bus_recorded, "bus_controller_canopen_device": bus_canopen}
    for f in cases.values():  # compile / load caches
        f()
    best = {k: min(f() for _ in range(args.repeat)) for k, f in cases.items()}
    out = {k: {"realtime_factor": args.seconds / w, "us_per_tick": 1e6 * w / ticks}
           for k, w in best.items()}
    for k, v in out.items():
        print(f"{k:30} {v['realtime_factor']:7.2f}x real time  {v['us_per_tick']:7.1f} us/tick")
    print(f"bus / inprocess wall-time ratio: {best['bus'] / best['inprocess']:.1f}; "
          f"goal: bus >= 5x real time")
    print(json.dumps({"seconds": args.seconds, "control_hz": 3000, **out,
                      "goal_realtime_factor": 5.0}))


if __name__ == "__main__":
    main()
