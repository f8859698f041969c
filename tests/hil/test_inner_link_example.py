"""The inner link without lvvactl: `examples/inner_link/controller.py` (python-can and cantools
from the shipped DBC only) closes the loop on `lvvactl plant`, in lockstep and in real time.

Processes on udp_multicast: needs multicast on lo (`tools/netns-run.sh`, as `.ci/run` does)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import commands_on_time, fifo_args, need_multicast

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


def _run(tmp_path: Path, realtime: bool, seconds: float) -> tuple[dict, dict]:
    rt = ["--realtime", *fifo_args()] if realtime else []
    plant = subprocess.Popen(
        [sys.executable, "-m", "lvvactl.cli", "plant", *rt, "--bus", BUS, "--scenario",
         "exhaust-1khz", "--no-sequencer", "--duration", str(seconds), "--trace", "t.npz",
         "--json"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # in real time the example answers under SCHED_FIFO above the plant, as lvvactl's
    # controller does (a loop time-sliced away for milliseconds misses its commands)
    chrt = ["chrt", "-f", "60"] if realtime and fifo_args() else []
    ctrl = subprocess.run([*chrt, sys.executable, str(EXAMPLE), "--bus", BUS, "--node", "2",
                           "--lift-m", str(LIFT_M), "--timeout-s", "60"],
                          capture_output=True, text=True, timeout=120)
    out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    assert ctrl.returncode == 0, ctrl.stderr
    return json.loads(out), load_traces(tmp_path / "t.npz")["exhaust"]


def _cycles(tr: dict) -> list[np.ndarray]:
    t, x = tr["t"], tr["x"]
    return [x[(t >= k * 0.1) & (t < (k + 1) * 0.1)] for k in range(int(np.round(t[-1] / 0.1)))]


def test_lockstep_the_example_opens_and_closes_the_valve(tmp_path):
    report, tr = _run(tmp_path, realtime=False, seconds=0.3)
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


def test_realtime_the_example_keeps_up(tmp_path):
    for attempt in range(ATTEMPTS):  # each a new measurement, its own folder
        folder = tmp_path / f"run{attempt}"
        folder.mkdir()
        report, tr = _run(folder, realtime=True, seconds=1.0)
        rises = _rises(tr)
        assert len(rises) == len(_cycles(tr)) == 10, rises  # it opened every cycle
        ok = _on_time(report, rises)
        if ok.sum() >= ON_TIME_MIN:
            break
    else:
        pytest.fail(f"a command came late in {10 - ok.sum()} of 10 rises in each of "
                    f"{ATTEMPTS} runs: the machine kept the example from answering on time")
    t, x = tr["t"], tr["x"]
    peaks = np.array([x[(t >= a) & (t < a + RISE_SPAN_S[1])].max() for a in rises])
    # with every command of its rise on time an opening is the lockstep one: its lift as there
    assert peaks[ok] == pytest.approx(LIFT_M, rel=0.03), (peaks, ok)
    assert all(c[-1] < 1e-4 for c in _cycles(tr))  # seated again before the next cycle
    assert report["counters"]["missed"] / report["ticks"] < 0.05, report["counters"]
