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

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np

from lvvactl.own_time import own_use

PROBE_SLEEP_S = 0.0005  # the probe's own sleep: a stall may begin anywhere in it
LISTED_LATE_S = 0.0002  # the probe lists a wake-up this late: twice this VM's usual latency


def _pairs(rows: Sequence[Sequence[float]]) -> np.ndarray:
    """[a, b] rows as an (n, 2) array, none as (0, 2)."""
    return np.asarray(rows, float).reshape(-1, 2)


def _share(covered: float, t_from: float, t_to: float) -> float:
    """`covered` seconds as a share of [t_from, t_to] (rounded off the float's last digits,
    so a share reads as the stalls' figures give it)."""
    return round(float(covered / (t_to - t_from)), 12)


def stalled_between(stalls: Sequence[Sequence[float]], t_from: float, t_to: float) -> bool:
    """Whether a probe's late wake-up ([due, late] pairs, sorted by due) overlaps the span
    [t_from, t_to]: the sleep before it was due, then the delay."""
    s = _pairs(stalls)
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
    s = _pairs(stalls)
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
    return _share(covered, t_from, t_to)


def _held(stalls: Sequence[Sequence[float]], t_from: float, t_to: float
          ) -> list[tuple[float, float]]:
    """One CPU's probe holds ([due, due + late]: the wake-up it wanted and did not get) inside
    [t_from, t_to], overlapping ones merged; none for a figure that is not finite."""
    s = _pairs(stalls)
    if not np.isfinite(s).all():
        return []
    # a run's 50 000: only those inside (each then of positive length inside, if late > 0; a
    # hold of no length or less adds nothing, takes nothing away from what is held at once)
    s = s[(s[:, 0] < t_to) & (s[:, 0] + s[:, 1] > t_from)]
    out: list[tuple[float, float]] = []
    for due, late in sorted(map(tuple, s.tolist())):
        a, b = max(due, t_from), min(due + late, t_to)
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def _meet(x: list[tuple[float, float]], y: list[tuple[float, float]]
          ) -> list[tuple[float, float]]:
    """The moments inside both of two CPUs' merged holds (each sorted and merged: one walk
    along the two, not every pair: a run's thousands of holds in a wave)."""
    got, i, j = [], 0, 0
    while i < len(x) and j < len(y):
        a, b = max(x[i][0], y[j][0]), min(x[i][1], y[j][1])
        if b > a:
            got.append((a, b))
        if x[i][1] < y[j][1]:
            i += 1
        else:
            j += 1
    return got


def _at_once(holds: Sequence[list[tuple[float, float]]]) -> list[tuple[float, float]]:
    """The moments inside every one of the CPUs' merged holds: their intersection."""
    return functools.reduce(_meet, holds)


def held_on_every_cpu(per_cpu: Sequence[Sequence[Sequence[float]]], t_from: float,
                      t_to: float, need_s: float) -> bool:
    """Whether the host held every CPU at once during [t_from, t_to]: on two CPUs or more,
    the probes' holds ([due, due + late], each CPU's merged) overlap one another inside it, and
    on one CPU they add up to `need_s` at least. Only the host can do that: this VM is booted
    `preempt=none`, so a loop's own system call holds the probe on its own CPU (a 20 MB
    os.write: 2-4 ms), never the other one's, while the host's waves hold both at once (40 s
    measured here in a wave: of 122 and 116 wake-ups over 1 ms late on either CPU, 91 and 89
    overlapped one on the other; half had 77 % or more of their length held on the other too).
    On one CPU a probe held is what the loop's own system call does: never.

    >>> cpu0, cpu1 = [(1.0, 0.003)], [(1.0005, 0.001)]
    >>> held_on_every_cpu([cpu0, cpu1], 1.0, 1.003, 0.002)  # both held, 3 ms on cpu0
    True
    >>> held_on_every_cpu([cpu0, []], 1.0, 1.003, 0.002)  # cpu0 alone: a system call's own
    False
    >>> held_on_every_cpu([cpu0, [(1.0031, 0.001)]], 1.0, 1.004, 0.002)  # not at once
    False
    """
    if len(per_cpu) < 2 or not (math.isfinite(t_from) and math.isfinite(t_to)
                                and math.isfinite(need_s)):
        return False
    holds = [_held(stalls, t_from, t_to) for stalls in per_cpu]
    if not _at_once(holds):
        return False
    return bool(max(sum(b - a for a, b in h) for h in holds) >= need_s)


