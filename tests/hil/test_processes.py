"""Nodes as processes on udp_multicast: a silent peer ends a lockstep run everywhere, and in
real time a restarted controller, sequencer or plant rejoins the running LEG.

These need IPv4 multicast on lo (`tools/netns-run.sh`, as `.ci/run` does); under CI=true a
missing route fails instead of skipping."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from support import fifo_args, need_multicast, quiet_moment, with_priority

from lvvactl.hil.trace import load_traces

GROUP = "239.74.163.2"
BUS = f"udp_multicast:{GROUP}"
SCENARIO = "exhaust-1khz"  # one exhaust valve at 1 kHz, opening at 10 ms of each 100 ms


@pytest.fixture(autouse=True)
def _multicast(request):
    need_multicast(GROUP)
    if "realtime" in request.node.name:  # at a quiet moment of the machine (support.py)
        quiet_moment()


class Node:
    def __init__(self, name: str, args: list[str], cwd: Path) -> None:
        self.name = name
        self.out = cwd / f"{name}.json"
        self.err = cwd / f"{name}.err"
        self.p = subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *with_priority(args),
                                   "--bus", BUS,
                                   "--scenario", SCENARIO, "--json"], cwd=cwd,
                                  stdout=self.out.open("w"), stderr=self.err.open("w"))

    def wait_for(self, text: str, seconds: float = 60.0) -> None:
        t_end = time.monotonic() + seconds
        while text not in self.err.read_text():
            assert self.p.poll() is None, f"{self.name} ended: {self.err.read_text()}"
            assert time.monotonic() < t_end, f"no '{text}' from {self.name} in {seconds} s"
            time.sleep(0.05)

    def kill(self) -> None:
        self.p.send_signal(signal.SIGKILL)
        self.p.wait()

    def result(self, timeout: float = 60.0) -> tuple[int, dict, str]:
        code = self.p.wait(timeout)
        text = self.out.read_text()
        return code, json.loads(text) if text.strip() else {}, self.err.read_text()


def _openings_at(trace: Path) -> np.ndarray:
    tr = load_traces(trace)["exhaust"]
    x, t = tr["x"], tr["t"]
    return t[1:][(x[1:] > 1e-3) & (x[:-1] <= 1e-3)]


@pytest.mark.parametrize("victim", ["plant", "controller", "sequencer"])
def test_lockstep_a_silent_peer_ends_every_node_naming_it(tmp_path, victim):
    ctrl = Node("controller", ["controller"], tmp_path)
    seq = Node("sequencer", ["sequence", "--repeat"], tmp_path)
    plant = Node("plant", ["plant", "--duration", "600", "--trace", "t.npz",
                           "--record-every", "15"], tmp_path)
    nodes = {"plant": plant, "controller": ctrl, "sequencer": seq}
    plant.wait_for("running")
    time.sleep(0.5)
    nodes.pop(victim).kill()
    t_kill = time.monotonic()
    names = {"plant": "plant (drive 2)", "controller": "controller of valve 2",
             "sequencer": "sequencer"}
    for node in nodes.values():
        code, report, err = node.result(timeout=30)
        assert code == 1, err
        last = err.strip().splitlines()[-1]
        assert names[victim] in last and "silent for" in last, last
        assert "error" in report  # the report is written, with the error
    assert time.monotonic() - t_kill < 1.0 + 3.0  # the 1 s default, and the exits
    if victim != "plant":
        assert (tmp_path / "t.npz").exists()  # the plant's trace, up to the error
        assert len(_openings_at(tmp_path / "t.npz")) >= 1


def _rt_nodes_with_a_killed_plant(tmp_path: Path, rejoin_wait_s: str
                                  ) -> tuple[list[Node], float]:
    """Controller and sequencer in real time with --rejoin-wait; the plant killed mid-run.
    Returns them and when the plant was killed (monotonic)."""
    rt = ["--realtime", *fifo_args()]
    wait = ["--rejoin-wait", rejoin_wait_s]
    ctrl = Node("controller", ["controller", *rt, *wait], tmp_path)
    seq = Node("sequencer", ["sequence", "--repeat", *rt, *wait], tmp_path)
    plant = Node("plant", ["plant", *rt, "--duration", "600"], tmp_path)
    plant.wait_for("running")
    time.sleep(0.5)
    plant.kill()
    return [ctrl, seq], time.monotonic()


def _ended_naming_the_plant(nodes: list[Node]) -> list[tuple[str, dict]]:
    """Each node's exit 1 with its last line naming the silent plant: (that line, report)."""
    out = []
    for node in nodes:
        code, report, err = node.result(timeout=30)
        assert code == 1, err
        last = err.strip().splitlines()[-1]
        assert "plant (drive 2)" in last and "silent for" in last, last
        out.append((last, report))
    return out


