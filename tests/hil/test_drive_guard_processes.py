"""The drive's own safety with real processes and real signals (issue 18's measurements: a
controller killed, SIGSTOPped 0.1/0.5/2 s or restarted mid-rise gave 9.6-9.9 mm against a
6.24 mm lift; a plant SIGSTOPped 0.1-0.5 s closed 6.6 mm in 6 ms and landed at 0.59 m/s).

Three nodes on udp_multicast in real time (the exhaust at 1 kHz, opening at 10 ms of every
100 ms); the victim is signalled at a chosen phase of the cycle, measured afterwards on the one
clock every process shares (perf_counter: the plant's report gives its clock's start). The
bounds: largest lift at most the commanded one + 0.5 mm, every seating after the signal at
most the tuner's seating-velocity limit, and, when the victim comes back, the LEG opening to
its lift again. Needs multicast on lo (tools/netns-run.sh; CI's netns stage).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import fifo_args, need_multicast, quiet_moment, with_priority

from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.trace import load_traces
from lvvactl.tuning.constraints import Constraints

GROUP = "239.74.163.2"
BUS = f"udp_multicast:{GROUP}"
SCENARIO = "exhaust-1khz"
LIFT = next(ev.lift_m for ev in load_scenario(SCENARIO).sequence.events)
SEAT_V_MAX = Constraints().max_seating_velocity_m_per_s
# where in each 100 ms cycle (the opening starts at 10 ms, rises for 16, holds for 24, closes
# in ~16): the aim, and the window the signal must fall in for the run to count
PHASES_S = {"rise": (0.018, 0.012, 0.025), "hold": (0.038, 0.028, 0.048),
            "close": (0.057, 0.052, 0.064), "seated": (0.085, 0.072, 0.098)}
ATTEMPTS = 3  # a signal the machine delayed out of its phase is sent again in a new run


@pytest.fixture(autouse=True)
def _multicast():
    need_multicast(GROUP)


def _start(name: str, args: list[str], cwd: Path) -> tuple[subprocess.Popen, Path, Path]:
    """A node under SCHED_FIFO where the machine grants it (the real-time setup: under the
    default scheduler this shared machine holds a loop for milliseconds, and the drive's
    watchdog, doing its job, closes the valve every time)."""
    out, err = cwd / f"{name}.json", cwd / f"{name}.err"
    args = with_priority([*args, *fifo_args()])
    p = subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *args, "--bus", BUS,
                          "--scenario", SCENARIO, "--realtime", "--json"], cwd=cwd,
                         stdout=out.open("w"), stderr=err.open("w"))
    return p, out, err


def _wait_text(p: subprocess.Popen, err: Path, text: str, seconds: float = 90.0) -> None:
    t_end = time.monotonic() + seconds
    while text not in err.read_text():
        assert p.poll() is None, err.read_text()
        assert time.monotonic() < t_end, f"no {text!r} in {seconds} s: {err.read_text()}"
        time.sleep(0.002)


def _seatings(trace: Path, after_s: float) -> np.ndarray:
    """The velocity of every seating after `after_s` (the plant captures it at contact)."""
    tr = load_traces(trace)["exhaust"]
    t, n, v = tr["t"], tr["seatings"], tr["seat_v"]
    new = np.flatnonzero(np.diff(n) > 0) + 1
    return np.abs(v[new][t[new] > after_s])


def _cycle_peaks(trace: Path) -> np.ndarray:
    tr = load_traces(trace)["exhaust"]
    t, x = tr["t"], tr["x"]
    return np.array([x[(t >= c) & (t < c + 0.1)].max() for c in np.arange(0, t[-1] - 0.1, 0.1)])


def _run(tmp_path: Path, victim: str, phase: str, action: str, seconds: float = 1.2) -> dict:
    """The LEG for `seconds`; at the given phase of its 4th cycle the victim is killed (kill
    -9), held (SIGSTOP for `action` seconds, then SIGCONT), or killed and started again."""
    quiet_moment()  # at a quiet moment of the machine (support.py)
    ctrl = _start("controller", ["controller"], tmp_path)
    seq = _start("sequence", ["sequence", "--repeat"], tmp_path)
    plant = _start("plant", ["plant", "--duration", str(seconds), "--trace", "trace.npz",
                             "--record-every", "15"], tmp_path)
    nodes = {"controller": ctrl, "sequence": seq, "plant": plant}
    try:
        _wait_text(plant[0], plant[2], "running")
        # the plant says "running" 10 ms before its clock's tick 0 (node_loops.run_plant)
        t_run = time.perf_counter() + 0.01
        target = t_run + 0.3 + PHASES_S[phase][0]
        while time.perf_counter() < target:
            time.sleep(0.0005)
        p = nodes[victim][0]
        t_signal = time.perf_counter()
        if action == "kill":
            p.send_signal(signal.SIGKILL)
        elif action == "restart":
            p.send_signal(signal.SIGKILL)
            p.wait()
            nodes[victim] = _start(f"{victim}2", ["controller"], tmp_path)
        else:
            p.send_signal(signal.SIGSTOP)
            time.sleep(float(action))
            p.send_signal(signal.SIGCONT)
        code = plant[0].wait(60)
        summary = json.loads(plant[1].read_text())
    finally:
        for q, _, _ in nodes.values():
            if q.poll() is None:
                q.send_signal(signal.SIGTERM)
                try:
                    q.wait(10)
                except subprocess.TimeoutExpired:
                    q.kill()
    t0 = summary["realtime"]["span_s"][0]
    return {"code": code, "summary": summary, "signal_s": t_signal - t0,
            "trace": tmp_path / "trace.npz", "err": plant[2].read_text()}


def _run_at(tmp_path: Path, victim: str, phase: str, action: str, seconds: float = 1.2) -> dict:
    """`_run`, again (in a fresh folder) while the signal missed its phase's window."""
    for k in range(ATTEMPTS):
        where = tmp_path / f"run{k}"
        where.mkdir()
        r = _run(where, victim, phase, action, seconds)
        _, lo, hi = PHASES_S[phase]
        if lo <= r["signal_s"] - 0.3 <= hi:
            return r
    raise AssertionError(f"the {action} of the {victim} missed the {phase} window "
                         f"{ATTEMPTS} times (last at {r['signal_s'] - 0.3:.4f} s of its cycle)")