def chance_every_cpu(per_cpu: Sequence[Sequence[Sequence[float]]], t_from: float,
                     t_to: float) -> float:
    """The share of [t_from, t_to] in which every CPU's probe was held at once (on two CPUs
    or more: on one the excuse never applies): how often a stretch at a moment chosen blind
    would meet `held_on_every_cpu`'s first condition.

    >>> chance_every_cpu([[(1.0, 0.001)], [(1.0005, 0.001)]], 0.0, 2.0)  # 1.0005-1.001 on both
    0.00025
    """
    if len(per_cpu) < 2 or not t_to > t_from:
        return 0.0
    common = _at_once([_held(stalls, t_from, t_to) for stalls in per_cpu])
    return _share(sum(b - a for a, b in common), t_from, t_to)


# A stretch of a loop's work is its own doing when it used more of its own CPU than this
# share of a period: in clean 5-60 s runs at 1 kHz (load 4-6.5, a CI run and other agents
# beside) the answers of the controller took p99.99 0.26-0.44 ms of their own CPU and any
# stretch of the plant's work at most 0.69 ms (its first tick; p99.99 0.19-0.28 ms); a
# deliberate 4 ms spin took 3.9 ms, a 20 MB write 3.0 ms. 0.9 periods is the time an answer
# has: a stretch that used it up was late by itself. Once in 85 000 clean answers one was
# charged 1.79 ms of CPU in 3.05 ms while a probe was held 2.8 ms: this kernel has no
# IRQ_TIME_ACCOUNTING, so interrupts and softirqs (the other runs' network traffic on this
# host) are charged to the task they interrupt; judged the loop's all the same, since a
# system call of its own looks just so (README, "Real time").
OWN_CPU_PERIODS = 0.9


class OwnTime:
    """The loops' own account of a real-time run: the controller's answers (spans
    [arrival, send, own CPU, voluntary switches], those of half a period or more or that
    blocked), the feedback it stepped on and did not answer (arrival times, and how many in
    all), the plant's stretches of work (the same spans), and both loops' stretches between
    two waits (`gaps`, the same spans: the work outside any answer or tick, where a stall
    still makes a command late)."""

    def __init__(self, answers: Sequence[Sequence[float]], unanswered_at: Sequence[float],
                 unanswered: int, plant_work: Sequence[Sequence[float]], dt: float,
                 gaps: Sequence[Sequence[float]] = (), unkept: int = 0,
                 per_cpu: Sequence[Sequence[Sequence[float]]] = ()) -> None:
        self.budget_s = OWN_CPU_PERIODS * dt
        # slow stretches the logs counted but did not keep (past own_time.SPANS_KEPT): what
        # they did is not known, so no excuse may rest on their absence (an outside tester
        # filled the log at start-up and its bug then passed 8 of 10 runs: helper-33)
        self.unkept = unkept
        own, self.host, self.per_cpu = [], 0, per_cpu
        for a, e, cpu, vol in [*answers, *plant_work, *gaps]:
            if not own_use(e - a, cpu, int(vol), self.budget_s):
                continue
            # charged the CPU the host took (this kernel has no steal for a vCPU held in the
            # host's own work: answers of 0.35 ms were charged 1-13 ms in its waves) and the
            # host held every CPU's probe for at least the excess meanwhile: the host's. Never
            # a stretch that blocked of its own accord (a sleep is the loop's, wherever), nor
            # one charged more CPU than its wall time: a second thread of the node ran beside
            # it (two threads of a node in system calls at once could hold both probes)
            if (vol == 0 and cpu <= e - a
                    and held_on_every_cpu(per_cpu, a, e, cpu - self.budget_s)):
                self.host += 1
                continue
            own.append((a, e))
        own += [(a, a) for a in unanswered_at]
        self.spans = _pairs(sorted(own))
        self.untimed = unanswered - len(unanswered_at)  # unanswered beyond those timed

    @classmethod
    def of_reports(cls, plant: dict, controller: dict, dt: float,
                   per_cpu: Sequence[Sequence[Sequence[float]]] = ()) -> OwnTime:
        """From the plant's and the controller's --json reports (and, to tell the host's
        time from the loops', each CPU's probe stalls: `held_on_every_cpu`)."""
        ct, rt = controller["own_time"], plant["realtime"]
        # the stretches between the loops' waits (every report of a real-time run has them;
        # a hand-made one in a test may not)
        # a command the controller counted sent whose echo never came back from the bus
        # (protocol/receive.py OwnFrames.unechoed), beyond what its socket's receive queue
        # dropped: it was not on the bus, so the late command it left is the node's (a send
        # path dropping every 500th passed 3 of 4 runs: helper-33)
        lost = max(0, ct.get("unechoed", 0) - (ct.get("socket_drops") or 0))
        logs = [ct["answers"], rt["own_time"], ct.get("gaps"), rt.get("own_gaps")]
        unkept = sum(max(0, log["slow"] - len(log["spans"])) for log in logs
                     if log and "slow" in log)
        gaps = [*(ct.get("gaps") or {}).get("spans", []),
                *(rt.get("own_gaps") or {}).get("spans", [])]
        own = cls(ct["answers"]["spans"], ct["unanswered_at"], ct["unanswered"],
                  rt["own_time"]["spans"], dt, gaps, unkept, per_cpu)
        own.untimed += lost
        return own

    def between(self, t_from: float, t_to: float) -> bool:
        """Whether a stretch of the loops' own doing overlaps [t_from, t_to]."""
        s = self.spans
        return bool(len(s) and np.any((s[:, 0] <= t_to) & (s[:, 1] >= t_from)))


