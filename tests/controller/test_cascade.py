"""The cascade's behaviour: seat holding, faults and their flags, refused triggers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lvvactl.controller import cascade, faults
from lvvactl.controller.gains import load_gains

RES = 1e-6


def _ctrl(name="exhaust"):
    c = cascade.ctrl_consts(load_gains(name), RES)
    return cascade.ctrl_state(), c


def test_seated_valve_gets_the_holding_current():
    (s, si), c = _ctrl()
    assert cascade.step(s, si, c, 0, True) == -load_gains("exhaust").holding_current_A
    assert si[cascade.MODE] == cascade.SEATED


def test_open_trigger_plans_a_move_and_pushes_up():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.01)
    currents = [cascade.step(s, si, c, 0, True) for _ in range(10)]  # valve not moving yet
    assert si[cascade.MODE] == cascade.OPENING and max(currents) > 0.5


def test_an_opening_faster_than_the_shortest_rise_is_refused_and_a_close_slowed():
    """The constants' rise_min (hil.gains_judge.shortest_rise) is the firmware's: an opening in
    less is refused with the flag, one within the frame's 10 us rounding of it is taken, and a
    close that fast is planned over rise_min (refusing it would leave the valve open)."""
    (s, si), c = _ctrl()
    c = c._replace(rise_min=0.012)
    cascade.step(s, si, c, 0, True)
    assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.008, 0.01)
    assert si[cascade.MODE] == cascade.SEATED and si[cascade.FLAGS] & faults.TRIGGER_REJECTED
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.012 - 4e-6, 0.0)
    assert si[cascade.MODE] == cascade.OPENING and s[cascade.TJ_T] == 0.012 - 4e-6
    for _ in range(5):
        cascade.step(s, si, c, 0, True)
    assert cascade.trigger(s, si, c, cascade.CLOSE_ACTION, 0.0, 0.001, 0.0)
    assert si[cascade.MODE] == cascade.CLOSING and s[cascade.TJ_T] == 0.012
    # a close of no rise too (refused, it left the valve open: outside attack)
    (s, si), _ = _ctrl()
    cascade.step(s, si, c, 0, True)
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.012, 0.0)
    assert cascade.trigger(s, si, c, cascade.CLOSE_ACTION, 0.0, 0.0, 0.0)
    assert si[cascade.MODE] == cascade.CLOSING and s[cascade.TJ_T] == 0.012


def test_following_error_latches_a_fault_and_closes():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.005, 0.05)
    for _ in range(60):  # the valve never moves: the error grows past 1 mm
        cascade.step(s, si, c, 0, True)
    assert int(si[cascade.FLAGS]) & faults.FOLLOWING_ERROR
    assert si[cascade.MODE] == cascade.FAULT
    assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.0)  # latched


def test_the_latching_tick_of_a_following_error_does_not_push_towards_the_reference():
    """A valve that follows only 80 % of its reference (8 mm in 50 ms): the error grows past
    the limit mid-rise. On the tick the following error latches, the close starts from the
    valve, so that tick's command is no stronger towards the runaway reference than the one
    before it, and the close only takes it down. Before, the latching tick was judged against
    the reference it could not follow: 7.16 -> 9.17 A here (+5.1 A in the notes' case)."""
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.008, 0.05, 0.05)
    out, x = [], 0
    while si[cascade.MODE] != cascade.FAULT and len(out) < 400:
        x = int(0.8 * s[cascade.X_REF] / RES)
        out.append(cascade.step(s, si, c, x, True))
    assert int(si[cascade.FLAGS]) & faults.FOLLOWING_ERROR, out[-3:]
    assert max(out[-2:]) < c.i_peak  # (not saturated: a jump would show)
    assert out[-1] <= out[-2] + 1e-9, out[-3:]  # the latching tick: no jump up
    after = [cascade.step(s, si, c, x, True) for _ in range(5)]  # the valve held there
    assert max(after) <= out[-2] + 1e-9, after


def test_lost_feedback_faults_and_cuts_the_current():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.01)
    out = [cascade.step(s, si, c, 0, False) for _ in range(c.fb_timeout_ticks + 1)]
    assert int(si[cascade.FLAGS]) & faults.FEEDBACK_LOST and out[-1] == 0.0