def _judge(r: dict) -> None:
    s = r["summary"]
    assert r["code"] == 0, r["err"]
    assert s["lift_max_m"]["exhaust"] <= LIFT + 0.5e-3, s["lift_max_m"]
    seat = _seatings(r["trace"], r["signal_s"])  # none if it was seated already
    assert seat.max(initial=0.0) <= SEAT_V_MAX, (seat, r["signal_s"])
    assert load_traces(r["trace"])["exhaust"]["x"][-1] <= 2e-5  # on its seat at the end


@pytest.mark.slow
@pytest.mark.parametrize("phase", ["rise", "hold", "close", "seated"])
def test_a_controller_killed_at_any_phase_leaves_the_valve_closed_softly(tmp_path, phase):
    r = _run_at(tmp_path, "controller", phase, "kill")
    _judge(r)
    g = r["summary"]["drive_guard"]["exhaust"]
    tr = load_traces(r["trace"])["exhaust"]
    k = min(np.searchsorted(tr["t"], r["signal_s"]), len(tr["t"]) - 1)
    if tr["x"][k] > 2e-5:  # off its seat when the loop died: the drive took over for good
        # still tripped at the end: a handback needs a fault reset from a controller, so the
        # drive has had the valve since a trip after the kill, or since one the machine made
        # just before it (CI once killed during a watchdog trip 16 ms old: no trip after)
        assert g["tripped"] and g["trips"] >= 1, (g, r["signal_s"])
        assert _seatings(r["trace"], r["signal_s"]).size  # and landed it
    # on its seat (or a trip the machine made had closed this opening already), the drive
    # holds it where it rests, for as long as it takes: the bounds of _judge are the test


@pytest.mark.slow
@pytest.mark.parametrize("held_s", ["0.1", "0.5"])
def test_a_controller_stopped_mid_rise_comes_back_and_the_leg_goes_on(tmp_path, held_s):
    # 2 s: after a 0.5 s stop the controller reads its backlog and the sequencer's reset
    # hands the valve back; the last two cycles are then well after it (in 1.2 s, at load,
    # the first of them had come before the LEG was back)
    r = _run_at(tmp_path, "controller", "rise", held_s, seconds=2.0)
    _judge(r)
    g = r["summary"]["drive_guard"]["exhaust"]
    assert g["trips"] >= 1 and g["handbacks"] >= 1
    assert _cycle_peaks(r["trace"])[-2:] == pytest.approx([LIFT] * 2, rel=0.05)


@pytest.mark.slow
def test_a_controller_restarted_mid_rise_rejoins(tmp_path):
    r = _run_at(tmp_path, "controller", "rise", "restart", seconds=10.0)  # a new process: 3-6 s
    _judge(r)
    assert r["summary"]["drive_guard"]["exhaust"]["handbacks"] >= 1
    assert _cycle_peaks(r["trace"])[-2:] == pytest.approx([LIFT] * 2, rel=0.05)


@pytest.mark.slow
def test_a_plant_stopped_mid_rise_hands_the_valve_to_its_drive(tmp_path):
    r = _run_at(tmp_path, "plant", "rise", "0.2")
    _judge(r)
    g = r["summary"]["drive_guard"]["exhaust"]
    assert g["by_reason"]["stall"] >= 1 and g["handbacks"] >= 1
    assert _cycle_peaks(r["trace"])[-2:] == pytest.approx([LIFT] * 2, rel=0.05)

