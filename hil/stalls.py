"""A real-time run's misses held against what the machine did to a task that only sleeps.

`tools/stall_probe.py` (one per CPU, under SCHED_FIFO above every node) lists each wake-up
it got late, with when it was due, on `time.perf_counter` (CLOCK_MONOTONIC: one clock for
every process on the machine). The plant's real-time report times its missed deadlines and
late commands (`missed_at`, `late_at`), the controller's its latched faults
(`faults_latched_at_s`). A miss that falls where a probe was held too is the machine's (the
hypervisor, another process's system call on a PREEMPT_NONE kernel), not the loops'; the
rest is the code's, and a real-time bound is judged on it.

>>> stalls = [(10.0, 0.004)]  # a probe due at 10.0 s woke 4 ms late
>>> stalled_between(stalls, 10.002, 10.003), stalled_between(stalls, 10.01, 10.02)
(True, False)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

PROBE_SLEEP_S = 0.0005  # the probe's own sleep: a stall may begin anywhere in it
LISTED_LATE_S = 0.0002  # the probe lists a wake-up this late: twice this VM's usual latency


def stalled_between(stalls: Sequence[Sequence[float]], t_from: float, t_to: float) -> bool:
    """Whether a probe's late wake-up ([due, late] pairs, sorted by due) overlaps the span
    [t_from, t_to]: the sleep before it was due, then the delay."""
    s = np.asarray(stalls, float).reshape(-1, 2)
    if not len(s):
        return False
    lo = np.searchsorted(s[:, 0], t_from - s[:, 1].max())
    hi = np.searchsorted(s[:, 0], t_to + PROBE_SLEEP_S, side="right")
    due, late = s[lo:hi, 0], s[lo:hi, 1]
    return bool(np.any((due - PROBE_SLEEP_S <= t_to) & (due + late >= t_from)))


def chance(stalls: Sequence[Sequence[float]], t_from: float, t_to: float,
           before: float, after: float) -> float:
    """The share of [t_from, t_to] in which an event would be explained with this window (a
    stall overlapping [t - before, t + after]): how often a miss at a moment chosen blind
    would be excused. Only well below 1 does an excuse say anything.

    >>> chance([(1.0, 0.001)], 0.0, 2.0, 0.0005, 0.0005)  # held 0.9995-1.001, widened: 2.5 ms
    0.00125
    """
    s = np.asarray(stalls, float).reshape(-1, 2)
    if not len(s) or t_to <= t_from:
        return 0.0
    lo = np.clip(s[:, 0] - PROBE_SLEEP_S - after, t_from, t_to)
    hi = np.clip(s[:, 0] + s[:, 1] + before, t_from, t_to)
    order = np.argsort(lo)
    covered, end = 0.0, t_from
    for a, b in zip(lo[order], hi[order], strict=True):  # the union of the spans
        a = max(a, end)
        if b > a:
            covered += b - a
            end = b
    return round(float(covered / (t_to - t_from)), 12)


def attribute(realtime: dict, fault_at: Sequence[float], counted_faults: int,
              stalls: Sequence[Sequence[float]], dt: float, feedback_timeout_s: float) -> dict:
    """How many of a run's missed deadlines, late commands and faults no stall explains.

    `realtime`: the plant's real-time report; `fault_at`: when the controller latched each
    fault (its first ones), of `counted_faults` in all. A missed deadline is explained by a
    stall between one period before it and its wake-up; a late command by one within a period
    either side of its feedback (the answer was due 0.9 periods after); a fault by one within
    two feedback timeouts before it latched. Events beyond those the reports time count as
    unexplained. Returns {kind: {"all": n, "unexplained": n}}, "ticks", and "chance": the
    share of the run (its `span_s`) in which a late command would have been excused blind."""
    s = np.asarray(stalls, float).reshape(-1, 2)  # once, not for every event
    missed = [d for d, late in realtime["missed_at"] if not stalled_between(s, d - dt, d + late)]
    late = [d for d in realtime["late_at"] if not stalled_between(s, d - dt, d + dt)]
    faults = [f for f in fault_at if not stalled_between(s, f - 2 * feedback_timeout_s, f)]
    return {"missed": _split(realtime["missed_deadlines"], realtime["missed_at"], missed),
            "late": _split(realtime["late_commands"], realtime["late_at"], late),
            "faults": _split(counted_faults, fault_at, faults),
            "ticks": max(realtime["ticks"], 1),
            "chance": chance(s, *realtime["span_s"], dt, dt)}


def _split(counted: int, timed: Sequence, unexplained_timed: list) -> dict:
    """All events of a kind, and those no stall explains: the timed ones that none does, and
    every one beyond those the report timed."""
    return {"all": counted, "unexplained": len(unexplained_timed) + counted - len(timed)}