def test_feedback_that_stops_mid_rise_is_blamed_on_the_feedback_not_a_following_error():
    """The valve rising fast, then no sample: the reference runs ahead of the last position
    by more than the following-error limit before the timeout, yet the cause is the feedback
    (the plant killed mid-rise, issue 9's restart test)."""
    (s, si), c = _ctrl("exhaust-1khz")
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.00624, 0.016, 0.024)
    x = 0.0
    for _ in range(8):  # tracking the rise exactly
        cascade.step(s, si, c, round(x / RES), True)
        x = s[cascade.X_REF]
    last, ahead = round(x / RES), []
    for _ in range(c.fb_timeout_ticks):
        cascade.step(s, si, c, last, False)
        ahead.append(s[cascade.X_REF] - x)
    assert max(ahead) > c.follow_limit  # the reference ran past the limit
    assert faults.describe(int(si[cascade.FLAGS])) == ["feedback_lost"]
    assert si[cascade.MODE] == cascade.FAULT


def test_trigger_beyond_the_position_limit_is_refused():
    (s, si), c = _ctrl()
    assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.02, 0.01, 0.0)
    assert int(si[cascade.FLAGS]) & faults.TRIGGER_REJECTED
    assert faults.describe(int(si[cascade.FLAGS])) == ["trigger_rejected"]


def test_current_is_clamped_at_the_limit():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.0009, 0.0005, 0.0)
    out = np.array([cascade.step(s, si, c, 0, True) for _ in range(3)])
    assert np.abs(out).max() <= c.i_peak



def _follow(s, si, c, ticks: int, mode_log: list | None = None, currents: list | None = None):
    """A valve that follows its reference exactly (on the seat, never below it): the counts
    of the last reference."""
    for _ in range(ticks):
        counts = max(0, round(s[cascade.X_REF] / RES))
        i = cascade.step(s, si, c, counts, True)
        if mode_log is not None:
            mode_log.append(int(si[cascade.MODE]))
        if currents is not None:
            currents.append((i, s[cascade.I_CMD]))


def test_an_unknown_trigger_action_is_refused_and_leaves_the_mode():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    for action in (2, 7, -1):
        assert not cascade.trigger(s, si, c, action, 0.005, 0.01, 0.01)
        assert int(si[cascade.FLAGS]) & faults.TRIGGER_REJECTED
        assert si[cascade.MODE] == cascade.SEATED


def test_an_opening_needs_a_positive_lift_and_rise_and_no_negative_hold():
    for lift, rise, hold in ((0.0, 0.01, 0.01), (-1e-3, 0.01, 0.01), (0.005, 0.0, 0.01),
                             (0.005, -0.01, 0.01), (0.005, 0.01, -1e-3)):
        (s, si), c = _ctrl()
        cascade.step(s, si, c, 0, True)
        assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, lift, rise, hold), (lift,
                                                                                        rise)
        assert si[cascade.MODE] == cascade.SEATED
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    # the least LEG opening is MIN_LIFT_M (a 0.05 mm trigger frame was taken and the valve
    # never moved, outside attack); the firmware's own moves (profile position) go lower
    assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.99e-4, 1e-3, 0.0)
    assert si[cascade.FLAGS] & faults.TRIGGER_REJECTED
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 1e-4, 1e-3, 0.0)
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    assert cascade.move(s, si, c, cascade.OPEN_ACTION, 1e-6, 1e-3, 0.0)  # the least move


def test_an_opening_while_the_valve_moves_is_refused_and_the_move_goes_on():
    """A LEG trigger opening while the valve opens or closes: the S-curve plans from the
    reference at rest, so taken during a close it reversed the valve onto its open stop
    (9.74 mm against 9.5; a re-trigger while opening landed it at 0.14 m/s: outside attack).
    Refused and flagged; the move in course is kept. The firmware's own moves (a halt, a
    profile-position set-point) re-plan in any mode."""
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.0)
    _follow(s, si, c, 5)
    assert si[cascade.MODE] == cascade.OPENING
    assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.008, 0.01, 0.0)
    assert s[cascade.TJ_X1] == 0.005 and si[cascade.FLAGS] & faults.TRIGGER_REJECTED
    assert cascade.trigger(s, si, c, cascade.CLOSE_ACTION, 0.0, 0.01, 0.0)
    _follow(s, si, c, 5)
    assert si[cascade.MODE] == cascade.CLOSING
    assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.008, 0.01, 0.0)
    assert si[cascade.MODE] == cascade.CLOSING
    assert cascade.move(s, si, c, cascade.OPEN_ACTION, 0.003, 0.01, 0.0)  # a halt's hold
    assert si[cascade.MODE] == cascade.OPENING and s[cascade.TJ_X1] == 0.003


