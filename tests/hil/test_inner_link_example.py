"""The inner link without lvvactl: `examples/inner_link/controller.py` (python-can and cantools
from the shipped DBC only) closes the loop on `lvvactl plant`, in lockstep and in real time.

Processes on udp_multicast: needs multicast on lo (`tools/netns-run.sh`, as `.ci/run` does)."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from support import commands_on_time, fifo_args, need_multicast, quiet_moment

from lvvactl.hil.trace import load_traces

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "inner_link" / "controller.py"
GROUP = "239.74.163.7"
BUS = f"udp_multicast:{GROUP}"
LIFT_M = 0.005  # not the scenario's 6.24 mm: the example's own target


@pytest.fixture(autouse=True)
def _multicast():
    need_multicast(GROUP)


def test_the_example_imports_nothing_of_lvvactl():
    tree = ast.parse(EXAMPLE.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom) and n.module}
    assert "lvvactl" not in names and {"can", "cantools"} <= names


def _run(tmp_path: Path, realtime: bool, seconds: float, freeze_s: float = 0.0,
         freeze_at: int | None = None) -> tuple[dict, dict, str]:
    """The plant and the example on one bus; `freeze_s` > 0: the example is stopped
    (SIGSTOP) for that long once the valve is half open on its first rise, as the machine
    holding it would, then continued. Returns the plant's report, its trace and the
    example's stderr."""
    if realtime:
        quiet_moment()  # at a quiet moment of the machine (support.py)
    rt = ["--realtime", *fifo_args()] if realtime else []
    plant = subprocess.Popen(
        [sys.executable, "-m", "lvvactl.cli", "plant", *rt, "--bus", BUS, "--scenario",
         "exhaust-1khz", "--no-sequencer", "--duration", str(seconds), "--trace", "t.npz",
         "--json"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # in real time the example answers under SCHED_FIFO above the plant, as lvvactl's
    # controller does (a loop time-sliced away for milliseconds misses its commands)
    chrt = ["chrt", "-f", "60"] if realtime and fifo_args() else []
    watch = _Freezer(freeze_s, freeze_at) if freeze_s > 0 else None
    ctrl = subprocess.Popen([*chrt, sys.executable, str(EXAMPLE), "--bus", BUS, "--node", "2",
                             "--lift-m", str(LIFT_M), "--timeout-s", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if watch is not None:
        watch.start(ctrl.pid)
    _, ctrl_err = ctrl.communicate(timeout=120)
    out, err = plant.communicate(timeout=120)
    if watch is not None:
        watch.join()
    assert plant.returncode == 0, err
    assert ctrl.returncode == 0, ctrl_err
    return json.loads(out), load_traces(tmp_path / "t.npz")["exhaust"], ctrl_err


class _Freezer:
    """Listens on the bus as any node may and stops the example's process for `seconds` when
    the drive's feedback first shows the valve past half its lift, or (`at_tick`) at that
    tick of the plant's."""

    def __init__(self, seconds: float, at_tick: int | None = None):
        self.seconds, self.at_tick, self.frozen_at_counts = seconds, at_tick, None
        db = cantools.database.load_file(ROOT / "src" / "lvvactl" / "protocol" / "lvva.dbc")
        self.fb = db.get_message_by_name("DRIVE_FEEDBACK_2")
        self.bus = can.Bus(interface="udp_multicast", channel=GROUP, receive_own_messages=False)
        self.thread: threading.Thread | None = None

    def start(self, pid: int) -> None:
        self.thread = threading.Thread(target=self._watch, args=(pid,), daemon=True)
        self.thread.start()

    def _watch(self, pid: int) -> None:
        deadline = time.monotonic() + 60.0
        try:
            while time.monotonic() < deadline:
                msg = self.bus.recv(0.1)
                if msg is None or msg.arbitration_id != self.fb.frame_id:
                    continue
                f = self.fb.decode(msg.data)
                counts = f["encoder_counts"]
                if (f["seq"] == self.at_tick if self.at_tick is not None
                        else counts > 0.5 * LIFT_M / 1e-6):
                    os.kill(pid, signal.SIGSTOP)
                    time.sleep(self.seconds)
                    os.kill(pid, signal.SIGCONT)
                    self.frozen_at_counts = counts
                    return
        finally:
            self.bus.shutdown()

    def join(self) -> None:
        assert self.thread is not None
        self.thread.join(timeout=10)


def _cycles(tr: dict) -> list[np.ndarray]:
    t, x = tr["t"], tr["x"]
    return [x[(t >= k * 0.1) & (t < (k + 1) * 0.1)] for k in range(int(np.round(t[-1] / 0.1)))]


def test_lockstep_the_example_opens_and_closes_the_valve(tmp_path):
    report, tr, _ = _run(tmp_path, realtime=False, seconds=0.3)
    counters = report["counters"]
    assert counters["missed"] == 0 and counters["late"] == 0  # every tick had its command
    for x in _cycles(tr):
        assert x.max() == pytest.approx(LIFT_M, rel=0.03)  # measured by the plant's trace
        assert x[-1] < 5e-5  # seated again before the next cycle
    assert tr["i"].max() <= 15.0 + 1e-9  # the drive's saturation


ON_TIME_MIN = 5  # cycles of 10 whose rise had every command on time, or measure again
ATTEMPTS = 3
RISE_SPAN_S = (0.010, 0.012)  # before and after the valve crosses half its lift: its rise,
# then its settling, the span whose peak is compared (as in test_python_can_tools.py)


def _rises(tr: dict) -> np.ndarray:
    """Each cycle's time the valve crosses half its lift, rising."""
    x, t = tr["x"], tr["t"]
    return t[1:][(x[1:] > 0.5 * LIFT_M) & (x[:-1] <= 0.5 * LIFT_M)]


def _on_time(report: dict, rises: np.ndarray) -> np.ndarray:
    """Openings whose rise had every command on time (a stall of the shared machine moved one
    peak 14 % at CI, load average 1.1): those are the lockstep run, tick for tick."""
    return commands_on_time(report, rises, 1e-3, *RISE_SPAN_S)


def _trips_at_the_machine(report: dict) -> int:
    """The drive guard's trips in a real-time run, each checked to have a cause outside the
    loop: commands missing or late in the ticks before it (the example held by the machine)
    or the plant's own process held ("stall"). A trip with neither is a bug, not the machine:
    the test fails on it."""
    guard = report["drive_guard"]["exhaust"]
    bad = set(report["missed_command_ticks"]) | set(report["late_command_ticks"])
    for trip in guard["first_trips"]:
        near = bad & set(range(trip["tick"] - guard["watchdog_ticks"] - 1, trip["tick"] + 1))
        assert trip["reason"] == "stall" or near, (trip, sorted(bad)[:20])
    return guard["trips"]


def test_realtime_the_example_keeps_up(tmp_path):
    why = []
    for attempt in range(ATTEMPTS):  # each a new measurement, its own folder
        folder = tmp_path / f"run{attempt}"
        folder.mkdir()
        report, tr, _ = _run(folder, realtime=True, seconds=1.0)
        if _trips_at_the_machine(report):
            # held by the machine past the drive's 2 ms watchdog (one CI run: the valve closed
            # by the guard at 0.5 s): its openings are not the lockstep ones; the safe close
            # and the example's way back are test_realtime_a_frozen_example_... 's
            why.append(f"the drive guard tripped {report['drive_guard']['exhaust']['trips']}x")
            continue
        rises = _rises(tr)
        assert len(rises) == len(_cycles(tr)) == 10, rises  # it opened every cycle
        ok = _on_time(report, rises)
        if ok.sum() >= ON_TIME_MIN:
            break
        why.append(f"a command came late in {10 - ok.sum()} of 10 rises")
    else:
        pytest.fail(f"in each of {ATTEMPTS} runs the machine kept the example from answering "
                    f"on time: {'; '.join(why)}")
    t, x = tr["t"], tr["x"]
    peaks = np.array([x[(t >= a) & (t < a + RISE_SPAN_S[1])].max() for a in rises])
    # with every command of its rise on time an opening is the lockstep one: its lift as there
    assert peaks[ok] == pytest.approx(LIFT_M, rel=0.03), (peaks, ok)
    assert all(c[-1] < 1e-4 for c in _cycles(tr))  # seated again before the next cycle
    assert report["counters"]["missed"] / report["ticks"] < 0.05, report["counters"]


FREEZE_S = 0.02  # ten times the drive's watchdog: the guard must take the valve


def _machine_trips_besides(report: dict, first: int, last: int) -> list[dict]:
    """The drive guard's trips outside ticks [first, last] (the freeze the test made), each
    checked by `_trips_at_the_machine` to have a cause outside the loop: the machine held a
    process there too, and the cycles after it are not the freeze's to judge."""
    _trips_at_the_machine(report)
    trips = report["drive_guard"]["exhaust"]["first_trips"]
    return [t for t in trips if not first <= t["tick"] <= last]


def test_realtime_a_frozen_example_loses_the_valve_safely_and_gets_it_back(tmp_path):
    """The example held 20 ms mid-rise (SIGSTOP, as a stalled machine would): the drive's guard
    closes the valve without going past its lift, the example sees the fault, resets it with the
    valve seated, and opens again from the next cycle on. The safety is judged on every run;
    the openings after it on a run where the machine held nothing else past the watchdog (a
    CI run; 6 of 12 seated freezes here in a noisy hour had 3-15 trips, each at missed commands),
    else it is measured again, at most ATTEMPTS times."""
    why = []
    for attempt in range(ATTEMPTS):
        folder = tmp_path / f"run{attempt}"
        folder.mkdir()
        report, tr, err = _run(folder, realtime=True, seconds=1.0, freeze_s=FREEZE_S)
        guard = report["drive_guard"]["exhaust"]
        assert guard["trips"] >= 1 and guard["first_trips"][0]["reason"] in ("watchdog",
                                                                              "approach")
        assert guard["handbacks"] == guard["trips"] and not guard["tripped"], guard
        assert _trips_at_the_machine(report) >= 1  # the freeze is seen as the commands missing
        assert f"{guard['trips']} drive faults reset" in err, err
        x = tr["x"]
        trip_tick = guard["first_trips"][0]["tick"]
        # the guard brakes from mid-rise: the valve never goes past the lift it was rising to
        assert x.max() < LIFT_M + 0.5e-3, x.max()
        assert all(c[-1] < 1e-4 for c in _cycles(tr))  # seated again at the end of each cycle
        others = _machine_trips_besides(report, trip_tick, trip_tick + round(FREEZE_S * 1e3))
        if others:
            why.append(f"{len(others)} more trips at {[t['tick'] for t in others][:6]}")
            continue
        # it opens again: every cycle after the one it was frozen in rises past half its lift
        rises = _rises(tr)
        later = [k for k in range(int(trip_tick * 1e-3 / 0.1) + 1, 10)]
        assert later and all(np.any((rises >= k * 0.1) & (rises < (k + 1) * 0.1))
                             for k in later), (trip_tick, rises)
        return
    pytest.fail(f"in each of {ATTEMPTS} runs the machine held the example past the drive's "
                f"watchdog besides the freeze: {'; '.join(why)}")


@pytest.mark.parametrize("held_s", [0.012, 0.03])
def test_realtime_an_example_frozen_while_seated_opens_again_with_the_next_cycle(tmp_path,
                                                                              held_s):
    """The example held (SIGSTOP) while its valve is seated, 5 ms before an opening, for 12 or
    30 ms: it wakes mid-rise of its profile with the valve still seated. It answers the
    newest feedback only, sees the ticks it missed, and waits for the next cycle: the valve
    never goes past its lift. Before (outside attack, helper-39, 9 of 36 freezes): it worked
    through the stale feedback, its loop wound to the reference of now, and it drove the
    valve at 15 A into its stop (7.1-9.9 mm against 5 mm). Not every freeze ran away (6 runs
    here passed before the fix): the deterministic check of the same is
    test_the_example_answers_the_newest_feedback_and_after_missed_ticks_waits_a_cycle.
    Safety judged on every run, the later openings as in the test above."""
    why = []
    for attempt in range(ATTEMPTS):
        folder = tmp_path / f"run{attempt}"
        folder.mkdir()
        report, tr, err = _run(folder, realtime=True, seconds=1.0, freeze_s=held_s,
                               freeze_at=305)
        x = tr["x"]
        assert x.max() < LIFT_M + 0.5e-3, x.max()
        guard = report["drive_guard"]["exhaust"]
        assert guard["by_reason"]["stop"] == 0, guard  # the drive's last resort never needed
        assert "stalls rejoined" in err or guard["trips"] >= 1, err  # it saw the stall
        assert all(c[-1] < 1e-4 for c in _cycles(tr))
        others = _machine_trips_besides(report, 305, 305 + round(held_s * 1e3) + 5)
        if others:
            why.append(f"{len(others)} more trips at {[t['tick'] for t in others][:6]}")
            continue
        rises = _rises(tr)
        assert all(np.any((rises >= k * 0.1) & (rises < (k + 1) * 0.1)) for k in range(5, 10)), \
            rises  # every cycle after opened
        return
    pytest.fail(f"in each of {ATTEMPTS} runs the machine held the example past the drive's "
                f"watchdog besides the freeze: {'; '.join(why)}")


def test_the_example_answers_the_newest_feedback_and_after_missed_ticks_waits_a_cycle():
    """A scripted drive (python-can and the DBC, as the example itself): feedback with the
    valve seated, one frame a tick, each answered before the next; at tick 305 (5 ms before
    the cycle's opening) it skips to tick 335, mid-rise of the example's profile, as the ticks
    of a freeze do, with the skipped ticks' frames left waiting on the bus as a frozen
    process finds them. The example answers only the newest, and holds the seated valve for
    the rest of that cycle (no opening current) before opening as usual in the next.
    Before (outside attack, helper-39): after a freeze it worked through the stale frames
    and answered mid-rise with its loop wound to the profile: 15 A from the seat."""
    db = cantools.database.load_file(ROOT / "src" / "lvvactl" / "protocol" / "lvva.dbc")
    fb, cmd = db.get_message_by_name("DRIVE_FEEDBACK_2"), db.get_message_by_name(
        "CURRENT_COMMAND_2")
    beat, stop = db.get_message_by_name("HEARTBEAT_CTRL_2"), db.get_message_by_name(
        "HEARTBEAT_DRIVE_2")
    with can.Bus(interface="udp_multicast", channel=GROUP, receive_own_messages=False) as bus:
        ctrl = subprocess.Popen([sys.executable, str(EXAMPLE), "--bus", BUS, "--node", "2",
                                 "--lift-m", str(LIFT_M), "--timeout-s", "20"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end:  # its heartbeat: it is listening
                m = bus.recv(0.5)
                if m is not None and m.arbitration_id == beat.frame_id:
                    break

            def feedback(k: int) -> can.Message:
                return can.Message(arbitration_id=fb.frame_id, is_extended_id=False, data=fb.encode(
                    {"seq": k, "encoder_counts": 0, "current_measured": 0.0,
                     "status_enabled": 1, "status_current_limited": 0,
                     "status_voltage_limited": 0, "status_fault": 0,
                     "status_timeout_disabled": 0}))

            answers: dict[int, float] = {}
            k = 0
            while k < 500:
                if k == 305:  # a freeze: the example stopped while the ticks go on
                    os.kill(ctrl.pid, signal.SIGSTOP)
                    for j in range(305, 335):
                        bus.send(feedback(j))
                    k = 335
                    bus.send(feedback(k))
                    time.sleep(0.05)  # (the datagrams in its socket before it runs again)
                    os.kill(ctrl.pid, signal.SIGCONT)
                else:
                    bus.send(feedback(k))
                t_wait = time.monotonic() + 2.0
                while time.monotonic() < t_wait:
                    m = bus.recv(0.5)
                    if m is not None and m.arbitration_id == cmd.frame_id:
                        c = cmd.decode(m.data)
                        answers[c["seq"]] = c["current_command"]
                        if c["seq"] == k:
                            break
                k += 1
            bus.send(can.Message(arbitration_id=stop.frame_id, is_extended_id=False,
                                 data=stop.encode({"nmt_state": 4})))
            _, err = ctrl.communicate(timeout=20)
        finally:
            if ctrl.poll() is None:
                ctrl.kill()
    assert "1 stalls rejoined" in err, err
    # before the gap its openings push: e.g. cycle 2's rise from the seat
    assert max(answers[j] for j in range(210, 226)) > 1.0, answers
    # the stale frames are not answered (only the newest of them, if any)
    assert sum(j in answers for j in range(305, 335)) <= 1, sorted(answers)[:50]
    # after it: the seated valve held for the rest of the cycle, no opening current
    assert max(answers[j] for j in range(335, 400)) < 0.5, [answers[j] for j in range(335, 345)]
    # and the next cycle opens as before
    assert max(answers[j] for j in range(410, 426)) > 1.0