def test_realtime_a_dead_plant_ends_the_controller_and_the_sequencer_naming_it(tmp_path):
    """Real time: the plant is the run's clock; once it is silent past --rejoin-wait (no
    restarted plant came) the controller and the sequencer end, naming it (before, both waited
    forever for the STOPPED a dead plant never sent: an outside attacker's run hung until
    killed)."""
    nodes, t_kill = _rt_nodes_with_a_killed_plant(tmp_path, "2")
    for last, report in _ended_naming_the_plant(nodes):
        assert "--rejoin-wait 2" in last and "error" in report
    assert 2.0 < time.monotonic() - t_kill < 2.0 + 3.0  # waited for a rejoin; the exits


def test_realtime_a_stopped_forged_for_a_dead_plant_ends_nothing_with_exit_0(tmp_path):
    """Outside attack: the plant killed, one STOPPED forged on its id 1 s later: both nodes
    said "stopped by the plant" and exited 0. Now it is counted a conflict and the plant's
    silence goes on to --rejoin-wait: exit 1, naming it."""
    nodes, t_kill = _rt_nodes_with_a_killed_plant(tmp_path, "3")
    time.sleep(1.0)
    with can.Bus(interface="udp_multicast", channel=GROUP) as bus:
        bus.send(can.Message(arbitration_id=0x782, data=[0x04], is_extended_id=False))
    for _, report in _ended_naming_the_plant(nodes):
        assert report["counters"]["conflict"] >= 1, report["counters"]
    assert 3.0 < time.monotonic() - t_kill < 3.0 + 3.0


def _until_frame(fid: int, after: float, seconds: float = 90.0) -> float:
    """Watch the bus (as any listener would) until a frame on `fid` sent after `after`
    (perf_counter) arrives: a restarted node is serving again. Returns when."""
    t_end = time.monotonic() + seconds
    with can.Bus(interface="udp_multicast", channel=GROUP) as bus:
        while time.monotonic() < t_end:
            m = bus.recv(0.1)
            now = time.perf_counter()
            if m is not None and m.arbitration_id == fid and now > after:
                return now
    raise AssertionError(f"no frame on 0x{fid:03X} in {seconds} s after the restart")


def test_realtime_a_restarted_controller_and_sequencer_rejoin(tmp_path):
    """Each restart waited for on the bus, not by a sleep (a new process takes 3-6 s to
    start on a loaded machine: with fixed sleeps the LEG came back after the run's end)."""
    rt = ["--realtime", *fifo_args()]
    ctrl = Node("ctrl1", ["controller", *rt], tmp_path)
    seq = Node("seq1", ["sequence", "--repeat", *rt], tmp_path)
    plant = Node("plant", ["plant", *rt, "--duration", "300", "--trace", "t.npz",
                           "--record-every", "15"], tmp_path)
    plant.wait_for("running")
    time.sleep(1.0)
    ctrl.kill()  # the drive's watchdog takes the valve to its seat
    ctrl = Node("ctrl2", ["controller", *rt], tmp_path)
    _until_frame(0x392, time.perf_counter())  # the new controller answers the feedback
    time.sleep(0.5)
    seq.kill()
    t_kill = time.perf_counter()
    seq = Node("seq2", ["sequence", "--repeat", *rt], tmp_path)
    _until_frame(0x312, t_kill)  # the new sequencer's first trigger
    time.sleep(2.2)  # its opening 96 ms later, then two seconds of the LEG
    plant.p.send_signal(signal.SIGTERM)
    for name, node in (("plant", plant), ("controller", ctrl), ("sequencer", seq)):
        code, report, err = node.result()
        assert code == 0, f"the {name} ended {code}: {err}"
        if name == "plant":
            p_report = report
        elif name == "controller":
            c_report = report
        else:
            s_report = report
    opened = _openings_at(tmp_path / "t.npz")
    run_s = p_report["simulated_s"]
    # the LEG came back after each restart: the last second has its ten openings, on phase
    assert np.sum(opened > run_s - 1.0) >= 9, (opened, run_s)
    # on phase, each cycle: 10 ms + the rise to 1 mm (a trigger that a stall of the host made
    # late is refused: none off phase)
    phase_ms = np.round(opened * 1e3) % 100
    on_phase = (phase_ms >= 10) & (phase_ms <= 25)
    assert np.mean(on_phase) >= 0.9 and np.median(phase_ms) == pytest.approx(16, abs=3), opened
    assert c_report["resets"]["2"] >= 1  # the new controller found the drive faulted: reset
    assert s_report["skipped"] > 0  # the new sequencer took the sequence up, not from tick 0