def attribute(realtime: dict, fault_at: Sequence[float], counted_faults: int,
              stalls: Sequence[Sequence[float]], dt: float, feedback_timeout_s: float,
              own: OwnTime | None = None) -> dict:
    """How many of a run's missed deadlines, late commands and faults no stall explains.

    `realtime`: the plant's real-time report; `fault_at`: when the controller latched each
    fault (its first ones), of `counted_faults` in all. A missed deadline is explained by a
    stall between one period before it and its wake-up; a late command by one within a period
    either side of its feedback (the answer was due 0.9 periods after); a fault by one within
    two feedback timeouts before it latched. With `own` (the loops' own time), an event whose
    window a stretch of the loops' own doing overlaps is theirs (counted `own`) and no probe
    excuses it. Events beyond those the reports time count as unexplained. Returns {kind:
    {"all": n, "own": n, "unexplained": n}}, "ticks", and the chance levels: the share of the
    run (its `span_s`) in which a late command ("chance") or a fault ("fault_chance", its
    window is two feedback timeouts wide) would have been excused blind."""
    s = _pairs(stalls)  # once, not for every event
    windows = {"missed": [(d - dt, d + late) for d, late in realtime["missed_at"]],
               "late": [(d - dt, d + dt) for d in realtime["late_at"]],
               "faults": [(f - 2 * feedback_timeout_s, f) for f in fault_at]}
    counted = {"missed": realtime["missed_deadlines"], "late": realtime["late_commands"],
               "faults": counted_faults}
    out: dict = {}
    for kind, spans in windows.items():
        # each event: the loops' own (then no probe may excuse it), and held by a probe or not
        marks = [(own is not None and own.between(a, b), stalled_between(s, a, b))
                 for a, b in spans]
        out[kind] = {"all": counted[kind], "own": sum(m for m, _ in marks),
                     "unexplained": counted[kind] - sum(st and not m for m, st in marks)}
    if own is not None:  # a feedback not answered, of those the report could not time
        out["late"]["own"] += own.untimed
        # and a command no loop sends (hil/node_loops.py RealtimeReport.wrong_commands): the
        # command the tick wanted did not come, whatever the clocks say
        out["late"]["own"] += realtime.get("wrong_commands", 0)
    out["unkept"] = own.unkept if own is not None else 0
    # stretches over their CPU budget that the host held every CPU through (OwnTime), and
    # how often a stretch at a moment chosen blind would have met that
    out["host_stretches"] = own.host if own is not None else 0
    out["every_cpu_chance"] = (chance_every_cpu(own.per_cpu, *realtime["span_s"])
                               if own is not None else 0.0)
    out["ticks"] = max(realtime["ticks"], 1)
    out["chance"] = chance(s, *realtime["span_s"], dt, dt)
    out["fault_chance"] = chance(s, *realtime["span_s"], 2 * feedback_timeout_s, 0.0)
    return out