def test_a_close_needs_a_positive_rise():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.0)  # open until closed
    _follow(s, si, c, 40)
    assert si[cascade.MODE] == cascade.OPEN
    assert not cascade.trigger(s, si, c, cascade.CLOSE_ACTION, 0.0, 0.0, 0.0)
    assert si[cascade.MODE] == cascade.OPEN
    assert cascade.trigger(s, si, c, cascade.CLOSE_ACTION, 0.0, 0.016, 0.0)
    assert si[cascade.MODE] == cascade.CLOSING


def test_the_modes_of_a_cycle_follow_its_times():
    """SEATED -> OPENING for the rise -> OPEN for the hold -> CLOSING for the rise -> SEATED,
    each change at the first tick at or after its time; the current sent is the one
    recorded."""
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    t0 = si[cascade.TICK] * c.dt
    rise, hold = 0.016, 0.024
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, rise, hold)
    modes, currents = [], []
    _follow(s, si, c, round(0.08 / c.dt), modes, currents)
    t = t0 + np.arange(len(modes)) * c.dt  # the time each step ran at
    modes = np.array(modes)

    def first(mode):
        return t[np.argmax(modes == mode)]

    tol = c.dt * (1 + 1e-9)
    assert np.all(modes[t < t0 + rise - tol] == cascade.OPENING)
    assert abs(first(cascade.OPEN) - (t0 + rise)) <= tol
    assert abs(first(cascade.CLOSING) - (t0 + rise + hold)) <= tol
    seated = t[(modes == cascade.SEATED)]
    assert seated.size and abs(seated[0] - (t0 + 2 * rise + hold)) <= tol
    assert np.all(modes[t >= seated[0]] == cascade.SEATED)  # and stays on its seat
    assert all(i == rec for i, rec in currents)


def test_the_fault_close_lands_below_the_seat_and_a_reset_seats_it():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 0.05)
    _follow(s, si, c, 20)
    x_at_fault = s[cascade.X_EST]  # the valve's position, not its reference
    cascade.latch_fault(s, si, c, faults.DRIVE_FAULT)
    assert si[cascade.MODE] == cascade.FAULT
    refs = []
    for _ in range(round(1.2 * c.fault_close_time / c.dt)):
        _follow(s, si, c, 1)
        refs.append(s[cascade.X_REF])
    refs = np.array(refs)
    assert refs[0] == pytest.approx(x_at_fault, rel=0.02)  # from where the valve was
    low = int(np.argmin(refs))
    assert np.all(np.diff(refs[:low + 1]) <= 1e-12)  # down only, to its end ...
    assert refs[low] == pytest.approx(-c.landing_depth)  # ... below the seat, so it lands
    assert refs[-1] == 0.0  # then held on the seat
    assert si[cascade.MODE] == cascade.FAULT  # held until a reset
    assert cascade.reset(s, si, c) and si[cascade.MODE] == cascade.SEATED


def test_i2t_folds_the_limit_back_once_the_peak_budget_is_spent():
    """A valve stuck on its seat under an opening asks for the peak current; the drive's I²t
    allows (i_peak² - i_cont²)·t_peak above the continuous rating (t_peak from the gains),
    then folds the limit back to the continuous current."""
    g = dataclasses.replace(load_gains("exhaust"), following_error_limit_m=1.0)
    c = cascade.ctrl_consts(g, RES)
    s, si = cascade.ctrl_state()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 10.0)
    spent, fold_tick, out = 0.0, None, []
    for k in range(round(3 * g.peak_current_time_s / c.dt)):
        before = spent
        i = cascade.step(s, si, c, 0, True)
        out.append(i)
        if int(si[cascade.FLAGS]) & faults.CURRENT_FOLDBACK:
            fold_tick = k
            break
        spent = max(before + (i * i - g.continuous_current_A ** 2) * c.dt, 0.0)
    budget = (g.current_limit_A ** 2 - g.continuous_current_A ** 2) * g.peak_current_time_s
    assert max(out) == pytest.approx(g.current_limit_A)  # at the peak while it lasts
    assert fold_tick is not None, "never folded back"
    assert spent >= budget and spent - (g.current_limit_A ** 2 - g.continuous_current_A ** 2) \
        * c.dt < budget  # the first tick after the budget was spent
    assert fold_tick * c.dt == pytest.approx(g.peak_current_time_s, rel=0.05)
    assert out[-1] == pytest.approx(g.continuous_current_A)


