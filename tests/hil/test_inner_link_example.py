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
from support import fifo_args, need_multicast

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


def test_realtime_the_example_keeps_up(tmp_path):
    report, tr = _run(tmp_path, realtime=True, seconds=1.0)
    cycles = _cycles(tr)
    assert len(cycles) == 10
    opened = [x.max() for x in cycles]
    # in real time a late command is replaced by the last one: lift within 10 %, every cycle
    assert min(opened) > 0.9 * LIFT_M and max(opened) < 1.1 * LIFT_M, opened
    assert all(x[-1] < 1e-4 for x in cycles)
    assert report["counters"]["missed"] / report["ticks"] < 0.05, report["counters"]
