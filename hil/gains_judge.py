"""The firmware's own look at a gains file before it takes it: run its model of the valve.

Ranges per value and the linear stability check (controller/stability.py) pass gains that
still slam the valve: at 1 kHz the exhaust with Pp 600 1/s (pole 0.98, stable) seats at
0.35 m/s, with Vp 14 A·s/m (0.975) at 0.78 m/s. So a gains file is judged by the emulator
itself: one standard opening of the valve (JUDGE_LIFT_SHARE of its position limit, rise
JUDGE_RISE_S, hold JUDGE_HOLD_S) on its plant, the compiled closed loop, and the gains are
refused when that opening faults, goes further than OVERSHOOT_M past its lift, or lands
faster than SEAT_V_MAX. The figures are the emulator's, so the refusal says what it saw.

>>> from lvvactl.hil.assemble import setups_for
>>> from lvvactl.hil.scenario import load_scenario
>>> judge(setups_for(load_scenario("exhaust-1khz"))[0]) is None
True
"""

from __future__ import annotations

import dataclasses
import pickle
from collections.abc import Callable

import numpy as np

from lvvactl.controller import cascade, faults
from lvvactl.hil.run import run_setup
from lvvactl.hil.scenario import Event
from lvvactl.hil.setup import ValveSetup

JUDGE_LIFT_SHARE = 0.6  # of the position limit: about the LEG's lifts (5.5 of 9.2 mm)
JUDGE_RISE_S = 0.016  # the paper's exhaust rise (leg-10hz)
JUDGE_HOLD_S = 0.024
OVERSHOOT_M = 0.5e-3  # issue 18's bound: never more than 0.5 mm past the commanded lift
# the tuner's seating-velocity limit (tuning/constraints.py's default; a test holds them equal)
SEAT_V_MAX = 0.05
# the opening repeated at the LEG's 10 Hz (the paper's operating point, assumed for a
# master's SDO write): the I²t fold-back is a duty-cycle matter one opening does not show (a
# continuous current of 0.1 A with 1 ms at peak passed one opening and landed every LEG
# opening at 0.75 m/s once folded back, outside attack); the last cycle's RMS current is held
# to the continuous current
JUDGE_CYCLES = 4
JUDGE_PERIOD_S = 0.1


RISE_STEP_S, RISE_FLOOR_S = 0.001, 0.005  # the shortest-rise scan: 1 ms steps down to 5 ms
RISE_CEILING_S = 0.04  # and up to 40 ms when the standard rise itself does not hold
# lifts tried at each rise, shares of the position limit, with a short hold: the close then
# starts while the valve still settles (outside attack: 5 mm in 15 ms with a 2 ms hold landed
# the exhaust-1khz valve at 0.089 m/s where 0.3 and 1.0 of the limit with the standard hold
# passed at 15 ms; 0.4 of it in 10 ms, leg-4valve's exhaust at 0.066 m/s: the worst lift is
# not at either end, so seven are tried, the likeliest to fail first)
RISE_SHARES = (0.4, 0.55, 0.3, 0.7, 0.2, 0.85, 1.0)
RISE_HOLD_S = 0.002


_PROVEN: dict[bytes, tuple[str | None, float]] = {}  # proven(), once a process


def proven(setup: ValveSetup) -> tuple[str | None, float]:
    """(`judge(setup)`, `shortest_rise(setup)`), the rise 0.0 when the gains are refused:
    what the harness asks of a valve's gains before any run, kept for the process (a scan is
    0.03-0.4 s a valve, and the tests set the same scenarios up hundreds of times)."""
    # what the runs depend on (the setup itself holds lists, so it is no key)
    key = pickle.dumps((setup.ctrl_consts._replace(rise_min=0.0), setup.plant_consts,
                        setup.timebase, setup.plant.sensors))
    if key not in _PROVEN:
        why = judge(setup)
        _PROVEN[key] = (why, 0.0 if why else shortest_rise(setup))
    return _PROVEN[key]


def shortest_rise(setup: ValveSetup) -> float:
    """The shortest rise time [s] its model's openings (RISE_SHARES of the position limit,
    with RISE_HOLD_S, JUDGE_CYCLES at the LEG's rate) pass the judge at with the valve's
    gains: from the standard opening's JUDGE_RISE_S down in RISE_STEP_S steps until one
    fails, or up from it until all pass (above RISE_CEILING_S: every opening is refused). A
    trigger or move faster than this the loop cannot follow: measured on exhaust-1khz, 9.2 mm
    in 3-10 ms went to the open stop (9.6-9.9 mm against 9.5), 5 mm in 8-14 ms landed at
    0.2-1.3 m/s and 5 mm in 15 ms with a 2 ms hold at 0.089 m/s; its shortest rise is 16 ms,
    leg-10hz's intake 12 ms and exhaust 11 ms."""
    setup = dataclasses.replace(setup, ctrl_consts=setup.ctrl_consts._replace(rise_min=0.0))
    c = setup.ctrl_consts

    def holds(rise: float) -> bool:
        for share in RISE_SHARES:
            ev = Event(time_s=0.01, valve=setup.valve.name, action="open",
                       lift_m=share * c.pos_limit, rise_time_s=round(rise, 6),
                       hold_s=RISE_HOLD_S)
            if judge(setup, opening=ev) is not None:
                return False
        return True

    rise = JUDGE_RISE_S
    while not holds(rise):  # the standard rise lands hard from a short hold: slower
        rise = round(rise + RISE_STEP_S, 6)
        if rise > RISE_CEILING_S + 1e-12:
            return rise  # nothing up to the ceiling holds: a rise no opening can have
    best = rise
    rise = round(rise - RISE_STEP_S, 6)
    while rise >= RISE_FLOOR_S - 1e-12 and holds(rise):
        best, rise = rise, round(rise - RISE_STEP_S, 6)
    return best


