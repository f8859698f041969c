"""A loop's own time: how long a stretch of its work took on the wall clock, beside how much
of that the node itself used (its process's CPU, `time.process_time`: every thread's user
and system time, a system call's included: a second thread of the node, a logger's blocking
write or a helper at a higher priority, is the node's doing, not the machine's; with the
loop's thread's alone, an outside tester's such threads passed 12 of 12 runs) and whether the
loop blocked of its own accord (its thread's voluntary context switches, getrusage
RUSAGE_THREAD: a sleep, a wait on I/O).

A late answer is the loop's if its stretch used its own CPU beyond what one takes in a clean
run, or slept: whatever an idle probe
saw at the moment, the loop was doing it. Only a stretch the thread spent off the CPU without
blocking (runnable, descheduled: another task, a system call of another process on a
PREEMPT_NONE kernel, the hypervisor) can be the machine's (hil/stalls.py holds the two
witnesses together). Measured on this 2-core VM: a thread descheduled for 4 ms by the default
scheduler shows 0.005-0.05 ms of its own CPU over it; a blocking 20 MB os.write 1.6-2 ms of
CPU over 1.6-2 ms (or, with fresh pages, 25 ms of 33); a 4 ms time.sleep 0.02 ms of CPU and
one voluntary switch. A stamp costs ≈ 1.5 µs (the CPU clock and getrusage, 0.7 µs each).

>>> a = stamp(); b = stamp()
>>> b[0] >= a[0] and b[1] >= a[1] and b[2] >= a[2]
True
"""

from __future__ import annotations

import math
import resource
import time
from collections import deque

SPANS_KEPT = 10_000  # a report keeps this many slow stretches of work (the first ones)
RING = 512  # the receiver's last calls kept: a 20 ms backlog at 1 kHz is ≈ 30 frames
CPU_BIN_S = 1e-5  # the histogram of each stretch's own CPU: 10 µs bins up to 20 ms
CPU_BINS = 2000


def stamp() -> tuple[float, float, int]:
    """(time.perf_counter, the process's CPU time, the thread's voluntary context switches
    so far)."""
    return (time.perf_counter(), time.process_time(),
            resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw)


def own_use(wall_s: float, cpu_s: float, voluntary: int, budget_s: float) -> bool:
    """Whether a stretch of work was the loop's own doing: it used more of its own CPU (user
    or system) than `budget_s` (hil/stalls.py sets it from the loops' own figures), or it
    took longer than that and blocked of its own accord on the way (`voluntary` > 0; < 0:
    not known, which no excuse can rest on). A switch in a stretch that still came in time
    costs nothing (one in 60 000 clean answers: 0.08 ms, one voluntary switch). A figure
    that is not a number is not known either: the stretch is the loop's (an outside tester's
    NaN CPU had dropped it from both accounts: helper-42).

    >>> own_use(0.001, float("nan"), 0, 0.0009), own_use(0.0005, 0.0004, 0, 0.0009)
    (True, False)
    """
    if not (math.isfinite(wall_s) and math.isfinite(cpu_s)):
        return True
    return cpu_s > budget_s or (voluntary != 0 and wall_s > budget_s)


class WorkLog:
    """Stretches of a loop's work (no waiting for a frame or a deadline inside them) that
    took at least `slow_s` of wall time: [start, end (perf_counter), own CPU s, voluntary
    switches], the first SPANS_KEPT; and, of all, the count and the own CPU's distribution."""

    def __init__(self, slow_s: float) -> None:
        self.slow_s = slow_s
        self.spans: list[list[float]] = []
        self.count = 0
        self.slow = 0
        self.voluntary = 0  # stretches that blocked of their own accord
        self.cpu_max_s = 0.0
        self.cpu_hist = [0] * (CPU_BINS + 1)

    def add(self, start: tuple[float, float, int], end: tuple[float, float, int] | None = None
            ) -> None:
        """One stretch from `start` (a `stamp()`: wall, CPU, voluntary switches, each read
        where that measure of the stretch begins) to `end` (default: now)."""
        e = stamp() if end is None else end
        wall, cpu, vol = e[0] - start[0], e[1] - start[1], e[2] - start[2]
        self.count += 1
        self.voluntary += vol != 0
        self.cpu_max_s = max(self.cpu_max_s, cpu)
        self.cpu_hist[min(int(cpu / CPU_BIN_S), CPU_BINS)] += 1
        if wall >= self.slow_s or vol:
            self.slow += 1
            if len(self.spans) < SPANS_KEPT:
                self.spans.append([start[0], e[0], cpu, vol])

    def cpu_quantile(self, q: float) -> float:
        """The q-quantile of the stretches' own CPU [s] (to a 10 µs bin, upper edge; in the
        last bin, open above 20 ms, the largest seen)."""
        target, seen = q * self.count, 0
        for k, n in enumerate(self.cpu_hist):
            seen += n
            if seen >= target and seen:
                return self.cpu_max_s if k == CPU_BINS else min((k + 1) * CPU_BIN_S,
                                                                self.cpu_max_s)
        return 0.0

    def as_dict(self) -> dict:
        return {"count": self.count, "slow": self.slow, "slow_s": self.slow_s,
                "voluntary": self.voluntary, "cpu_max_s": self.cpu_max_s,
                "cpu_p99_s": self.cpu_quantile(0.99), "cpu_p9999_s": self.cpu_quantile(0.9999),
                "spans": self.spans}


class CallRing:
    """A receiver's last calls: when each began, and the stamp as it returned. From it, where
    a frame's own time starts: the return of the call that was waiting when the frame arrived
    (what came before was the wait), or, if the loop was busy then (a backlog), the return of
    the call whose work the frame arrived during: from then on the thread did not wait for a
    frame, so whatever it did until its answer was its own or the machine's."""

    def __init__(self) -> None:
        self.calls: deque[tuple[float, tuple[float, float, int], float]] = deque(maxlen=RING)

    def add(self, called: float, returned: tuple[float, float, int],
            called_cpu: float = math.nan) -> None:
        """A call begun at `called` (its process CPU then: `called_cpu`) that returned at
        the stamp `returned`."""
        self.calls.append((called, returned, called_cpu))

    def wait_cpu(self, arrival: float) -> float | None:
        """The process CPU at the start of the call that was waiting when a frame arrived at
        `arrival` (None: the loop was busy then, or it is not known). A wait costs the loop
        no CPU, so what the process used from there on was the node's: its other threads'
        (a logger's write the loop waited through: helper-33) or the read's own."""
        for called, returned, cpu in reversed(self.calls):
            if called <= arrival:
                return cpu if returned[0] >= arrival and not math.isnan(cpu) else None
        return None

    def since(self, arrival: float) -> tuple[float, float, int]:
        """The stamp from which a frame that arrived at `arrival` counts the loop's voluntary
        switches: the return of the latest call begun by then. Either that call was waiting
        when the frame came (it returned then, or later if the thread was runnable but not
        run: the machine's), or it had returned and the loop was busy: from its return on, the
        thread waited for no frame, so any block until the answer was its own choice. A frame
        older than every call kept (or with none kept) gets a stamp one switch short, so that
        its stretch counts as the loop's: no excuse rests on a wait that is not known."""
        for called, returned, _ in reversed(self.calls):
            if called <= arrival:
                return returned
        now = self.calls[0][1] if self.calls else stamp()
        return (arrival, now[1], now[2] - 1)

    def last(self) -> tuple[float, float, int]:
        """The newest call's return: the wake-up of the frame just read."""
        return self.calls[-1][1] if self.calls else stamp()
