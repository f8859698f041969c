"""helper-41's outside attack on the drive's own safety (README, "The drive's own safety"):
its own deterministic rig (`tests/h41_rig.py`: the project's plant in real-time mode stepped tick by
tick, its controller and sequencer on a python-can virtual bus) with the controller's commands
lost, late by a tick, frozen, restarted or scaled, in cycle 1 of five, at every offset of the
exhaust's 1 kHz cycle (2006 cases with the 3 kHz ones). The claim: lift at most the commanded
one + 0.5 mm, no stop, every seating at most 0.05 m/s, cycles 3 and 4 back at their lift.

What holds is swept here; what broke is kept as strict xfails with what it measured (the one
missing command on the close's rebound, 0.070 m/s, is tests/hil/test_drive_guard.py's)."""

from __future__ import annotations

import h41_rig
import pytest

from lvvactl.tuning.constraints import Constraints

LIFT_M = 6.24e-3
SEAT_V_MAX = Constraints().max_seating_velocity_m_per_s
CYCLE = 100  # ticks of the exhaust's 1 kHz cycle; the fault is in cycle 1 (ticks 100-199)


def _pattern(kind: str, o: int, k: int = 1):
    """The controller's behaviour at tick t: `kind` for k ticks from cycle 1's offset o."""
    def mode(t: int) -> str:
        r = t - CYCLE - o
        if kind == "once_drop":  # k lost, one sent, one lost
            return "drop" if 0 <= r < k or r == k + 1 else "ok"
        if kind == "alt":  # every other command lost, for k ticks
            return "drop" if 0 <= r < k and r % 2 == 0 else "ok"
        return kind if 0 <= r < k else "ok"
    return mode


def _run(mode, xform=None) -> dict:
    rig = h41_rig.Rig("exhaust-1khz", n_cycles=5)
    try:
        return h41_rig.summarize(rig, rig.run(mode, xform))[2]
    finally:
        rig.close()


def _held(s: dict) -> bool:
    return (s["max_x_mm"] <= (LIFT_M + 0.5e-3) * 1e3 and s["worst_seat_v"] <= SEAT_V_MAX
            and min(s["peaks_mm"][3:5]) > 0.97 * LIFT_M * 1e3)


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "k"), [("drop", 2), ("drop", 3), ("once_drop", 3),
                                         ("alt", 20), ("freeze", 2)])
def test_lost_or_frozen_commands_anywhere_in_the_cycle_leave_the_valve_safe(kind, k):
    """Held in every case helper-41 ran (100 offsets each; here every 5th): pairs and bursts
    of three lost, three lost then one sent then one lost, every other lost for 20 ticks, a
    controller frozen two ticks."""
    bad = [(o, s) for o in range(0, CYCLE, 5) if not _held(s := _run(_pattern(kind, o, k)))]
    assert not bad, bad


def _scaled(o: int, factor: float, k: int):
    return lambda t, cur, _state: cur * factor if CYCLE + o <= t < CYCLE + o + k else cur


@pytest.mark.slow
@pytest.mark.parametrize("k", [2, 3])
def test_answers_late_in_a_row_anywhere_in_the_cycle_leave_the_valve_safe(k):
    """Broke (helper-41): three answers in a row one tick late landed at 0.108-0.112 m/s (at
    the close's start and on its rebound) and lifted 6.77-6.90 mm mid-rise, no trip: a late
    answer stood in and kept the watchdog from counting. Now only an answer in time resets
    the watchdog (two ticks without one trip it), and the safe close takes the load from the
    current the valve was getting, not from the late command (primed with it, a trip on the
    rebound fell on the seat at 0.16 m/s). Every offset of the 1 kHz cycle: the valve safe
    (in 69 of 100 offsets the drive takes it, and the next cycle may be lost: the price)."""
    bad = [(o, s) for o in range(CYCLE) if not _safe(s := _run(_pattern("late", o, k)))]
    assert not bad, bad


def test_a_loop_whose_every_answer_is_late_never_gets_the_valve():
    """Broke (helper-41): every answer a tick late lifted the exhaust to 7.11 mm (+0.87) each
    cycle, the drive tripping only 4 times in 4 cycles. Now the drive closes it and keeps it
    closed while no answer comes in time: safe, and the LEG stays shut (no cycle opens)."""
    s = _run(lambda t: "late" if t >= CYCLE else "ok")
    assert _safe(s), s
    assert max(s["peaks_mm"][2:]) < 0.5, s


def _safe(s: dict) -> bool:
    return s["max_x_mm"] <= (LIFT_M + 0.5e-3) * 1e3 and s["worst_seat_v"] <= SEAT_V_MAX


@pytest.mark.parametrize("o", [12, 68, 69])
def test_a_controller_restarted_mid_rise_or_on_the_close_s_rebound_lands_it_softly(o):
    """Broke (helper-41): restarted on the close's rebound (offsets 68, 69) 0.052 and 0.124
    m/s, at the crack (12) 0.083 m/s. Now a 1 kHz loop's missing command with the valve off
    its seat and rising in the cracking region is the drive's (hil/drive_guard.py)."""
    s = _run(_pattern("restart", o))
    assert _safe(s), s


BROKEN = {  # case: (behaviour, current transform, what helper-41 measured)
    "frozen-at-the-trigger": (_pattern("freeze", 10, 5), None,
                              "6.82 mm: seated, held by the drive, then the loop caught up "
                              "on a reference that had run ahead"),
    "braking-at-half-for-3-ticks": (lambda t: "ok", _scaled(60, 0.5, 3),
                                    "0.528 m/s: nothing guards the seat against a wrong "
                                    "braking current on time"),
    "frozen-30-ticks-late-in-the-cycle": (_pattern("freeze", 86, 30), None,
                                          "cycles 2 and 3 open to 4.95-5.06 mm"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_what_broke_the_drive_s_safety(case):
    mode, xform, measured = BROKEN[case]
    s = _run(mode, xform)
    if not _held(s):
        pytest.xfail(f"not held (helper-41 measured {measured}): {s}")
    raise AssertionError(f"{case} holds now ({s}): take it off BROKEN")