# The real-time bounds, on what the machine does not explain (both witnesses, above) in a run
# of a few seconds. The loops' own late and missed rates, in long runs: 600 s at 1 kHz
# (README, "Real time"), 0.036 % late and 0.009 % missed with no probe stall; by the loops' own
# time in 20-60 s runs here (load 4-5) 0.0-0.05 % late commands unexplained, no stretch of the
# loops' own doing at all. A controller 4 ms late once every ~300 cycles makes ~1.3 % of its
# commands late (0.9-2.1 % measured, issue 23), which passed the old 2.5 %; one answer in 200
# dropped 0.5 %. The bounds sit a few times above the loops' own rate, below either bug:
LATE_PCT_MAX = 0.25  # ≈ 4 late commands in a 1.5 s run: one machine stall of 3-4 ms
MISSED_PCT_MAX = 0.25  # the plant's own rate is a quarter of the late one (600 s: 0.009 %)
# and nothing of the loops' own doing: a clean run had no stretch over its CPU budget, none
# that slept, no feedback unanswered; every deliberate bug had one at each late command
OWN_MAX = 0
CHANCE_MAX = 0.2  # excuses count only where a miss chosen blind would be excused less often


def judged(u: dict) -> list[str]:
    """The real-time bounds a run missed (`u`: `attribute` with the loops' own time)."""
    missed_pct = 100.0 * u["missed"]["unexplained"] / u["ticks"]
    late_pct = 100.0 * u["late"]["unexplained"] / u["ticks"]
    out = [f"{u[k]['own']} {what} of the loops' own doing (own CPU over its budget, a sleep, "
           "or an answer not sent)" for k, what in (("late", "late command(s)"),
                                                     ("missed", "missed deadline(s)"),
                                                     ("faults", "fault(s)"))
           if u[k]["own"] > OWN_MAX]
    out += [f"missed {missed_pct:.2f} % > {MISSED_PCT_MAX} % not the machine's"
            ] if missed_pct > MISSED_PCT_MAX else []
    out += [f"late {late_pct:.2f} % > {LATE_PCT_MAX} % not the machine's"
            ] if late_pct > LATE_PCT_MAX else []
    out += [f"{u['faults']['unexplained']} fault(s) latched not the machine's"
            ] if u["faults"]["unexplained"] else []
    out += [f"{u['unkept']} slow stretch(es) of the loops' own time counted and not kept: "
            "the run cannot be judged"] if u.get("unkept") else []
    return out


def spoiled(u: dict) -> bool:
    """The machine spoiled the run: a fault latched that it explains (the safe reaction, but
    the run no longer shows the LEG's cycles), or it stalled so often that a late command or
    a fault at a moment chosen blind would be excused in more than CHANCE_MAX of the run, so
    excuses say nothing."""
    return (u["faults"]["all"] > u["faults"]["unexplained"] or u["chance"] > CHANCE_MAX
            or u["fault_chance"] > CHANCE_MAX or u.get("every_cpu_chance", 0.0) > CHANCE_MAX)


def retry_allowed(u: dict, comparable: bool = True) -> bool:
    """Whether a run may be measured again: only if the machine spoiled it (or it left too
    few openings `comparable`) and the loops' own time clears every miss in it (nothing of
    their own doing). A run with a miss of the loops' own doing is judged as it is: measuring
    again until a clean one came is how a bug passed (issue 23: a 20 MB write every 1500
    cycles, 5 of 5 PASSED, 3 of them at the second or third attempt)."""
    if any(u[k]["own"] for k in ("late", "missed", "faults")) or u.get("unkept"):
        return False
    return spoiled(u) or not comparable


R = dict


def measured(run: Callable[[str], R], may_retry: Callable[[R], bool], name: str
             ) -> tuple[R, list[R]]:
    """`run(name)`, and once more (`run(name + "-again")`), at most, if `may_retry` allows
    it: (the run judged, the attempt before it, if any)."""
    first = run(name)
    if not may_retry(first):
        return first, []
    return run(f"{name}-again"), [first]