def standard_speed(setup: ValveSetup) -> float:
    """The mean speed of its model's standard opening [m/s]: what a set of gains and limits
    the firmware takes is proven to follow (a profile-position move is held to it)."""
    return JUDGE_LIFT_SHARE * setup.ctrl_consts.pos_limit / JUDGE_RISE_S


def proven_decel(setup: ValveSetup) -> float:
    """The deceleration [m/s²] the loop is proven to follow: the peak of its model's standard
    opening (`standard_speed` over JUDGE_RISE_S, shaped as the trajectory generator shapes it),
    which the judge proves the gains open and land with; the firmware's CSP approach
    (controller/device.py) and the drive's approach rule (hil/drive_guard.py) count on it."""
    return cascade.shaped_peak_decel(setup.ctrl_consts, standard_speed(setup) * JUDGE_RISE_S,
                                     JUDGE_RISE_S)


def judge_consts(setup: ValveSetup) -> Callable[[cascade.CtrlConsts, bool], str | None]:
    """The judge of new controller constants for this valve (a master's SDO write of its
    gains or limits): its model's standard opening with them, why not or None; the second
    argument: a fault is no reason (a tracking window's write: faulting is its job)."""
    def judged(consts: cascade.CtrlConsts, faults_allowed: bool = False) -> str | None:
        s = dataclasses.replace(setup, ctrl_consts=consts._replace(rise_min=0.0))
        why = judge(s, faults_allowed=faults_allowed)
        if why or faults_allowed:
            return why
        # and the openings shortest_rise tries, at the standard rise the new gains are held
        # to (a 9.2 mm opening with a 2 ms hold at 16 ms landed at 0.077 m/s on gains a
        # master wrote: outside attack)
        for share in RISE_SHARES:
            why = judge(s, opening=Event(time_s=0.01, valve=setup.valve.name, action="open",
                                         lift_m=share * consts.pos_limit,
                                         rise_time_s=JUDGE_RISE_S, hold_s=RISE_HOLD_S))
            if why:
                return why
        return None

    return judged


def judge(setup: ValveSetup, opening: Event | None = None, faults_allowed: bool = False
          ) -> str | None:
    """Why the emulator would not take this valve's gains (one line), or None. `opening`:
    the valve's own first opening (its scenario's), else the standard one above.
    `faults_allowed`: an opening that faults is judged by how its fault close lands (a
    tracking window of 18 counts at 1 kHz faulted each crack and landed it at 0.075 m/s; one
    of 2 faults before the valve moves and lands at 0.002)."""
    c = setup.ctrl_consts
    start = 0.01
    if opening is None:
        ev = Event(time_s=start, valve=setup.valve.name, action="open",
                   lift_m=JUDGE_LIFT_SHARE * c.pos_limit, rise_time_s=JUDGE_RISE_S,
                   hold_s=JUDGE_HOLD_S)
        whose = "its model's standard opening"
    else:
        ev = dataclasses.replace(opening, time_s=start)
        whose = "its scenario's first opening"
    lift = ev.lift_m
    events = [dataclasses.replace(ev, time_s=start + k * JUDGE_PERIOD_S)
              for k in range(JUDGE_CYCLES)]
    end = events[-1].time_s + 2 * ev.rise_time_s + ev.hold_s + 2 * c.fault_close_time + 0.02
    tr = run_setup(setup, events, end)
    x, mode = tr["x"], tr["mode"]
    seated = np.diff(tr["seatings"], prepend=tr["seatings"][0]) > 0
    seat_v = float(np.abs(tr["seat_v"][seated]).max(initial=0.0))
    what = (f"{whose} ({1e3 * lift:.2f} mm in {1e3 * ev.rise_time_s:g} ms, {JUDGE_CYCLES} "
            f"times at {1 / JUDGE_PERIOD_S:g} Hz) run on its plant with these gains")
    if not np.all(np.isfinite(x)):
        return f"{what} diverged"
    if np.any(mode == cascade.FAULT) and not faults_allowed:
        return f"{what} faulted (the loop cannot follow it)"
    last = tr["t"] >= events[-1].time_s  # the last cycle, whole
    rms = float(np.sqrt(np.mean(tr["i_cmd"][last] ** 2)))
    if rms > c.i_cont:
        # the I²t budget only delays it: a cycle's RMS current above the continuous one
        # empties any budget, and the fold-back then leaves the valve unbraked
        return (f"{what} needs {rms:.3g} A RMS over a cycle, above the continuous {c.i_cont:g} "
                "A: the I²t fold-back would leave the valve unbraked")
    if c.i_cont < c.i_peak and np.any(tr["flags"].astype(np.int64) & faults.CURRENT_FOLDBACK):
        return (f"{what} folded its current back to the continuous {c.i_cont:g} A (I²t) within "
                f"{JUDGE_CYCLES} cycles")
    if x.max() > lift + OVERSHOOT_M:
        return (f"{what} went to {1e3 * x.max():.2f} mm, more than {1e3 * OVERSHOOT_M:g} mm "
                "past its lift")
    if seat_v > SEAT_V_MAX:
        return f"{what} landed at {seat_v:.3f} m/s (at most {SEAT_V_MAX:g})"
    return None
