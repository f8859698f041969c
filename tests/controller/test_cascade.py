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


def test_following_error_latches_a_fault_and_closes():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.006, 0.005, 0.05)
    for _ in range(60):  # the valve never moves: the error grows past 1 mm
        cascade.step(s, si, c, 0, True)
    assert int(si[cascade.FLAGS]) & faults.FOLLOWING_ERROR
    assert si[cascade.MODE] == cascade.FAULT
    assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.0)  # latched


def test_lost_feedback_faults_and_cuts_the_current():
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    cascade.trigger(s, si, c, cascade.OPEN_ACTION, 0.005, 0.01, 0.01)
    out = [cascade.step(s, si, c, 0, False) for _ in range(c.fb_timeout_ticks + 1)]
    assert int(si[cascade.FLAGS]) & faults.FEEDBACK_LOST and out[-1] == 0.0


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
                             (0.005, 0.01, -1e-3)):
        (s, si), c = _ctrl()
        cascade.step(s, si, c, 0, True)
        assert not cascade.trigger(s, si, c, cascade.OPEN_ACTION, lift, rise, hold), (lift,
                                                                                        rise)
        assert si[cascade.MODE] == cascade.SEATED
    (s, si), c = _ctrl()
    cascade.step(s, si, c, 0, True)
    assert cascade.trigger(s, si, c, cascade.OPEN_ACTION, 1e-6, 1e-3, 0.0)  # the least move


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
