"""Helpers the tests import (fixtures live in conftest.py)."""

from __future__ import annotations

import dataclasses
import os

from lvvactl.hil.scenario import Event

# CI mode only for a true value (CI=true, as .ci/run and most CI services set it): CI=false or
# CI=0 at a desk had switched it on (issue 23)
IN_CI = os.environ.get("CI", "").strip().lower() in ("1", "true", "yes", "on")


def one_cycle(sc, valve: str, cycles: int = 1) -> list[Event]:
    """The valve's opening event repeated for `cycles` periods."""
    ev = sc.events_for(valve)[0]
    p = sc.sequence.period_s
    return [dataclasses.replace(ev, time_s=ev.time_s % p + k * p) for k in range(cycles)]


def fifo_args(priority: int = 50) -> list[str]:
    """`--rt-priority N` where this machine grants SCHED_FIFO (root or CAP_SYS_NICE), else
    nothing: a real-time loop in Python on a shared machine needs it to keep its periods."""
    import subprocess

    try:
        ok = subprocess.run(["chrt", "-f", "1", "true"], capture_output=True).returncode == 0
    except OSError:
        ok = False
    return ["--rt-priority", str(priority)] if ok else []


def need_multicast(group: str) -> None:
    """Skip unless multicast to `group` routes via lo (the network namespace of
    tools/netns-run.sh provides it; under CI=true conftest.py turns the skip into a failure)."""
    import pytest

    from lvvactl.hil.bus import multicast_on_loopback

    if not multicast_on_loopback(group):
        pytest.skip("multicast does not route via lo: run under tools/netns-run.sh")


class StallMonitor:
    """tools/stall_probe.py beside a real-time run, one per CPU, under SCHED_FIFO above the
    LEG's nodes (started before the nodes; `start()` when the run starts): a real-time
    test whose figures fail while a probe saw a stall of a few periods has met the host
    (other processes, the hypervisor), not a fault of the code."""

    def __init__(self) -> None:
        import os
        import subprocess
        import sys
        from pathlib import Path

        probe = Path(__file__).resolve().parents[1] / "tools" / "stall_probe.py"
        # above every node (RT_PRIORITY): what delays it is the machine, never the nodes
        self.probes = [subprocess.Popen([sys.executable, str(probe), "--cpu", str(cpu),
                                         "--fifo", "70", "--ready"], stdout=subprocess.PIPE,
                                        text=True)
                       for cpu in sorted(os.sched_getaffinity(0))]
        self.result: dict = {}

    def start(self, ready_s: float = 20.0) -> None:
        """Count from now (the run's start), each probe once it counts (at most `ready_s`:
        under load a probe's imports took longer than a look, which then said nothing)."""
        import select
        import signal
        import time

        deadline = time.monotonic() + ready_s
        for p in self.probes:
            while select.select([p.stdout], [], [], max(0.0, deadline - time.monotonic()))[0]:
                if p.stdout.readline() in ("ready\n", ""):
                    break
            p.send_signal(signal.SIGUSR1)

    def stop(self) -> dict:
        """The worst wake-up on any CPU, and the stalls over 2 ms summed."""
        import json

        got = []
        for p in self.probes:
            p.terminate()
            out, _ = p.communicate(timeout=30)
            last = [x for x in out.splitlines() if x.strip() and x != "ready"][-1:]
            got.append(json.loads(last[0]) if last else {"max_s": float("nan"),
                                                         "over_2ms": 0})
        stalls = sorted(s for g in got for s in g.get("stalls", []))
        per_cpu = [sorted(g.pop("stalls", [])) for g in got]
        worst = [g["max_s"] for g in got]  # a probe that said nothing: nan, whichever CPU
        self.result = {"max_s": float("nan") if any(w != w for w in worst) else max(worst),
                       "over_2ms": sum(g["over_2ms"] for g in got), "per_cpu": got,
                       "stalls": stalls, "per_cpu_stalls": per_cpu}
        return self.result


