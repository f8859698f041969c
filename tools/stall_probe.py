"""What the machine does to a real-time task that does nothing: sleep 0.5 ms at a time under
the scheduler it is started with (e.g. `chrt -f 50`), note how late each wake-up is, until
SIGTERM; then one JSON line: the worst, the 99.9th percentile, how many over 2 ms and 5 ms,
and each wake-up later than lvvactl.hil.stalls.LISTED_LATE_S: [when it was due
(time.perf_counter, the clock every process shares), how late] (the first `STALLS_KEPT`);
lvvactl.hil.stalls holds a run's misses against them.
`--cpu N` pins it to one CPU: a hypervisor stalls one virtual CPU at a time, so one probe per
CPU sees what any task on the machine met. `--fifo N` puts it under SCHED_FIFO at N once it
has started (its own start-up under FIFO would hold a CPU from the loops it watches). SIGUSR1
starts the count afresh (at a run's start: the nodes' start-up is not the machine's).

A real-time run's stalls that this saw too are the host's (other processes, the
hypervisor), not the loops' own. Used by tools/bench_realtime.sh and the real-time tests.
"""

from __future__ import annotations

import signal

# held until main() has its handlers: a SIGUSR1 (the run's start) or a SIGTERM (its end) that
# came while the imports below load would otherwise end the probe with nothing said (its
# default action; under load the imports took longer than a 1.2 s look: helper-45)
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR1, signal.SIGTERM})

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from lvvactl.hil.stalls import LISTED_LATE_S, PROBE_SLEEP_S  # noqa: E402

STALLS_KEPT = 50_000

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    parser.add_argument("--fifo", type=int, default=None, help="SCHED_FIFO priority")
    parser.add_argument("--ready", action="store_true",
                        help="print a line 'ready' once counting (before the JSON line)")
    args = parser.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    if args.fifo is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
    stop: list[int] = []
    reset: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGUSR1, lambda *_: reset.append(1))
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGUSR1, signal.SIGTERM})
    if args.ready:
        print("ready", flush=True)
    hist = np.zeros(100_001, np.int64)  # 1 µs bins up to 100 ms
    worst, n = 0.0, 0
    stalls: list[tuple[float, float]] = []
    while not stop:
        if reset:
            reset.clear()
            hist[:] = 0
            worst, n = 0.0, 0
            stalls.clear()
        t = time.perf_counter() + PROBE_SLEEP_S
        time.sleep(PROBE_SLEEP_S)
        late = time.perf_counter() - t
        hist[min(int(late * 1e6), hist.size - 1)] += 1
        worst, n = max(worst, late), n + 1
        if late > LISTED_LATE_S and len(stalls) < STALLS_KEPT:
            stalls.append((t, late))
    p999 = float(np.searchsorted(np.cumsum(hist), 0.999 * n)) * 1e-6 if n else float("nan")
    # no wake-up counted (stopped before its first): nothing measured, never "0 s late"
    print(json.dumps({"cpu": args.cpu, "n": n, "max_s": worst if n else float("nan"),
                      "p999_s": p999,
                      "over_2ms": int(hist[2000:].sum()), "over_5ms": int(hist[5000:].sum()),
                      "stalls": stalls}))


if __name__ == "__main__":
    main()
