"""Real time across processes on udp_multicast, with python-can's own tools: the valve opens
every 100 ms for the whole run and the real-time report holds; python-can's logger records
it, its player replays the triggers, and `lvvactl sequence --log` replays the recording at
its ticks. The recorder survives SIGINT with every frame, whatever ids it saw.

The strict form (issue 14): the shipped exhaust-1khz gains as they are (2 mm following-error
limit, 10 ms feedback timeout, 16 ms rise), no fault latched, peaks equal within 1 %.
Real time needs the real-time scheduler on a shared 2-core machine (hil/realtime.py); where
it is refused the test skips, and under CI=true fails. The host can still stall a real-time
task (a busy hypervisor: a SCHED_FIFO process that only sleeps has met 72-230 ms stalls here
at a load average of 3-5): the loops time themselves (their own CPU and voluntary switches
beside the wall time of each answer and each stretch of work, lvvactl.own_time), a stall
monitor (one idle probe per CPU, above every node) runs beside each run, and a missed
deadline, late command or fault is the machine's only where the loops' own time clears it
(off the CPU, descheduled) and a probe met a stall at the same moment; the bounds
(hil/stalls.py) hold on the rest, and nothing may be of the loops' own doing. A fault the
machine made (the safe reaction: the valve closes) changes the run, so it is measured again,
once, and only if nothing in it was the loops' own (then skip with the figures; under
CI=true, fail). tests/hil/test_realtime_bugs.py sees each judgement fail on a controller
late of its own doing. Peaks are compared
on the openings whose commands all came on time (a late one is replaced by the last, as a
drive does, and moves the peak by up to 10 %); a run with fewer than `ON_TIME_MIN` of them
is measured again too. These need IPv4 multicast on lo: `.ci/run` runs the suite inside
tools/netns-run.sh.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest
from rt_rig import (
    BUS,
    GROUP,
    judgement,
    leg_run,
    lvvactl,
    multicast,
    premise,
    realtime_args,
    wait_for_line,
)
from support import RT_PRIORITY, commands_on_time

from lvvactl.hil.bus import open_bus
from lvvactl.hil.recorder import DecodedLog
from lvvactl.hil.stalls import CHANCE_MAX, judged, measured, retry_allowed, spoiled
from lvvactl.protocol import frames

LIFT_M = 0.00624
RUN_S = 1.5  # fifteen cycles at 10 Hz, the valve moving in every one
# The real-time bounds (missed, late, nothing of the loops' own doing) are hil/stalls.py's,
# with their reasons; a run the machine spoiled is measured again once (hil/stalls.py
# retry_allowed: never one with a miss of the loops' own doing)
ATTEMPTS = 2
# Openings compared, at least, peak for peak: what these tests catch (a loop that does not
# track, a replay off by a tick, a trigger lost) moves every opening alike, so five on time
# tell as much as fifteen. "Half" was asked before: stop 17's CI (load average ~2) had 7 of
# 15 on time in one run, all of its late commands in reach of a machine stall (here, quiet:
# 11-15 of 15, 4-29 late commands a run, all but one of them at a stall).
ON_TIME_MIN = 5
DT_S = 1e-3  # the scenario's control period


@pytest.fixture(scope="module", autouse=True)
def _multicast():
    multicast()


@pytest.fixture(scope="module")
def rt() -> list[str]:
    return realtime_args()


def _can_tool(tool: str, *args: str, cwd: Path, rt: bool = False) -> subprocess.Popen:
    """python-can's own tool; `rt`: under SCHED_FIFO like the nodes (the player keeps its
    log's timing only if the scheduler lets it)."""
    fifo = ["chrt", "-f", str(RT_PRIORITY["sequence"])] if rt else []
    return subprocess.Popen([*fifo, sys.executable, "-m", f"can.{tool}", "-i", "udp_multicast",
                             "-c", GROUP, *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_default)


# python-can's own player (can.player.main, its command line as given), its imports done
# before it is told to play (SIGUSR1): started during a real-time run, the interpreter's
# start-up (imports, their file reads and page faults, ~0.5 s of a CPU) ran beside the loops,
# and each replay then had 28-497 late commands, 2-40 of them charged to the loops' own CPU
# (this kernel charges interrupts to the task they land on: no IRQ_TIME_ACCOUNTING)
_PLAYER_ARMED = """
import signal, sys
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR1})
import can, can.player, can.interfaces.udp_multicast  # noqa: E401 - all loaded now
print("armed", flush=True)
signal.sigwait({signal.SIGUSR1})
sys.argv = ["can.player", *sys.argv[1:]]
can.player.main()
"""


def _armed_player(*args: str, cwd: Path) -> subprocess.Popen:
    """python-can's player under SCHED_FIFO like the nodes, loaded and waiting for SIGUSR1."""
    p = subprocess.Popen(["chrt", "-f", str(RT_PRIORITY["sequence"]), sys.executable, "-c",
                          _PLAYER_ARMED, "-i", "udp_multicast", "-c", GROUP, *args], cwd=cwd,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_sigint_default)
    line = p.stdout.readline()
    assert line.strip() == "armed", (line, p.poll(), p.stderr.read() if p.poll() else "")
    return p


def _sigint_default() -> None:
    """python-can's tools stop on Ctrl-C (KeyboardInterrupt), which Python gives only where
    SIGINT is not ignored: a suite started in the background by a shell script ignores it,
    and the logger never stopped (seen here)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _openings(tr) -> np.ndarray:
    """Times the valve rises through half its lift."""
    x, t = tr["x"], tr["t"]
    return t[1:][(x[1:] > 0.5 * LIFT_M) & (x[:-1] <= 0.5 * LIFT_M)]


# an opening's peak is sought this long after it crosses half its lift: the rise ends ~6 ms
# after (16 ms from the trigger, 10 ms before the crossing), then 6 ms to settle; through the
# hold a command gap moves the valve too (a 9 ms gap, a machine stall, once let it sag and
# overshoot 4 % on its way back), which the 1 % comparison is not about
PEAK_WINDOW_S = 0.012


def _peaks(tr) -> list[float]:
    x, t = tr["x"], tr["t"]
    return [float(x[(t >= a) & (t < a + PEAK_WINDOW_S)].max()) for a in _openings(tr)]


def _on_time(rep: dict, openings: np.ndarray) -> np.ndarray:
    """Openings whose commands all came on time over the span whose peak is compared: from
    the trigger (10 ms before the valve crosses half its lift, at `openings`) to the end of
    the peak's window."""
    return commands_on_time(rep["plant"], openings, DT_S, 0.010, PEAK_WINDOW_S)


def _enough_on_time(ok: np.ndarray) -> bool:
    return int(ok.sum()) >= ON_TIME_MIN


def _need(ok: np.ndarray, what: str, reps: list[dict]) -> None:
    """Enough openings on time to compare, or the premise fails with the runs' figures."""
    if not _enough_on_time(ok):
        premise(False, f"{what}: a command came late during the rise in {len(ok) - ok.sum()} "
                 f"of {len(ok)} openings (within the late bound, but in the openings): too "
                 f"few on time to compare (< {ON_TIME_MIN}), in each of {ATTEMPTS} runs; "
                 f"before: {[r['spoiled_attempts'] for r in reps]}")


def _missed(rep: dict) -> list[str]:
    """The real-time bounds this run missed, on what the machine does not explain."""
    return judged(judgement(rep))


def _machine_spoiled(rep: dict) -> bool:
    return spoiled(judgement(rep))


def _once_more_if_spoiled(run: Callable[[str], dict], name: str,
                          comparable: Callable[[dict], bool] = lambda rep: True) -> dict:
    """The run, and once more if the machine spoiled it (this shared VM holds an idle FIFO
    task for 2-80 ms now and then, even when quiet) or left too few openings `comparable`
    (late commands within the bound, but in the rises), and nothing in it was the loops' own
    doing (hil/stalls.py retry_allowed): a new measurement, not a looser bound. The report
    keeps the spoiled attempt's figures."""
    rep, before = measured(run, lambda r: retry_allowed(judgement(r), comparable(r)), name)
    rep["spoiled_attempts"] = [
        {"faults_latched_at_s": r["controller"]["faults_latched_at_s"],
         "stall_max_s": r["stall"]["max_s"], "excused_blind": judgement(r)["chance"],
         "late_ticks": r["plant"]["late_command_ticks"][:40]} for r in before]
    return rep


def _run_on_time(rep: dict) -> np.ndarray:
    return _on_time(rep, _openings(rep["trace"]))


def _assert_realtime_held(rep: dict, cycles: int | None, why: object = None) -> None:
    u = judgement(rep)
    own = [m for m in _missed(rep) if "own doing" in m]
    assert not own, (own, u)  # never excused, never measured away
    for node in ("plant", "controller"):  # the warm-up loaded every kernel the loop ran
        assert rep[node]["compiled_after_ready"] == [], node
    if _machine_spoiled(rep):
        load = Path("/proc/loadavg").read_text().split()[:3]
        premise(False, f"the machine stalled a real-time task that only sleeps for "
                 f"{rep['stall']['max_s'] * 1e3:.1f} ms, and a fault latched with it or a "
                 f"miss would be excused blind in {100 * u['chance']:.0f} % (a fault in "
                 f"{100 * u['fault_chance']:.0f} %) of the run (> {100 * CHANCE_MAX:.0f} "
                 f"%), in each of {ATTEMPTS} runs (load "
                 f"average {' '.join(load)}; before: {rep['spoiled_attempts']}): the LEG's "
                 "real time cannot be judged")
    rt_report = {k: v for k, v in rep["plant"]["realtime"].items()
                 if k not in ("missed_at", "late_at")}
    assert not _missed(rep), (_missed(rep), u, rt_report, rep["stall"]["max_s"])
    assert rep["plant"]["counters"]["lost"] == 0 == rep["controller"]["counters"]["lost"]
    if cycles is not None:  # the valve moved every cycle
        assert len(_openings(rep["trace"])) == cycles, why or _openings(rep["trace"])


@pytest.fixture(scope="module")
def first(tmp_path_factory, rt) -> tuple[dict, Path]:
    """A real-time run of the LEG, recorded by python-can's own logger."""
    folders: list[Path] = []

    def logged(name: str) -> dict:  # each attempt its own folder and log
        folders.append(tmp_path_factory.mktemp(name))
        logger = _can_tool("logger", "-f", "bus.log", cwd=folders[-1])
        time.sleep(2.0)
        assert logger.poll() is None, logger.stderr.read()
        rep = leg_run(folders[-1], "first", rt, RUN_S, ["--repeat"])
        logger.send_signal(signal.SIGINT)
        logger.wait(timeout=30)
        return rep

    rep = _once_more_if_spoiled(logged, "rt", lambda r: _enough_on_time(_run_on_time(r)))
    return rep, folders[-1]


def test_realtime_holds_with_the_valve_moving_the_whole_run(first):
    rep, _ = first
    _assert_realtime_held(rep, round(RUN_S / 0.1))
    assert rep["sequencer"]["faults_seen"] == 0  # none latched, none reset in between
    ok = _run_on_time(rep)
    _need(ok, "lift", [rep])
    for peak in np.array(_peaks(rep["trace"]))[ok]:  # the strict gains track the lift
        assert peak == pytest.approx(LIFT_M, rel=0.02)


def test_can_logger_records_the_emulator_and_can_player_replays_its_triggers(first, rt):
    rep, d = first
    log = DecodedLog(d / "bus.log")
    decoded = list(log)
    assert log.undecodable == 0 and len(decoded) > 2000
    kinds = {x.kind for _, x in decoded}
    assert {frames.FrameKind.FEEDBACK, frames.FrameKind.COMMAND,
            frames.FrameKind.TRIGGER, frames.FrameKind.STATUS} <= kinds
    with can.Logger(d / "triggers.log") as w:  # the trigger sequence alone
        for msg, x in decoded:
            if x.kind is frames.FrameKind.TRIGGER:
                w.on_message_received(msg)
    player = []

    def played(name: str) -> dict:
        player.append(_armed_player("triggers.log", cwd=d))
        rep = leg_run(d, name, rt, RUN_S + 1.0, None,  # the log starts ~10 ms in, plus slack
                      started=lambda: player[-1].send_signal(signal.SIGUSR1))
        player[-1].wait(timeout=60)
        return rep

    def both_on_time(second: dict) -> np.ndarray:  # the same openings compared in both runs
        a, b = _run_on_time(rep), _run_on_time(second)
        return a & b if len(a) == len(b) else np.zeros(0, bool)

    # the first run is kept (its log is the one replayed); the replay is measured again
    # (a replay with openings missing is not measured again: the assertion below tells it)
    second = _once_more_if_spoiled(
        played, "second", lambda r: len(_openings(r["trace"])) != len(_openings(rep["trace"]))
        or _enough_on_time(both_on_time(r)))
    _assert_realtime_held(second, None)
    a, b = _peaks(rep["trace"]), _peaks(second["trace"])
    c = second["controller"]
    assert len(a) == len(b) == round(RUN_S / 0.1), {
        "first": _openings(rep["trace"]).round(4).tolist(),
        "second": _openings(second["trace"]).round(4).tolist(),
        "refused": c["refused_triggers"], "faults": c["faults_latched"],
        "ctrl_counters": c["counters"], "player": player[-1].communicate()}
    ok = both_on_time(second)
    _need(ok, "peaks", [rep, second])
    # the same openings, peak for peak, wherever both had their commands on time
    assert np.array(b)[ok] == pytest.approx(np.array(a)[ok], rel=0.01)


def test_a_realtime_recording_replays_at_its_ticks_within_the_latency(first, rt):
    """`lvvactl sequence --log` plays the recording's triggers at the ticks they took effect
    (read off the feedback around them): each opening lands where it did, within the
    measured latency (a trigger late by a tick, at most two)."""
    rep, d = first
    replay = _once_more_if_spoiled(lambda name: leg_run(d, name, rt, RUN_S, ["--log", "bus.log"]),
                                   "replay")
    a, b = _openings(rep["trace"]), _openings(replay["trace"])
    why = (a, b, replay["sequencer"], replay["controller"], replay["plant"]["missed_command_ticks"])
    _assert_realtime_held(replay, round(RUN_S / 0.1), why)
    assert len(a) == len(b)
    assert np.max(np.abs(b - a)) <= 2e-3, b - a  # 1 kHz: two ticks


def test_lvvactl_record_survives_sigint_with_every_frame_and_its_summary(tmp_path):
    """Issue 9: after Ctrl-C it exited 1 (ValueError) whenever an id occurred once."""
    rec = lvvactl("record", "out.blf", "--bus", BUS, "--json", cwd=tmp_path)
    wait_for_line(rec, "Ctrl-C")
    time.sleep(0.5)
    n = 500
    with open_bus(BUS) as bus:
        for k in range(n):
            bus.send(frames.encode_trigger(1, k % 256, frames.TriggerAction.OPEN, 0.005, 0.01,
                                           0.01, k % 256))
            time.sleep(0.0005)
        bus.send(frames.encode_heartbeat(0x20, frames.NmtState.OPERATIONAL))  # once
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.sendto(b"\x00 no frame", (GROUP, 43113))  # undecodable: counted, not recorded
        sock.close()
        time.sleep(0.5)
    rec.send_signal(signal.SIGINT)
    out, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err
    summary = json.loads(out)
    assert summary["frames"] == n + 1 and summary["undecodable"] == 1
    assert summary["frames_by_id"] == {"0x311": n, "0x720": 1}
    assert summary["bus_load_1Mbit_pct"] > 0
    got = list(can.LogReader(tmp_path / "out.blf"))
    assert len(got) == n + 1
    assert [m.arbitration_id for m in got] == [0x311] * n + [0x720]