# A real-time run starts at a quiet moment of the machine. This 2-vCPU VM's host comes in
# waves: an idle SCHED_FIFO task sleeping 1 ms woke over 0.9 ms late 0 times in 10 s at one
# moment and 131 times minutes later with nothing of this project running, and in such a wave
# the loops' answers were charged 1-13 ms of CPU (the hypervisor's time is invisible to the
# guest: steal stood at 0.8 %), which the judgement rightly calls their own. So before a run
# the probes (one per CPU, as beside the runs) watch the machine for QUIET_WINDOW_S; a wake-up
# over QUIET_LATE_S on any CPU means a wave, and the run waits for the next quiet window, at
# most QUIET_WAIT_S in a whole session (then it runs as it is). Only the moment changes: the
# run is judged as before, and nothing of the code under test takes part in the probe.
QUIET_WINDOW_S = 0.8
QUIET_LATE_S = 1e-3
# A failed run's machine is looked at for longer (the rule below): one window of 0.8 s right
# after two runs in the host's waves (8 and 10 of their late commands charged CPU, "own",
# 2.7 ms stalls beside them) saw 0.80 and 0.89 ms and called the machine quiet (CI, 02:02
# 2026-12-25); the waves come and go in seconds.
AFTER_WINDOW_S = 2.4
# ... and for up to AFTER_LOOKS such windows, the first wave ending the look: 2.4 s right after
# a replay whose run was charged CPU in a wave read 0.82 ms, while the idle machine a minute
# later woke its probes late 407 times in 5 s (CI 35, 04:55 2026-12-25). Waves come and go
# within seconds; none can be a node's once every node has exited (nothing is left running:
# looked for before the first window and after the last).
AFTER_LOOKS = 3
QUIET_WAIT_S = float(os.environ.get("LVVA_QUIET_WAIT_S", "120"))
_quiet_waited = [0.0]


# how many real-time runs the current test has started (quiet_moment counts them): only a
# test that made at least one may be measured again after a wave (conftest.py)
realtime_runs = [0]

# The host's own count of the CPU time it took from this VM's vCPUs while they had work
# (/proc/stat, "steal"), over a test attempt's own real-time runs (see run_start), or those
# of the fixture set-up whose run it judges. Nothing inside the guest
# can raise it (a bug's spin, sleep or 20 MB write stalling in the kernel least of all), so
# it is a wave a bug cannot fake. On this VM (2026-12-25, 1 s and 5 s windows): the idle
# machine and a 40 s run of the rejoin tests on a quiet one 0-3 ms of steal a second (summed
# over the CPUs); in the waves 32-66 ms a second, an idle FIFO sleeper then waking late
# 74-163 times in 5 s. A span is a wave at STEAL_WAVE_S_PER_S or more, from STEAL_TICKS_MIN
# clock ticks on (the counter steps by one tick, 10 ms: 3 ticks are over 20 ms taken).
STEAL_WAVE_S_PER_S = 0.010
STEAL_TICKS_MIN = 3
# (monotonic s, steal s) at the start of the real-time run going on (None between runs),
# and the (span s, steal s) of the current attempt's runs before it: each run from its start
# (quiet_moment's end) to the next run's quiet wait, or the failure (a wave the wait sat out
# between two runs is not the runs': helper-45's H5). Cleared at each test's setup and each
# attempt (conftest.py: a leftover of the test before had excused a fixture's failure: H1).
run_start: list = [None]
run_spans: list = []


