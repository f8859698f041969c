"""An independent attacker (tests/bus_attacker.py: python-can, msgpack and a UDP socket, no
lvvactl) against a running LEG of `lvvactl` processes on udp_multicast (issue 18): the cases
that broke a node before this issue, kept. Lockstep, so that the outcome is the code's and
not the machine's (the valve's time stops with its nodes).

Before: a 0-byte SDO request killed the controller (canopen's SdoServer, struct.error); a
forged STOPPED on the drive's id ended controller and sequencer with exit 0; an NMT stop left
the LEG running and the sequencer hung at the end (it had kept only the controller's STOPPED);
eight datagrams whose `data` is an integer ended the run (5.4 s of python-can allocating).

These need IPv4 multicast on lo (`tools/netns-run.sh`, as `.ci/run` does)."""

from __future__ import annotations

import sys

import pytest
from bus_attacker import run_leg
from support import fifo_args, need_multicast, quiet_moment

GROUP = "239.74.163.2"
LEG_OPENINGS = 30  # exhaust-1khz: one opening every 100 ms, the plant's 3 s


@pytest.fixture(autouse=True)
def _multicast():
    need_multicast(GROUP)


def _leg(tmp_path, kind: str, realtime: bool = False, **kw) -> dict:
    if realtime:
        quiet_moment()  # at a quiet moment of the machine (support.py)
    # real time under SCHED_FIFO where the machine grants it, as the real-time tests run
    return run_leg(kind, sys.executable, tmp_path, realtime=realtime,
                   fifo=bool(fifo_args()), **kw)


@pytest.mark.slow
def test_a_short_sdo_request_is_counted_and_the_controller_goes_on(tmp_path):
    out = _leg(tmp_path, "short_sdo", sequencer=False)
    nodes = out["nodes"]
    assert nodes["controller"]["exit"] == 0 == nodes["plant"]["exit"], nodes
    assert nodes["controller"]["counters"]["wrong_length"] >= 8  # 0..7 bytes on 0x612
    assert out["openings"] == 0 and out["lift_max_mm"] < 0.1  # no sequencer: seated


@pytest.mark.slow
def test_a_forged_stopped_never_ends_a_node_with_exit_0(tmp_path):
    out = _leg(tmp_path, "forged_stopped")
    nodes = out["nodes"]
    # the plant sees someone else on its heartbeat id and ends (lockstep), after saying its
    # true state; the others end on its silence: exit 1, naming it, never 0
    assert nodes["plant"]["exit"] == 1 and "0x782" in nodes["plant"]["last"], nodes
    for name in ("controller", "sequence"):
        assert nodes[name]["exit"] == 1 and "plant (drive 2)" in nodes[name]["last"], nodes


@pytest.mark.slow
def test_an_nmt_stop_stops_the_leg_and_no_node_hangs(tmp_path):
    out = _leg(tmp_path, "nmt_stop")
    nodes = out["nodes"]
    assert all(n["exit"] == 0 for n in nodes.values()), nodes  # none hung
    assert nodes["controller"]["nmt"] == "STOPPED"
    assert out["openings"] < LEG_OPENINGS // 2  # the LEG stopped with the NMT stop
    assert out["lift_max_mm"] < 6.24 + 0.5  # the commanded lift, never past it


@pytest.mark.slow
def test_integer_data_datagrams_cost_the_leg_nothing(tmp_path):
    out = _leg(tmp_path, "int_data")
    nodes = out["nodes"]
    assert all(n["exit"] == 0 for n in nodes.values()), nodes
    assert out["openings"] >= LEG_OPENINGS - 1
    assert all(n["counters"]["undecodable"] >= 8 for n in nodes.values()), nodes


@pytest.mark.slow
def test_realtime_a_forged_stopped_is_refuted_and_the_leg_goes_on(tmp_path):
    """Real time, before: the forged STOPPED ended controller and sequencer (exit 0), the
    plant ran on without them (3-9 openings of 30, the valve to 9.0-9.5 mm once). Now the
    plant's feedback after it refutes it: counted, and the LEG plays on."""
    out = _leg(tmp_path, "forged_stopped", realtime=True)
    nodes = out["nodes"]
    assert all(n["exit"] == 0 for n in nodes.values()), nodes
    assert nodes["controller"]["refuted"] >= 1 and nodes["sequence"]["refuted"] >= 1
    assert out["openings"] >= LEG_OPENINGS - 3, out  # the machine may cost an opening


@pytest.mark.slow
def test_realtime_replayed_feedback_never_re_anchors_the_clock(tmp_path):
    """Real time, before: 100 recorded feedback frames replayed at once resynced both
    clocks (33 openings in 30 cycles, the valve to 8.2 mm). Now they are stale, counted,
    and the sequence keeps its phase: no trigger more than the 30."""
    out = _leg(tmp_path, "replay", realtime=True)
    nodes = out["nodes"]
    assert all(n["exit"] == 0 for n in nodes.values()), nodes
    assert nodes["controller"]["counters"]["stale"] >= 100
    assert nodes["sequence"]["counters"]["stale"] >= 100
    assert nodes["sequence"]["sent"] <= LEG_OPENINGS and out["openings"] <= LEG_OPENINGS


@pytest.mark.slow
def test_realtime_a_stranger_racing_the_commands_never_pumps_the_valve_open(tmp_path):
    """+15 A on the drive's command id for 1 s, each feedback answered before the controller
    does (a conformance tester's attack): the drive took the valve at the first conflict,
    handed it back at the controller's next fault reset, was raced again, 16 times in 2 s,
    and the valve reached 9.49 mm of its 9.5 mm stop. Now no hand-back while conflicts come
    (drive_guard.CONFLICT_HOLD_S): the valve stays below its commanded lift and the LEG comes
    back once the stranger is gone."""
    out = _leg(tmp_path, "race_command", realtime=True, duration=4.0)
    assert out["attack"]["sent"] > 100, out["attack"]
    g = out["drive_guard"]["exhaust"]
    assert out["nodes"]["plant"]["conflict"] > 100
    assert g["by_reason"]["conflict"] >= 1 and g["resets_after_conflict"] >= 1, g
    assert out["lift_max_mm"] < 6.24 + 0.5, out   # the commanded lift, no pumping
    assert g["handbacks"] >= 1 and not g["tripped"], g   # the way back, once it is gone