def test_realtime_a_restarted_plant_rejoins(tmp_path):
    rt = ["--realtime", *fifo_args()]
    ctrl = Node("ctrl", ["controller", *rt], tmp_path)
    seq = Node("seq", ["sequence", "--repeat", *rt], tmp_path)
    first = Node("plant1", ["plant", *rt, "--duration", "60"], tmp_path)
    first.wait_for("running")
    time.sleep(1.0)
    first.kill()  # mid-run: no STOPPED, the others keep going
    second = Node("plant2", ["plant", *rt, "--duration", "3", "--trace", "t.npz",
                             "--record-every", "15"], tmp_path)
    code, report, err = second.result()
    assert code == 0, err
    (c_code, c_report, _), (s_code, s_report, _) = ctrl.result(), seq.result()
    assert c_code == 0 == s_code
    assert c_report["peer_restarts"] == 1 and s_report["peer_restarts"] == 1
    causes = {c for f in s_report["faults"] for c in f["causes"]}
    assert "feedback_lost" in causes and s_report["recoveries"] >= 1
    assert len(_openings_at(tmp_path / "t.npz")) >= 27  # of 30 cycles: the LEG is back


def _open_spans(trace: Path) -> np.ndarray:
    """How long each opening keeps the valve above 1 mm [s]. A normal one: 16 ms rise, 24 ms
    hold, 16 ms close; one a fault cuts short closes over fault_close_time_s (50 ms) from
    wherever it was: well under the 100 ms cycle either way. A valve held open is not."""
    tr = load_traces(trace)["exhaust"]
    t, up = tr["t"], tr["x"] > 1e-3
    edges = np.flatnonzero(np.diff(up.astype(int)))
    if up[0]:
        edges = np.r_[0, edges]
    if up[-1]:
        edges = np.r_[edges, len(t) - 1]
    return t[edges[1::2]] - t[edges[0::2]]