def host_steal_s() -> float:
    """The host's steal of every CPU of this machine so far, s (nan where unreadable)."""
    try:
        with open("/proc/stat") as f:
            return int(f.readline().split()[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def runs_begin() -> None:
    """A test's attempt (or a fixture's setup) starts: no run of its own yet."""
    run_start[0] = None
    run_spans.clear()


def runs_steal() -> list:
    """The (span s, steal s) of the current attempt's runs so far (see run_start)."""
    return [*run_spans, *([steal_since(run_start[0])] if run_start[0] is not None else [])]


def steal_since(start: tuple) -> tuple[float, float]:
    """(span s, steal s) from `start` (monotonic s, steal s) to now."""
    import time

    return time.monotonic() - start[0], host_steal_s() - start[1]


def steal_during(spans: list) -> dict:
    """The host's steal over (span s, steal s) pairs: {"span_s", "steal_s", "s_per_s",
    "wave"} (no wave without figures: an unreadable counter, a counter gone back, no span)."""
    import math

    span = sum(a for a, _ in spans)
    steal = sum(b for _, b in spans)
    ok = (math.isfinite(span) and math.isfinite(steal) and span > 0 and steal >= 0
          and all(b >= 0 for _, b in spans))
    rate = steal / span if ok else float("nan")
    return {"span_s": round(span, 3) if ok else None, "steal_s": round(steal, 3) if ok else None,
            "s_per_s": round(rate, 4) if ok else None, "wave": ok and is_steal_wave(steal, span)}


def is_steal_wave(steal_s: float, span_s: float) -> bool:
    """Whether `steal_s` of the host's steal over `span_s` of runs is a wave (see above)."""
    ticks = steal_s * os.sysconf("SC_CLK_TCK")
    return bool(span_s > 0 and steal_s / span_s >= STEAL_WAVE_S_PER_S
                and ticks >= STEAL_TICKS_MIN - 1e-6)


def machine_now(window_s: float = QUIET_WINDOW_S) -> dict:
    """The idle machine for `window_s`, nothing of this project's running: the worst
    wake-up of the probes (one per CPU) and whether that was a wave."""
    import time

    mon = StallMonitor()
    time.sleep(0.4)  # the probes' own start-up (imports) is not the machine's
    mon.start()
    time.sleep(window_s)
    got = mon.stop()
    worst = got["max_s"]
    return {"wave": not worst < QUIET_LATE_S,  # nan (a probe that said nothing): no quiet
            "worst_late_s": worst, "late_wakeups": len(got["stalls"])}


def machine_after(spans: list = ()) -> dict:
    """The machine of a failure: the host's steal over its runs (`spans`, see steal_during),
    and the idle machine right after it (machine_now for AFTER_WINDOW_S, up to AFTER_LOOKS
    times until one is a wave, none once the steal showed one), and what the test left
    running, looked for before the first window and after the last (a spinner that waited
    for the probes, spun in their window and exited before the look had passed: helper-43).
    `wave` is either's; `probe_wave` the idle probes' alone."""
    import math

    steal = steal_during(list(spans))
    before = lingering_nodes()
    looks = 0
    while looks < (1 if steal["wave"] else AFTER_LOOKS):
        looks += 1
        now = machine_now(AFTER_WINDOW_S)
        worst = now["worst_late_s"]
        # a probe that said nothing (nan: it died, or SCHED_FIFO was refused) is no wave
        # after a failure, though no quiet moment before a run (helper-45's H6)
        probe_wave = bool(now["wave"] and math.isfinite(worst) and now["late_wakeups"] > 0)
        if probe_wave:
            break
    return {**now, "probe_wave": probe_wave, "wave": bool(probe_wave or steal["wave"]),
            "steal": steal, "looks": looks,
            "lingering": sorted({*before, *lingering_nodes()})}


def fixture_key(fixturedef, cache_key: object) -> tuple:  # noqa: ANN001
    """One fixture's one set-up: its definition and its parameter (helper-45: the keys of
    (module, name) had given a parameter's run to the fixture's other parameters, H3)."""
    return (id(fixturedef), repr(cache_key))


def item_fixture_keys(item) -> list:  # noqa: ANN001
    """fixture_key of each fixture set up for a pytest item: the definition that ran (the
    closest; an overridden one's runs are not the item's: helper-45's H4), its parameter."""
    defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
    keys = []
    for name in getattr(item, "fixturenames", ()):
        if not defs.get(name):
            continue
        d = defs[name][-1]
        cached = getattr(d, "cached_result", None)
        if cached is not None:
            keys.append(fixture_key(d, cached[1]))
    return keys


# fixture_key -> the (span s, steal s) of its runs, for the fixture set-ups that made any
realtime_fixtures: dict = {}


def fixture_spans(item) -> list:  # noqa: ANN001
    """The (span s, steal s) of the real-time runs of an item's fixtures (the runs it judges
    when it made none of its own)."""
    return [span for k in item_fixture_keys(item) for span in realtime_fixtures.get(k, ())]


def wave_said(after: dict) -> str:
    """What a failure's machine showed, in words (the idle probes' and the host's steal)."""
    st = after.get("steal") or {}
    said = []
    if after.get("probe_wave", after.get("wave")):
        said.append(f"the idle machine right after it woke its probes up to "
                    f"{after['worst_late_s'] * 1e3:.1f} ms late ({after['late_wakeups']} "
                    f"listed in {AFTER_WINDOW_S} s, look {after.get('looks', 1)} of "
                    f"{AFTER_LOOKS})")
    if st.get("wave"):
        said.append(f"the host took {1e3 * st['steal_s']:.0f} ms of CPU from this VM in its "
                    f"{st['span_s']} s of real-time runs ({1e3 * st['s_per_s']:.0f} ms/s, a "
                    f"wave from {1e3 * STEAL_WAVE_S_PER_S:.0f} ms/s)")
    return " and ".join(said)


# set in a session that measures again (tools/measure_again.py): no second attempt inside it
MEASURED_AGAIN_ENV = "LVVA_MEASURED_AGAIN"


def quiet_moment() -> dict:
    """Wait for a quiet window of the machine (see QUIET_*), within what is left of the
    session's budget: {"quiet", "windows", "waited_s", "worst_late_s"} (a run's report can
    carry it, so a failure says what the machine was like just before). The host's steal
    counts from here for the run (run_start)."""
    import time

    realtime_runs[0] += 1
    if run_start[0] is not None:  # the run before ends where this one's wait begins
        run_spans.append(steal_since(run_start[0]))
        run_start[0] = None
    t0, windows = time.monotonic(), 0
    while True:
        now = machine_now()
        windows += 1
        quiet = not now["wave"]
        spent = time.monotonic() - t0
        if quiet or _quiet_waited[0] + spent >= QUIET_WAIT_S:
            break
    _quiet_waited[0] += spent
    run_start[0] = (time.monotonic(), host_steal_s())
    return {"quiet": quiet, "windows": windows, "waited_s": round(spent, 2),
            "worst_late_s": now["worst_late_s"]}


# A real-time test that failed is measured again when its runs fell in one of the host's
# waves: the host took CPU from this VM during them (its steal, steal_during), or the idle
# machine right after them (their processes ended) woke its probes late. What it measured
# then was the host's as much as the code's; no node of the project can raise the host's
# steal, nor make the machine wave once it has exited. Each new attempt starts at a quiet
# moment like the first and is judged as the first was, up to ATTEMPTS in all; a bug that
# shows in every run fails every one (tests/hil/test_realtime_bugs.py), and so does one that
# shows on a quiet machine (no steal, quiet probes), at once. A test measured again says so
# (its report's sections, each failure kept whole). Three, was two: in CI's real-time stage
# the host's waves came every few seconds for tens of minutes (CI 36, 2026-12-25: 11 of 77
# failed in them, and three new sessions after), so a second attempt met one as often as not.
ATTEMPTS = 3


def measure_again_after_a_wave(runtest):
    """`item.runtest` wrapped: again, up to ATTEMPTS in all, while it fails in a wave (see
    above)."""
    import functools

    @functools.wraps(runtest)
    def run() -> None:
        import sys

        import pytest

        item = getattr(runtest, "__self__", None)
        base = item.funcargs.get("tmp_path") if item is not None else None
        for attempt in range(1, ATTEMPTS + 1):
            realtime_runs[0] = 0
            runs_begin()
            try:
                return runtest()
            except (Exception, pytest.fail.Exception) as failed:  # an assertion, a rig's error
                if not realtime_runs[0] or isinstance(failed, pytest.xfail.Exception):
                    raise
                # this attempt's own runs only: a fixture's, made once, had excused every
                # attempt of the test's own quiet runs (helper-45's H2)
                after = machine_after(runs_steal())
                if item is not None:  # for the failure's record (failure_record)
                    item._lvva_realtime, item._lvva_after = True, after
                if (not after["wave"] or after["lingering"] or attempt == ATTEMPTS
                        or os.environ.get(MEASURED_AGAIN_ENV)):
                    raise
                wave = wave_said(after)
                whole = f"{type(failed).__name__}: {failed}"
                why = f"measured again: attempt {attempt} failed ({whole}) and {wave}"
                if item is not None:  # the report keeps each failure whole
                    item.add_report_section("call", f"measured again ({attempt})", why)
                    if base is not None:  # a fresh folder: the rigs make theirs inside
                        again = base / f"measured-again-{attempt}"
                        again.mkdir()
                        item.funcargs["tmp_path"] = again
                print(f"lvvactl tests: measured again: attempt {attempt} failed "
                      f"({whole[:2000]}{' …' if len(whole) > 2000 else ''}) and {wave}",
                      file=sys.stderr, flush=True)
    return run


# A later pass (.ci/run, tools/measure_again.py) may measure once more, in a new session
# minutes on, a real-time test whose last failure fell in a wave: the host's waves come in
# spells of minutes, and a test whose run is a module fixture's (made once for its tests)
# cannot be measured again inside the session. What that pass needs is written here, one
# JSON line per failed test or collector, when LVVA_FAILURES_FILE names a file: every
# failure, so the pass can tell that each was a real-time one in a wave (else it measures
# nothing again and the stage's failure stands).
FAILURES_FILE_ENV = "LVVA_FAILURES_FILE"


def adopt_orphans() -> bool:
    """Make this session the reaper of its orphans (Linux PR_SET_CHILD_SUBREAPER): whatever a
    test forks and abandons (a daemon, a double fork) stays this session's descendant, where
    lingering_nodes finds it. False where the kernel refuses."""
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def lingering_nodes() -> list[int]:
    """This session's descendants still alive, whenever they started (a daemon a bug forked in
    an earlier test, and spins only now, counts: helper-43): a process a test left running (a
    node, or what a bug forked off: a spinner, a writer) can make the idle machine look like a
    wave, so a failure with one left is never measured again (adopt_orphans keeps the
    abandoned ones in the tree). A process whose leader has exited while a thread of it runs
    on is alive (its leader shows as a zombie with no command line). What else runs on the
    machine is the machine's, which the probes measure."""
    procs = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        procs[int(d)] = (fields[0], int(fields[1]))  # state, parent
    me = os.getpid()

    def mine(pid: int) -> bool:
        seen = set()
        while pid in procs and pid not in seen:
            if pid == me:
                return True
            seen.add(pid)
            pid = procs[pid][1]
        return False

    def alive(pid: int, state: str) -> bool:
        if state not in ("Z", "X"):
            return True
        try:  # a zombie leader: any of its threads still running
            for t in os.listdir(f"/proc/{pid}/task"):
                with open(f"/proc/{pid}/task/{t}/stat") as f:
                    if f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X"):
                        return True
        except (OSError, IndexError):
            pass
        return False

    return sorted(pid for pid, (state, _) in procs.items()
                  if pid != me and mine(pid) and alive(pid, state))


def failure_record(nodeid: str, realtime: bool, after: dict | None,
                   spans: list = ()) -> dict:
    """One failed test as the later pass reads it (see FAILURES_FILE_ENV): `wave` only for a
    test that made a real-time run whose last failure fell in a wave (machine_after over its
    runs' `spans`) with none of the project's processes left running."""
    rec = {"nodeid": nodeid, "realtime": realtime, "wave": False}
    if realtime:
        after = after if after is not None else machine_after(spans)
        rec.update(after=after, lingering=after["lingering"],
                   wave=bool(after["wave"]) and not after["lingering"])
    return rec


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


def commands_on_time(plant_report: dict, rises, dt: float = 1e-3, before_s: float = 0.010,
                     after_s: float = 0.012):
    """Which openings had every command on time over [rise - before_s, rise + after_s] (the
    rise and its settling, `rises` the times the valve crossed half its lift): none missed,
    none late (a late one is replaced by the last, as a drive does, and moves the peak by up
    to 10 %), as the plant's report lists them (`missed_command_ticks`, `late_command_ticks`,
    ticks of `dt`)."""
    import numpy as np

    bad = dt * np.array(plant_report["missed_command_ticks"]
                        + plant_report["late_command_ticks"], float)
    return np.array([not np.any((bad >= t - before_s) & (bad <= t + after_s)) for t in rises],
                    bool)
