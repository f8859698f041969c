"""Make machine stalls on purpose: see what a busier host does to a real-time or lockstep run.

One process per CPU, pinned there under SCHED_FIFO above every node and every stall probe
(tools/stall_probe.py runs at 70, the nodes at 50-60), spins for a random spell at random
moments: to whatever runs on that CPU it is a host that took the CPU away (a hypervisor, an
interrupt storm), which this shared VM does now and then by itself. Start it, run the tests
or the LEG beside it, stop it (Ctrl-C or --seconds). Needs root (SCHED_FIFO).

    sudo python tools/stall_maker.py --seconds 300 --every-ms 60 --spins-ms 0.5 1 2 5 12 25 &
    tools/netns-run.sh python -m pytest tests/hil/test_processes.py tests/hil/test_lockstep.py

With `--every-ms 60 --spins-ms 0.5 1 2 3 5 8 12 25` it found the lockstep faults fixed in
this project's stop 18 (a sequencer held past its lead, a start-up boot-up taken for a
restart); the real-time tests then fail saying the machine's real time cannot be judged.
Prints, at the end, one JSON line per CPU: the stalls made and the time they took.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import time

FIFO_PRIORITY = 90  # above the probes (70) and the nodes (50-60)


def spin_on(cpu: int, seconds: float, every_s: float, spins_s: list[float], seed: int) -> None:
    """The child for one CPU: sleep an exponential gap, spin one of `spins_s`, again."""
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    rng = random.Random(seed + cpu)
    made, spun = 0, 0.0
    end = time.monotonic() + seconds
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        while time.monotonic() < end:
            time.sleep(rng.expovariate(1.0 / every_s))
            spell = rng.choice(spins_s)
            t_end = time.perf_counter() + spell
            while time.perf_counter() < t_end:  # hold the CPU: nothing below runs here
                pass
            made += 1
            spun += spell
    finally:
        print(json.dumps({"cpu": cpu, "stalls": made, "stalled_s": round(spun, 3)}),
              flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    ap.add_argument("--seconds", type=float, default=300.0, help="how long (default 300)")
    ap.add_argument("--every-ms", type=float, default=150.0,
                    help="mean gap between stalls on each CPU, ms (default 150)")
    ap.add_argument("--spins-ms", type=float, nargs="+",
                    default=[0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0],
                    help="stall lengths to choose from, ms (default 0.5 1 2 3 5 8 12)")
    ap.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    args = ap.parse_args(argv)
    bad = [f"--{k.replace('_', '-')} {v}" for k, v in (("seconds", args.seconds),
                                                      ("every_ms", args.every_ms))
           if not v > 0] + [f"--spins-ms {v}" for v in args.spins_ms if not 0 < v < 1000]
    if bad:
        print(f"stall_maker: {', '.join(bad)}: give positive values (spins under 1000 ms)",
              file=sys.stderr)
        return 2
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        print("stall_maker: SCHED_FIFO refused: run as root (or with CAP_SYS_NICE)",
              file=sys.stderr)
        return 2
    children = []
    for cpu in sorted(os.sched_getaffinity(0)):
        pid = os.fork()
        if pid == 0:
            spin_on(cpu, args.seconds, args.every_ms / 1e3,
                    [s / 1e3 for s in args.spins_ms], args.seed)
            os._exit(0)
        children.append(pid)
    try:
        for pid in children:
            os.waitpid(pid, 0)
    except KeyboardInterrupt:
        for pid in children:
            os.kill(pid, signal.SIGTERM)
        for pid in children:
            os.waitpid(pid, 0)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
