"""Helpers the tests import (fixtures live in conftest.py)."""

from __future__ import annotations

import dataclasses

from lvvactl.hil.scenario import Event


def one_cycle(sc, valve: str, cycles: int = 1) -> list[Event]:
    """The valve's opening event repeated for `cycles` periods."""
    ev = sc.events_for(valve)[0]
    p = sc.sequence.period_s
    return [dataclasses.replace(ev, time_s=ev.time_s % p + k * p) for k in range(cycles)]



class StallMonitor:
    """tools/stall_probe.py beside a real-time run, under SCHED_FIFO as the LEG's nodes run:
    a real-time test whose figures fail while it saw a stall of several milliseconds has met
    the host (other processes, the hypervisor), not a fault of the code."""

    def __init__(self) -> None:
        import subprocess
        import sys
        from pathlib import Path

        probe = Path(__file__).resolve().parents[1] / "tools" / "stall_probe.py"
        self.p = subprocess.Popen(["chrt", "-f", "50", sys.executable, str(probe)],
                                  stdout=subprocess.PIPE, text=True)
        self.result: dict = {}

    def stop(self) -> dict:
        import json

        self.p.terminate()
        out, _ = self.p.communicate(timeout=30)
        self.result = json.loads(out) if out.strip() else {"max_s": float("nan")}
        return self.result


# SCHED_FIFO priorities of the nodes in real-time tests (as tools/bench_realtime.sh): the
# controller's answer is the critical path and preempts the plant spinning for it; the
# sequencer's work can wait a little.
RT_PRIORITY = {"controller": 60, "plant": 50, "sequence": 40}


def with_priority(args: list[str]) -> list[str]:
    """`lvvactl` arguments with --rt-priority set for the command's role (args[0])."""
    if "--rt-priority" not in args:
        return args
    k = args.index("--rt-priority")
    return [*args[:k + 1], str(RT_PRIORITY[args[0]]), *args[k + 2:]]