def test_without_feedback_the_current_stays_off_for_the_whole_loss():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.01)
    for k in range(3 * c.fb_timeout_ticks):
        i = cascade.step(s, si, c, 0, False)
        if k + 1 >= c.fb_timeout_ticks:  # from the timeout on, and for as long as it lasts
            assert i == 0.0 and s[cascade.I_CMD] == 0.0, k
    assert si[cascade.MODE] == cascade.FAULT


def test_fresh_feedback_each_period_never_times_out_even_at_a_one_period_timeout():
    g = dataclasses.replace(load_gains("exhaust"), feedback_timeout_s=load_gains(
        "exhaust").control_period_s)
    c = cascade.ctrl_consts(g, RES)
    assert c.fb_timeout_ticks == 1
    s, si = cascade.ctrl_state()
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.01)
    _follow(s, si, c, 100)
    assert not int(si[cascade.FLAGS]) & faults.FEEDBACK_LOST


def test_feedback_back_after_a_long_loss_closes_from_where_the_valve_is():
    """The valve hangs at 3 mm while feedback is lost for three timeouts (the close planned at
    the loss has run out meanwhile); when feedback returns the close starts again from 3 mm."""
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 0.05)
    _follow(s, si, c, 20)
    for _ in range(3 * c.fb_timeout_ticks + round(c.fault_close_time / c.dt)):
        cascade.step(s, si, c, 0, False)
    cascade.step(s, si, c, 3000, True)  # 3 mm
    assert s[cascade.X_REF] == pytest.approx(3e-3, rel=1e-3)
    assert si[cascade.MODE] == cascade.FAULT


def test_a_reset_while_the_valve_is_open_leaves_the_opening_alone():
    """The sequencer sends resets whenever it sees a fault; one that arrives outside a fault
    (or after it cleared) must not touch a valve in motion."""
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 0.05)
    _follow(s, si, c, round(0.02 / c.dt))
    assert si[cascade.MODE] == cascade.OPEN
    x_ref = s[cascade.X_REF]
    assert cascade.reset(s, si, c)
    assert si[cascade.MODE] == cascade.OPEN and s[cascade.X_REF] == x_ref


def test_a_close_aims_below_the_seat_and_the_seated_valve_has_no_following_error():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 0.01)
    refs, follow = [], []
    for _ in range(round(0.08 / c.dt)):
        _follow(s, si, c, 1)
        refs.append(s[cascade.X_REF])
        if si[cascade.MODE] == cascade.SEATED:  # the recorded reference and error: at rest
            follow.append(s[cascade.FOLLOW])
            assert (s[cascade.X_REF], s[cascade.V_REF], s[cascade.A_REF]) == (0.0, 0.0, 0.0)
    # the gains' landing depth (the last reference before seating is one period short of it)
    assert min(refs) == pytest.approx(-c.landing_depth, rel=0.05)
    assert follow and all(f == 0.0 for f in follow)


def test_the_gas_feed_forward_adds_the_plants_gas_law_while_opening():
    """gas_ff_A decays with the largest lift reached as the plant's `decay_with_lift` gas
    does (plant.gas.pressure_difference): the opening's command carries exactly that extra."""
    from lvvactl.plant.gas import pressure_difference

    base = load_gains("exhaust")
    ff = dataclasses.replace(base, gas_ff_A=0.5, gas_ff_decay_lift_m=2e-4)
    runs = []
    for g in (base, ff):
        c = cascade.ctrl_consts(g, RES)
        s, si = cascade.ctrl_state()
        cascade.step(s, si, c, 0, True)
        cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 0.05)
        out = [cascade.step(s, si, c, n, True) for n in (0, 0, 50, 100, 150, 100)]
        runs.append(out)
    top = np.maximum.accumulate(np.array([0, 0, 50, 100, 150, 100]) * RES)
    empty = np.zeros(1)
    want = [0.5 * pressure_difference(1, 1.0, 2e-4, x, empty, empty) for x in top]
    assert np.allclose(np.array(runs[1]) - np.array(runs[0]), want, rtol=1e-9, atol=1e-12)


