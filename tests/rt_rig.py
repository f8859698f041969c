"""The real-time rig the cross-process tests share: the LEG's nodes as processes on
udp_multicast under SCHED_FIFO, an idle probe per CPU beside them, and the judgement of a run
on both witnesses (hil/stalls.py: the loops' own time, the probes)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import IN_CI, StallMonitor, quiet_moment, with_priority

from lvvactl.controller.gains import load_gains
from lvvactl.hil.bus import multicast_on_loopback
from lvvactl.hil.stalls import OwnTime, attribute
from lvvactl.hil.trace import load_traces

GROUP = "239.74.163.2"
BUS = f"udp_multicast:{GROUP}"
SCENARIO = "exhaust-1khz"
DT_S = 1e-3  # the scenario's control period
FB_TIMEOUT_S = load_gains(SCENARIO).feedback_timeout_s


def premise(ok: bool, reason: str) -> None:
    if not ok:
        if IN_CI:
            pytest.fail(f"CI: {reason}")
        pytest.skip(reason)


def multicast() -> None:
    premise(multicast_on_loopback(GROUP),
            "multicast does not route via lo: run under tools/netns-run.sh")


def realtime_args() -> list[str]:
    """The nodes' real-time flags, where SCHED_FIFO is granted (else skip; CI: fail)."""
    try:
        ok = subprocess.run(["chrt", "-f", "1", "true"], capture_output=True).returncode == 0
    except OSError:
        ok = False
    premise(ok, "SCHED_FIFO refused here (needs root or CAP_SYS_NICE): real time on a "
            "shared machine does not hold without it")
    return ["--realtime", "--rt-priority", "50"]


def lvvactl(*args: str, cwd: Path, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *with_priority(list(args))],
                            cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_line(p: subprocess.Popen, text: str, seconds: float = 300.0) -> None:
    """Read the process's stderr until a line with `text` (it says when it starts running).
    300 s: a cold cache compiles every kernel before a node says it is ready (over 60 s at a
    load average of 5: the first run on a fresh clone timed out here at 60 s)."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        line = p.stderr.readline()
        if text in line:
            return
        assert line or p.poll() is None, "process ended before it started running"
    raise AssertionError(f"no '{text}' within {seconds} s")


def leg_run(tmp_path: Path, name: str, rt: list[str], duration: float,
         sequencer: list[str] | None, started=None, controller_env: dict | None = None,
         plant_env: dict | None = None) -> dict:
    """One real-time run: controller (its environment `controller_env`), (sequencer), plant
    (`plant_env`) with its trace; their reports."""
    args = ["--bus", BUS, "--scenario", SCENARIO, *rt, "--json"]
    quiet = quiet_moment()  # a run starts at a quiet moment of the machine (support.py)
    monitor = StallMonitor()
    ctrl = lvvactl("controller", *args, cwd=tmp_path, env=controller_env)
    seq = lvvactl("sequence", *args, *sequencer, cwd=tmp_path) if sequencer is not None \
        else None
    plant = lvvactl("plant", *args, "--duration", str(duration), "--trace", f"{name}.npz",
                     "--record-every", "3", *([] if seq else ["--no-sequencer"]), cwd=tmp_path,
                     env=plant_env)
    wait_for_line(plant, "running")
    monitor.start()  # from the run's start: the nodes' own start-up is no stall
    if started is not None:
        started()
    out, err = plant.communicate(timeout=120)
    stall = monitor.stop()
    assert plant.returncode == 0, err
    reports = {"plant": json.loads(out), "stall": stall, "quiet_before": quiet}
    for key, p in (("controller", ctrl), ("sequencer", seq)):
        if p is not None:
            o, e = p.communicate(timeout=30)
            assert p.returncode == 0, e
            reports[key] = json.loads(o)
    reports["trace"] = load_traces(tmp_path / f"{name}.npz")["exhaust"]
    return reports


def judgement(rep: dict) -> dict:
    """Missed deadlines, late commands and latched faults held against both witnesses
    (hil/stalls.py): the loops' own time, and the idle probes above every node."""
    ctrl = rep["controller"]
    return attribute(rep["plant"]["realtime"], ctrl["faults_latched_at_s"]["2"],
                     ctrl["faults_latched"]["2"], rep["stall"]["stalls"], DT_S, FB_TIMEOUT_S,
                     OwnTime.of_reports(rep["plant"], ctrl, DT_S,
                                        rep["stall"].get("per_cpu_stalls", ())))
