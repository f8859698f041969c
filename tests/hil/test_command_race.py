"""A stranger racing the controller on the drive's command id (the attacker's view: it sees
each feedback and answers it first, +15 A to open the valve). CAN cannot tell its frame from
the loop's; the drive can tell that two different commands came for one tick. Before, the
first stood (only `repeated` counted): the stranger drove the coil's current. Now the drive
undoes the first, takes the valve to its seat itself (its guard, reason "conflict") and the
LEG comes back once the stranger stops and a fault reset follows the landing."""

from __future__ import annotations

import uuid
from contextlib import ExitStack

import pytest
from bus_rig import Rig

from lvvactl.controller import cascade
from lvvactl.hil.drive_guard import CONFLICT_HOLD_S
from lvvactl.plant import model
from lvvactl.protocol import frames
from lvvactl.protocol.fastcodec import layout

FK = frames.FrameKind


def _raced(rig: Rig, current_A: float, ticks: int) -> None:
    """`ticks` control periods in which the stranger answers each feedback before the
    controller does (its frame is on the bus first)."""
    for _ in range(ticks):
        rig.plant.publish()
        for n in rig.valves:
            rig.tx.send(layout(FK.COMMAND, n).pack(rig.plant.tick % 65536, current_A, 1, 0))
        rig.poll()
        rig.plant.advance()
        rig.rec.poll()
        for n, v in rig.ctrl.valves.items():
            if v.mode in (cascade.OPENING, cascade.OPEN):
                rig.target[n] = max(rig.target[n], v.state[0][cascade.TJ_X1])
        rig.check("raced")


@pytest.mark.parametrize("when", ["seated", "opening"])
def test_a_stranger_racing_the_controller_gets_the_valve_closed_not_its_current(
        leg, tmp_path, when):
    with ExitStack() as stack:
        rig = Rig(stack, leg, f"virtual:race-{uuid.uuid4().hex[:8]}",
                  tmp_path / "r.log", canopen=False)
        rig.tick(10)
        if when == "opening":
            rig.open(hold_s=0.1)
            rig.tick(8)  # mid-rise
        drives = rig.plant.drives.values()
        x0 = {d.node: d.state[0][0] for d in drives}
        _raced(rig, 15.0, 250)  # 83 ms at 3 kHz: past the 50 ms safe close
        assert rig.plant.counters.conflict >= 250 * len(drives)
        for d in drives:
            g = d.guard.report()
            assert g["by_reason"]["conflict"] == 1 and g["tripped"], g
            assert d.command_conflicts >= 250
            # the stranger's current was never the coil's for a tick: the valve went no
            # higher than where it was (seated: it never left its seat), and landed softly
            assert d.state[0][0] <= d.setup.ctrl_consts.seat_band, d.state[0][0]
            assert d.guard.lift_max_since_trip_m <= max(x0[d.node], rig.target[d.node]) \
                + 0.5e-3
            if when == "opening":  # the landing's velocity, as the plant caught it
                assert abs(d.state[0][model.SEAT_V]) <= 0.05, d.state[0][model.SEAT_V]
        # a fault reset while the stranger is about (landed, the controller resetting, as a
        # LEG's does): refused, the stranger raced the loop again after each hand-back and
        # pumped the valve to its stop (9.49 mm of 9.5, outside tester helper-27)
        rig.tick(80)
        _raced(rig, 15.0, 30)
        with pytest.raises(AssertionError, match="would not reset"):
            rig.reset_faults()   # 0.2 s of resets: each refused, the stranger 0.2 s ago
        for d in drives:
            g = d.guard.report()
            assert g["tripped"] and g["handbacks"] == 0 and g["resets_after_conflict"] >= 1, g
            assert d.state[0][0] <= d.setup.ctrl_consts.seat_band, d.state[0][0]
        # the way back: the stranger gone for CONFLICT_HOLD_S, a fault reset, the next trigger
        rig.tick(round(CONFLICT_HOLD_S * 3000) + 10)
        rig.reset_faults()
        for d in drives:
            assert not d.guard.tripped and d.guard.handbacks == 1
        rig.open()
        rig.tick(20)
        assert all(d.state[0][0] > 1e-3 for d in drives)  # opening again
        rig.check("after")