def test_a_second_fault_during_the_fault_close_does_not_restart_it():
    """The fault reaction runs once: a further fault while closing neither re-plans the close
    nor delays the landing."""
    ends = []
    for second in (False, True):
        (s, si), c = _ctrl()
        cascade.step(s, si, c, 0, True)
        cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 0.05)
        _follow(s, si, c, 20)
        cascade.latch_fault(s, si, c, faults.DRIVE_FAULT)
        _follow(s, si, c, 30)
        if second:
            cascade.latch_fault(s, si, c, faults.FOLLOWING_ERROR)
        ends.append((s[cascade.TJ_T0], s[cascade.TJ_T], s[cascade.TJ_X0]))
    assert ends[0] == ends[1]


def test_a_reset_is_refused_while_feedback_is_lost():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.01)
    for _ in range(3 * c.fb_timeout_ticks + round(c.fault_close_time / c.dt)):
        cascade.step(s, si, c, 0, False)  # long after the close's time, on the seat (0 counts)
    assert not cascade.reset(s, si, c)
    assert si[cascade.MODE] == cascade.FAULT and int(si[cascade.FLAGS]) & faults.FEEDBACK_LOST


@pytest.mark.parametrize("counts, seated", [(2, True), (3, False)])
def test_a_close_ends_on_the_seat_within_the_seat_band_inclusive(counts, seated):
    """`seat_band_m` 0.02 mm (the paper's position error), "within this of the seat counts as
    seated": on a 10 µm encoder 2 counts is exactly the band (2 × 1e-5 == 2e-5 in floats, so
    the boundary itself is tested: with 1 µm, 20 × 1e-6 rounds below 2e-5), and seated; 3
    counts is outside, and the close goes on."""
    res = 1e-5
    c = cascade.ctrl_consts(load_gains("exhaust"), res)
    s, si = cascade.ctrl_state()
    assert counts * res == c.seat_band if seated else counts * res > c.seat_band
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.016, 0.01)
    for _ in range(round(0.030 / c.dt)):  # the rise (16 ms) and the hold (10 ms), followed
        cascade.step(s, si, c, max(0, round(s[cascade.X_REF] / res)), True)
    assert si[cascade.MODE] == cascade.CLOSING
    while s[cascade.X_REF] > c.seat_band:  # the close's profile down to the band
        cascade.step(s, si, c, max(0, round(s[cascade.X_REF] / res)), True)
    for _ in range(round(0.020 / c.dt)):  # its time runs out, the valve held at `counts`
        cascade.step(s, si, c, counts, True)
    assert bool(si[cascade.MODE] == cascade.SEATED) is seated, si[cascade.MODE]


def test_the_warm_up_loads_every_compiled_path_of_the_cascade():
    """In a fresh process (nothing called before): after the controller's warm-up every
    compiled function of the cascade has its machine code. One left out is compiled at its
    first call mid-run: in the VM's emulated CPU a fault's first use of a new one held the
    lockstep controller past a master's SDO timeout (CI)."""
    import subprocess
    import sys

    code = """
import can, numba
from lvvactl.controller import cascade
from lvvactl.hil import assemble
from lvvactl.hil.scenario import load_scenario
setups = assemble.setups_for(load_scenario("exhaust-1khz"))
with can.Bus(interface="virtual", channel="warm") as bus:
    assemble.controller_node(bus, setups, lockstep=True).warm_up()
own = [n for n, f in vars(cascade).items() if isinstance(f, numba.core.registry.CPUDispatcher)
       and f.py_func.__module__ == cascade.__name__]
print(sorted(n for n in own if not getattr(cascade, n).signatures), len(own))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, check=True).stdout.split("]")
    missing, count = out[0] + "]", int(out[1])
    # inlined into their callers (_csp_reference since cascade.csp calls it too: the
    # extrapolation of a late set-point starts the next segment where the reference is)
    internal = {"_plan", "_close_from_here", "_latch", "_seated", "_csp_reference"}
    assert count >= 8
    assert set(eval(missing)) <= internal, missing  # noqa: S307 (our own printed list)