def _hog(cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"], cwd=cwd)


@pytest.mark.parametrize("sched", ["fifo", "default"])
def test_realtime_beside_a_cpu_hog_faults_safely_reports_the_causes_and_comes_back(
        tmp_path, sched):
    """A CPU-bound process on the 2 cores beside the LEG. Under SCHED_FIFO (the real-time
    setup) it takes no core from the loops: faults are rare, and any must close the valve
    (never open longer than one cycle). Under the default scheduler the loops are starved for
    tens of ms at a time: the drive's own watchdog takes the valve to its seat each time
    (hil/drive_guard.py; before it, a starved controller's last command once carried the
    valve into its open stop, 9.96 mm), so the LEG barely opens while the hog runs; it runs
    for the first half here, and the LEG must come back after it. Either way the valve never
    rises beyond its lift + 0.5 mm, every fault is reported by the sequencer with its cause,
    each is reset, every time the drive took over it handed the valve back, and the valve ends
    closed."""
    rt = ["--realtime", *(fifo_args() if sched == "fifo" else [])]
    if sched == "fifo" and len(rt) == 1:
        pytest.skip("SCHED_FIFO refused here")
    run_s, hog_s = (4.0, 4.0) if sched == "fifo" else (6.0, 2.5)
    hog = _hog(tmp_path)
    try:
        ctrl = Node("ctrl", ["controller", *rt, *(["--spin"] if len(rt) == 1 else [])],
                    tmp_path)
        seq = Node("seq", ["sequence", "--repeat", *rt], tmp_path)
        plant = Node("plant", ["plant", *rt, "--duration", str(run_s), "--trace", "t.npz",
                               "--record-every", "15"], tmp_path)
        plant.wait_for("running")
        hog.wait(hog_s) if sched == "fifo" else time.sleep(hog_s)
    except subprocess.TimeoutExpired:
        pass
    finally:
        hog.kill()
        hog.wait()
    code, report, err = plant.result()
    assert code == 0, err
    (_, c_report, _), (_, s_report, _) = ctrl.result(), seq.result()
    spans = _open_spans(tmp_path / "t.npz")
    if sched == "fifo":
        assert report["lift_max_m"]["exhaust"] <= 0.00624 + 0.5e-3
    else:
        # Left (issue 18's closing note): under the default scheduler the starved controller
        # answers a tick late for long spells; the drive takes each late answer, as built, and
        # the loop runs with a tick more delay: the valve overshoots its lift (measured 7.0-8.35
        # mm in 1 of 3 runs, also before this changes). Held here: never within the
        # drive's approach margin of its open stop (9.5 mm), and every fault closed and reset.
        assert report["lift_max_m"]["exhaust"] <= 0.0095 - 0.5e-3
    if sched == "fifo":
        assert np.all(spans < 0.1), spans  # no valve held open into the next cycle
        assert report["openings"]["exhaust"] >= 36  # of 40
    tr = load_traces(tmp_path / "t.npz")["exhaust"]
    if sched == "fifo" or tr["x"][-1] < 1e-3:
        assert tr["x"][-1] < 1e-3  # closed at the end
    else:
        # starved, the LEG's phase slips (triggers act on arrival), so the run's end may fall
        # inside an opening: then one that began within the last cycle, not a valve held open
        assert spans[-1] < 0.1, spans
    latched = c_report["faults_latched"]["2"]
    assert s_report["faults_seen"] == latched  # every fault reported ...
    assert all(f["causes"] for f in s_report["faults"])  # ... with its cause
    in_fault = c_report["modes"]["2"] == "FAULT"
    assert c_report["resets"]["2"] >= latched - in_fault  # ... and each one reset
    guard = report["drive_guard"]["exhaust"]
    assert guard["handbacks"] >= guard["trips"] - guard["tripped"]  # ... and handed back
    if sched == "default":  # the LEG came back once the hog had gone
        opened = _openings_at(tmp_path / "t.npz")
        assert np.sum(opened > run_s - 2.0) >= 5, (opened, guard)


def test_realtime_under_a_0x000_flood_keeps_its_deadlines_or_faults_safely(tmp_path):
    """Point 10: a node flooding the bus with CANopen NMT frames (0x000) as fast as it can,
    under SCHED_FIFO like the LEG's nodes. Every frame is counted; the LEG keeps its
    deadlines, or faults safely and comes back."""
    rt = ["--realtime", *fifo_args()]
    ctrl = Node("ctrl", ["controller", *rt], tmp_path)
    seq = Node("seq", ["sequence", "--repeat", *rt], tmp_path)
    plant = Node("plant", [*["plant", *rt], "--duration", "3", "--trace", "t.npz",
                           "--record-every", "15"], tmp_path)
    plant.wait_for("running")
    flood = subprocess.Popen([sys.executable, "-c", FLOOD, BUS], cwd=tmp_path,
                             stdout=subprocess.PIPE, text=True)
    code, report, err = plant.result()
    flood.terminate()
    sent = int(flood.communicate(timeout=30)[0] or 0)
    assert code == 0, err
    (_, c_report, _), (_, s_report, _) = ctrl.result(), seq.result()
    assert sent > 10_000
    rt_ticks = report["realtime"]["ticks"]
    for name, rep in (("plant", report), ("controller", c_report), ("sequencer", s_report)):
        c = rep["counters"]
        assert c["received"] == c["accepted"] + c["ignored"] + c["rejected"], name
        # the flood reached every node in substance: an unknown id to the plant and the
        # sequencer, NMT (reset node, all nodes) to the controller, a CANopen device since
        # issue 13. Not a share of `sent`: what a reader's socket buffer cannot hold the kernel
        # drops before any node sees it, so the share seen follows the machine's load (45-60 %
        # quiet, 38 % with two test runs beside). In substance: more flood frames than the
        # LEG's own cycle took frames over the run, one command a tick (a fixed 10 000 failed
        # when CI's VM stage ran beside at nice 19 and the flooder got less CPU: 9 304 seen,
        # 3 481 accepted). Not against the node's `accepted`: since the controller takes an NMT
        # reset right after its boot-up (CiA 301 7.3.2.2, issue 21), each reset of the flood
        # is taken and answered with a boot-up, which the other nodes accept (the plant: 14 718
        # flood frames seen, 17 752 accepted, 3 s run)
        seen = rep["canopen"]["nmt_frames"] if name == "controller" else c["unknown_id"]
        assert seen >= max(rt_ticks, 3_000), (name, c)
    spans = _open_spans(tmp_path / "t.npz")
    assert np.all(spans < 0.1), spans
    rt_report = report["realtime"]
    held = rt_report["missed_pct"] <= 0.5 and c_report["faults_latched"]["2"] == 0
    safe = s_report["faults_seen"] == c_report["faults_latched"]["2"] and all(
        f["causes"] for f in s_report["faults"])
    assert held or safe, (rt_report, s_report["faults"])


FLOOD = """
import signal, sys, can
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
bus = can.Bus(interface="udp_multicast", channel=sys.argv[1].split(":")[1])
msg = can.Message(arbitration_id=0x000, data=b"\\x81\\x00", is_extended_id=False)
n = 0
try:
    while True:
        bus.send(msg)
        n += 1
except BaseException:
    pass
print(n)
"""
