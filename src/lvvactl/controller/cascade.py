"""The controller tick: trajectory -> position loop (+Vff) -> velocity PI (+Aff) -> current.

One call per control period, in this order:
  1. feedback: encoder counts -> position; age check (stale feedback latches a fault);
  2. velocity estimate from count differences, low-passed;
  3. mode logic: auto-close after the hold, landing, faults;
  4. reference (x, ẋ, ẍ) from the trajectory;
  5. position loop: v_cmd = Vff·ẋ_ref + Pp·(x_ref − x); following-error check;
  6. velocity loop: i_cmd = PI(v_cmd − v) + Aff·ẍ_ref, clamped at the I²t-limited current;
  7. on the seat the loops rest and a small holding current presses the valve down.
The controller sees only the encoder counts the feedback frame carries (the frame's measured
current is the drive's; the cascade does not use it); it never imports the plant.

State: two arrays, floats `s` (slots named by FLOAT_STATE) and integers `si` (INT_STATE: the
mode, the fault flags, the tick), from `ctrl_state()`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from lvvactl.controller import faults
from lvvactl.controller.gains import ControllerGains
from lvvactl.controller.pid import lowpass_alpha, pi_step
from lvvactl.controller.trajectory import evaluate_shaped
from lvvactl.protocol.enums import ControllerState, TriggerAction

# Modes and trigger actions are the protocol's numbers (the status frame carries the mode).
SEATED, OPENING, OPEN, CLOSING, FAULT = (int(m) for m in ControllerState)
OPEN_ACTION, CLOSE_ACTION = int(TriggerAction.OPEN), int(TriggerAction.CLOSE)

FLOAT_STATE = ("x_est", "x_prev", "v_est", "integ", "i2t", "tj_x0", "tj_x1", "tj_t0", "tj_t",
               "close_at", "close_rise", "x_ref", "v_ref", "a_ref", "follow", "i_cmd", "x_top",
               "csp_a", "csp_xe", "csp_ve", "csp_te")
# csp: the reference is a master's set-point segment (cyclic synchronous position, CiA 402
# mode 8: `csp`), not the trajectory generator's S-curve
INT_STATE = ("mode", "flags", "tick", "fb_age", "primed", "csp")
(X_EST, X_PREV, V_EST, INTEG, I2T, TJ_X0, TJ_X1, TJ_T0, TJ_T, CLOSE_AT, CLOSE_RISE, X_REF,
 V_REF, A_REF, FOLLOW, I_CMD, X_TOP, CSP_A, CSP_XE, CSP_VE, CSP_TE) = range(len(FLOAT_STATE))
MODE, FLAGS, TICK, FB_AGE, PRIMED, CSP = range(len(INT_STATE))
# What the controller reports per tick beside the plant's trace (lockstep merges it in).
RECORD = ("x_ref", "v_ref", "mode", "flags")

NEVER = 1e300
# a valve moving slower than this lands as a normal close does (0.01-0.02 m/s): at rest for
# the fault's hold, and no hurry for the drive's approach rule (hil/drive_guard.py), assumed
LANDING_SPEED_M_PER_S = 0.02


class CtrlConsts(NamedTuple):
    dt: float
    pos_gain: float
    vel_gain: float
    vel_int_gain: float
    vel_ff: float
    acc_ff: float
    vel_alpha: float
    i_peak: float
    i_cont: float
    i2t_budget: float
    follow_limit: float
    pos_limit: float
    i_hold: float
    seat_band: float
    landing_depth: float
    fb_timeout_ticks: int
    fault_close_time: float
    enc_res: float
    cruise_fraction: float
    jerk_fraction: float
    crack_lift_fraction: float
    crack_time_fraction: float
    gas_ff: float
    gas_ff_decay: float
    # the shortest rise [s] the gains are proven to follow (hil.gains_judge.shortest_rise, set
    # by the harness once the gains are judged; 0: none): an opening faster is refused, a
    # close that fast is slowed to it. Before, any lift inside the position limit was taken
    # whatever its rise: on the model 9.2 mm in 3-10 ms ran the exhaust valve into its open
    # stop (9.6-9.9 mm against 9.5 mm) and 5 mm in 8-14 ms landed it at 0.2-1.3 m/s
    rise_min: float = 0.0


# half the trigger frame's rise resolution (10 us): a rise carried by the frame is not refused
# for its rounding
RISE_SLACK_S = 5e-6
# the smallest LEG opening [m]: 100 counts of the 1 um encoder, five 0.02 mm seat bands (a
# 0.05 mm trigger frame was taken and the valve never moved, while a scenario's was refused)
MIN_LIFT_M = 1e-4


def ctrl_consts(g: ControllerGains, encoder_resolution_m: float) -> CtrlConsts:
    """The compiled tick's constants from a gains record (limits as the record has them: the
    harness's valve setup reconciles them with the drive and the protocol first)."""
    dt = g.control_period_s
    return CtrlConsts(
        dt=dt, pos_gain=g.pos_gain_1_per_s, vel_gain=g.vel_gain_A_s_per_m,
        vel_int_gain=g.vel_integrator_gain_A_per_m, vel_ff=g.vel_ff,
        acc_ff=g.acc_ff_A_s2_per_m, vel_alpha=lowpass_alpha(g.vel_filter_hz, dt),
        i_peak=g.current_limit_A, i_cont=g.continuous_current_A,
        i2t_budget=(g.current_limit_A**2 - g.continuous_current_A**2) * g.peak_current_time_s,
        follow_limit=g.following_error_limit_m, pos_limit=g.position_limit_m,
        i_hold=g.holding_current_A, seat_band=g.seat_band_m, landing_depth=g.landing_depth_m,
        fb_timeout_ticks=max(1, round(g.feedback_timeout_s / dt)),
        fault_close_time=g.fault_close_time_s, enc_res=encoder_resolution_m,
        cruise_fraction=g.cruise_fraction, jerk_fraction=g.jerk_fraction,
        crack_lift_fraction=g.crack_lift_fraction, crack_time_fraction=g.crack_time_fraction,
        gas_ff=g.gas_ff_A, gas_ff_decay=g.gas_ff_decay_lift_m,
    )


def ctrl_state() -> tuple[np.ndarray, np.ndarray]:
    """A controller at rest on the seat: (floats, integers)."""
    s = np.zeros(len(FLOAT_STATE))
    s[CLOSE_AT] = NEVER
    return s, np.zeros(len(INT_STATE), np.int64)


def shaped_peak_decel(c: CtrlConsts, lift: float, rise: float) -> float:
    """The largest |acceleration| [m/s²] of a move of `lift` [m] over `rise` [s] as the
    trajectory generator shapes it with `c`'s fractions (401 samples of the move).

    >>> from lvvactl.hil.assemble import setups_for
    >>> from lvvactl.hil.scenario import load_scenario
    >>> c = setups_for(load_scenario("exhaust-1khz"))[0].ctrl_consts
    >>> 50.0 < shaped_peak_decel(c, 5.52e-3, 0.016) < 200.0
    True
    """
    return max(abs(evaluate_shaped(lift, 0.0, 0.0, rise, c.cruise_fraction, c.jerk_fraction,
                                   c.crack_lift_fraction, c.crack_time_fraction,
                                   rise * k / 400)[2]) for k in range(401))


@njit(cache=True)
def record(s: np.ndarray, si: np.ndarray, out: np.ndarray) -> None:
    """This tick's RECORD channels into `out` (as floats, for a trace row)."""
    out[0] = s[X_REF]
    out[1] = s[V_REF]
    out[2] = si[MODE]
    out[3] = si[FLAGS]


@njit(cache=True)
def _plan(s: np.ndarray, x1: float, t0: float, duration: float) -> None:
    s[TJ_X0] = s[X_REF]
    s[TJ_X1] = x1
    s[TJ_T0] = t0
    s[TJ_T] = duration


@njit(cache=True)
def trigger(s: np.ndarray, si: np.ndarray, c: CtrlConsts, action: int, lift: float,
            rise: float, hold: float) -> bool:
    """Apply a LEG trigger now; returns False (and flags) if it is refused: an opening outside
    the stroke (below MIN_LIFT_M or past the position limit), faster than `c.rise_min`, or
    while the valve is opening or closing (the S-curve plans from the reference at rest: one
    taken while the valve closed reversed it onto the open stop, 9.74 mm against 9.5, and a
    re-trigger while opening landed it at 0.14 m/s, outside attack); a close faster than
    rise_min is slowed to it (refusing it would leave the valve open)."""
    if si[MODE] == FAULT:
        return False
    if action == OPEN_ACTION and (si[MODE] == OPENING or si[MODE] == CLOSING
                                  or lift < MIN_LIFT_M):
        si[FLAGS] |= faults.TRIGGER_REJECTED
        return False
    return move(s, si, c, action, lift, rise, hold)


@njit(cache=True)
def move(s: np.ndarray, si: np.ndarray, c: CtrlConsts, action: int, lift: float,
         rise: float, hold: float) -> bool:
    """A move the firmware plans itself (profile position, a halt): as a trigger, but taken
    in any mode out of FAULT and at any lift in the stroke (the device's own planning keeps
    it to what the loop follows: controller/device.py)."""
    t = si[TICK] * c.dt
    if si[MODE] == FAULT:
        return False
    si[CSP] = 0  # the trajectory generator's move from here
    if action == OPEN_ACTION:
        if (not (0.0 < lift <= c.pos_limit) or rise <= 0.0 or hold < 0.0
                or rise < c.rise_min - RISE_SLACK_S):
            si[FLAGS] |= faults.TRIGGER_REJECTED
            return False
        if si[MODE] == SEATED:
            s[X_REF] = max(s[X_EST], 0.0)
            s[INTEG] = 0.0
            s[X_TOP] = 0.0
        _plan(s, lift, t, rise)
        si[MODE] = OPENING
        s[CLOSE_RISE] = rise
        s[CLOSE_AT] = t + rise + hold if hold > 0.0 else NEVER
        return True
    if action == CLOSE_ACTION:
        if si[MODE] == SEATED:
            return True
        # a close of no rise is slowed to rise_min like any close too fast (refused, it left
        # the valve open at 9.2 mm: outside attack); without a proven rise, refused
        if rise <= 0.0 and c.rise_min <= 0.0:
            si[FLAGS] |= faults.TRIGGER_REJECTED
            return False
        _plan(s, -c.landing_depth, t, max(rise, c.rise_min))
        si[MODE] = CLOSING
        s[CLOSE_AT] = NEVER
        return True
    si[FLAGS] |= faults.TRIGGER_REJECTED
    return False


@njit(cache=True)
def csp(s: np.ndarray, si: np.ndarray, c: CtrlConsts, x1: float, period: float,
        v_max: float, v_set: float, accel: float, lo: float, hi: float) -> bool:
    """A cyclic synchronous position set-point (CiA 402 mode 8), taken now (the tick after its SYNC
    came: the drive's own clock). The reference runs in a straight line from where it is now (on
    the last segment, or its extrapolation; leaving the seat or a move of the generator's, from
    where the reference is) to `x1` over one interpolation `period`, at most at `v_max` (a
    segment further than that takes longer); `accel` (the set-points' second difference: the
    master's own, not the reference's change of speed, which a jittered SYNC makes a spike of: 4
    A every other tick, the valve 0.8 mm past its lift in real time) the acceleration
    feed-forward. If the next set-point is late the reference goes on at the master's own speed
    (`v_set`: the last two set-points'), slowing as they did (`accel`, never speeding up), for
    at most one more period, never outside [`lo`, `hi`], then holds (`_csp_reference`); at the
    reference's speed, a segment catching up on a burst ran on past the hold's set-point (5474
    counts for 5000, real time). From where the reference is, not from the last set-point: a
    SYNC a master sent late, or two in one period (a late master catching up), left the
    reference at a set-point it had not reached, and it jumped there.
    The firmware's safety gates are the caller's (controller/device.py: the limits, the jump a
    valve cannot follow); False (and flagged) for a set-point outside the stroke or in FAULT."""
    if si[MODE] == FAULT:
        return False
    if not (0.0 < x1 <= c.pos_limit) or period <= 0.0 or v_max <= 0.0:
        si[FLAGS] |= faults.TRIGGER_REJECTED
        return False
    t = si[TICK] * c.dt
    if si[MODE] == SEATED:
        s[X_REF] = max(s[X_EST], 0.0)
        s[INTEG] = 0.0
        s[X_TOP] = 0.0
    if si[CSP] == 1 and si[MODE] in (OPENING, OPEN):
        # a segment taken this same tick never ran: start where it did
        x0 = s[TJ_X0] if t == s[TJ_T0] else _csp_reference(s, t)[0]
    else:
        x0 = s[X_REF]
    duration = period
    if abs(x1 - x0) > v_max * period * (1.0 + 1e-9):
        duration = abs(x1 - x0) / v_max
    s[TJ_X0] = x0
    s[TJ_X1] = x1
    s[TJ_T0] = t
    s[TJ_T] = duration
    s[CSP_A] = accel
    # where a late set-point's extrapolation ends: one period on, inside the limits, and
    # never back (a set-point already outside them is not pulled in by the extrapolation)
    # at the master's speed, slowing as the master's set-points slow (their second
    # difference) until it would stop, never speeding up: at the master's speed alone, a
    # set-point late as the rise ended ran the reference 47 counts past the lift (the valve
    # 81) where the master's next set-point stopped
    s[CSP_VE] = v_set
    tau = period
    if v_set * accel < 0.0:
        tau = min(period, -v_set / accel)
    slows = accel if v_set * accel < 0.0 else 0.0
    xe = x1 + v_set * tau + 0.5 * slows * tau * tau
    s[CSP_XE] = max(min(xe, max(hi, x1)), min(lo, x1))
    # ... reached then (from the segment's start): until then the reference still moves
    s[CSP_TE] = duration + (tau if s[CSP_XE] == xe else
                            abs(s[CSP_XE] - x1) / abs(v_set) if v_set != 0.0 else 0.0)
    s[CLOSE_AT] = NEVER
    si[MODE] = OPENING
    si[CSP] = 1
    return True


@njit(cache=True)
def _csp_reference(s: np.ndarray, t: float) -> tuple[float, float, float]:
    """The CSP reference at `t`: on its segment; past its end, extrapolated at the master's
    speed CSP_VE (no acceleration) up to CSP_XE (one interpolation period at most); then
    held."""
    end = s[TJ_T0] + s[TJ_T]
    if t < end:
        # the velocity feed-forward is the slower of the master's speed (the set-points')
        # and the segment's, in the segment's direction (else none; the acceleration's
        # scaled alike): at the segment's, one catching up on a burst at twice the
        # master's flung the valve 0.45 mm past its lift as the rise ended (1 real-time run
        # in 10); at the master's, a master whose SYNCs came late (a rise of 20 set-points
        # sent over 33 ms) had the reference move at 0.6 of the speed fed forward, and the
        # valve ran 1.2 mm ahead of it, 1.1 mm past its lift (CI: 0.3 mm). The position
        # loop takes the difference (on time, as in lockstep, the three are the same)
        v = (s[TJ_X1] - s[TJ_X0]) / s[TJ_T]
        ve = s[CSP_VE]
        if v * ve <= 0.0:
            return s[TJ_X0] + v * (t - s[TJ_T0]), 0.0, 0.0
        if abs(v) < abs(ve):
            return s[TJ_X0] + v * (t - s[TJ_T0]), v, s[CSP_A] * (v / ve)
        return s[TJ_X0] + v * (t - s[TJ_T0]), ve, s[CSP_A]
    if t <= s[TJ_T0] + s[CSP_TE] + 1e-9:  # up to its end it moves (a segment taken then
        ve = s[CSP_VE]                      # starts at its speed, not at rest)
        a = s[CSP_A] if ve * s[CSP_A] < 0.0 else 0.0  # slowing as the master's did
        tau = t - end
        v = ve + a * tau
        if v * ve <= 0.0:
            return s[CSP_XE], 0.0, 0.0
        x = s[TJ_X1] + ve * tau + 0.5 * a * tau * tau
        return (min(x, s[CSP_XE]) if ve > 0.0 else max(x, s[CSP_XE])), v, a
    return s[CSP_XE], 0.0, 0.0


@njit(cache=True)
def _close_from_here(s: np.ndarray, c: CtrlConsts, t: float) -> None:
    """The fault's close: from the valve's position now to below the seat, slowly. A valve on
    its seat already has nothing to close: it is held where it is from now, and a reset may
    follow at once. (A close planned from the seat to the landing depth took the close's
    50 ms for nothing, and from a valve the gas presses deeper than that into its seat (the
    intake: 70 µm) its reference rose: the velocity integrator wound against the seat and
    pushed a seated intake 26 µm up its seat with up to 0.96 A, measured.) A valve still on its
    seat but driven open (the first tick of an opening) is leaving it, and one still moving
    faster than a landing is arriving: both get the close, not the hold (held at the seat, the
    loop pulled the valve that had left back at full strength and it landed at 0.08 m/s; the
    drive's safe close, tripped by a valve arriving at 0.2 m/s, held it, landed at once and
    handed it back: ping-pong with a stalled controller at 0.21-0.25 m/s, outside attack)."""
    s[X_REF] = s[X_EST]
    s[CLOSE_AT] = NEVER
    if s[X_EST] <= c.seat_band and s[I_CMD] <= 0.0 and abs(s[V_EST]) <= LANDING_SPEED_M_PER_S:
        _plan(s, s[X_EST], t, 0.0)
    else:
        # the reference never rises (from a valve pressed deeper than the landing depth)
        _plan(s, min(-c.landing_depth, s[X_EST]), t, c.fault_close_time)


@njit(cache=True)
def _latch(s: np.ndarray, si: np.ndarray, c: CtrlConsts, flag: int, t: float) -> None:
    si[FLAGS] |= flag
    if si[MODE] != FAULT:
        si[MODE] = FAULT
        if s[I_CMD] > 0.0:
            # bumpless: the velocity loop's integrator takes the current the valve was
            # getting, so the close starts from the load it carries. Cracking open the gas
            # force is at its largest and the opening's integrator holds little of it (reset
            # at the trigger, the current mostly feed-forward and proportional): from there a
            # fault dropped the valve onto its seat at 0.059-0.080 m/s (1 kHz) and
            # 0.051-0.058 m/s (3 kHz), seen as a CI failure and measured in
            # tests/hil/test_drive_guard.py's sweep; bumpless, 0.011-0.024 m/s. (The drive's
            # own safe close, hil/drive_guard.py, primes its integrator the same way.)
            s[INTEG] = min(max(s[I_CMD], -c.i_peak), c.i_peak)
        _close_from_here(s, c, t)


@njit(cache=True)
def latch_fault(s: np.ndarray, si: np.ndarray, c: CtrlConsts, flag: int) -> None:
    """Latch a fault seen outside the tick (the drive reporting itself disabled): the valve is
    closed along the fault's slow profile and held on its seat until a reset."""
    _latch(s, si, c, flag, si[TICK] * c.dt)


@njit(cache=True)
def follow_drive(s: np.ndarray, si: np.ndarray, c: CtrlConsts, counts: int) -> None:
    """The drive has the valve (off, or running its own safe close: hil/drive_guard.py), so
    the loop's commands are not applied: nothing of them is kept (integrator and command
    zero) and the fault's close is planned again from where the valve is now, each feedback,
    so that when the drive hands the valve back the loop's reference is where the valve is
    (on its seat: the hold). A close planned once, when the loop saw the trip, ran from the
    position it had last known (a frozen controller's: mid-rise) with the opening's current in
    its integrator; handed back before it had run out, it lifted the seated valve towards that
    reference and dropped it at 0.05-0.08 m/s (outside attack, 3 kHz, repeated stops)."""
    s[X_EST] = counts * c.enc_res
    s[INTEG] = 0.0
    s[I_CMD] = 0.0
    _close_from_here(s, c, si[TICK] * c.dt)


@njit(cache=True)
def _seated(s: np.ndarray, si: np.ndarray, c: CtrlConsts) -> bool:
    """The close has run its course and the valve is on its seat."""
    return si[TICK] * c.dt >= s[TJ_T0] + s[TJ_T] and s[X_EST] <= c.seat_band


@njit(cache=True)
def fault_closed(s: np.ndarray, si: np.ndarray, c: CtrlConsts) -> bool:
    """In FAULT, its close landed on the seat with fresh feedback: a reset is taken."""
    return si[MODE] == FAULT and si[FB_AGE] < c.fb_timeout_ticks and _seated(s, si, c)


@njit(cache=True)
def reset(s: np.ndarray, si: np.ndarray, c: CtrlConsts) -> bool:
    """Fault reset (CiA 402 controlword bit 7): clears the flags and returns to SEATED once the
    fault's close has landed, with fresh feedback; True if the controller is out of FAULT.
    Before that it is refused (False); a close that ended off the seat starts again from
    where the valve is, so repeated resets bring it down."""
    if si[MODE] != FAULT:
        si[FLAGS] &= faults.LATCHING  # warnings go; nothing latched outside FAULT
        return True
    if si[FB_AGE] >= c.fb_timeout_ticks:
        return False
    if not _seated(s, si, c):
        if si[TICK] * c.dt >= s[TJ_T0] + s[TJ_T]:
            _close_from_here(s, c, si[TICK] * c.dt)
        return False
    si[FLAGS] = 0
    si[MODE] = SEATED
    s[INTEG] = 0.0
    s[CLOSE_AT] = NEVER
    s[X_REF] = 0.0
    s[V_REF] = 0.0
    s[A_REF] = 0.0
    s[FOLLOW] = 0.0
    return True


@njit(cache=True)
def step(s: np.ndarray, si: np.ndarray, c: CtrlConsts, counts: int, fresh: bool) -> float:
    """One control period; returns the current command [A]."""
    t = si[TICK] * c.dt
    si[TICK] += 1
    # 1. feedback and its age: without it there is nothing to close on, so no current, and the
    # fault's close is planned again from wherever the valve is when feedback returns
    was_lost = si[FB_AGE] >= c.fb_timeout_ticks
    si[FB_AGE] = 0 if fresh else si[FB_AGE] + 1
    if si[FB_AGE] >= c.fb_timeout_ticks:
        _latch(s, si, c, faults.FEEDBACK_LOST, t)
        s[I_CMD] = 0.0
        return 0.0
    x = counts * c.enc_res
    if was_lost:
        si[PRIMED] = 0  # the old position says nothing about the velocity now
        s[INTEG] = 0.0
        s[V_EST] = 0.0
        s[X_EST] = x
        _close_from_here(s, c, t)
    # 2. velocity from count differences (the first sample only primes the difference)
    if si[PRIMED] == 0:
        si[PRIMED] = 1
        s[X_PREV] = x
    s[V_EST] += c.vel_alpha * ((x - s[X_PREV]) / c.dt - s[V_EST])
    s[X_PREV] = x
    s[X_EST] = x
    # 3. mode logic
    mode = si[MODE]
    if mode == OPENING and t >= s[TJ_T0] + s[TJ_T]:
        si[MODE] = mode = OPEN
    if mode in (OPENING, OPEN) and t >= s[CLOSE_AT]:
        _plan(s, -c.landing_depth, t, s[CLOSE_RISE])
        si[MODE] = mode = CLOSING
        s[CLOSE_AT] = NEVER
    if mode in (CLOSING, FAULT) and t >= s[TJ_T0] + s[TJ_T] and x <= c.seat_band:
        if mode == CLOSING:
            si[MODE] = mode = SEATED
        s[INTEG] = 0.0
        s[X_REF] = 0.0
        s[V_REF] = 0.0
        s[A_REF] = 0.0
        s[FOLLOW] = 0.0
        s[I_CMD] = -c.i_hold
        return -c.i_hold
    if mode == SEATED and not (fresh and x > c.follow_limit):
        s[I_CMD] = -c.i_hold
        s[FOLLOW] = 0.0
        return -c.i_hold
    if mode == SEATED:
        # off its seat by more than the following-error limit with nothing asked: something
        # else drives the coil (issue 18: a stranger's commands held a "seated" valve at its
        # stop, and the holding current then slammed it onto the seat at 0.33-0.58 m/s).
        # A fault: closed along the slow profile from where it is
        _latch(s, si, c, faults.FOLLOWING_ERROR, t)
        mode = FAULT
    if mode == FAULT and t >= s[TJ_T0] + s[TJ_T] and x > c.seat_band + c.follow_limit:
        # off its seat again after the fault's close had landed it: the close again, from here
        # (the reference at the landing depth would pull it down at the loop's full speed)
        _close_from_here(s, c, t)
    # 4. reference
    if si[CSP] == 1 and mode in (OPENING, OPEN):
        xr, vr, ar = _csp_reference(s, t)
    else:
        xr, vr, ar = evaluate_shaped(s[TJ_X0], s[TJ_X1], s[TJ_T0], s[TJ_T], c.cruise_fraction,
                                     c.jerk_fraction, c.crack_lift_fraction,
                                     c.crack_time_fraction, t)
    s[X_REF], s[V_REF], s[A_REF] = xr, vr, ar
    # 5. position loop and its watchdogs
    err = xr - x
    s[FOLLOW] = err
    # judged on a measured position only: on a missing sample the reference moves on while x
    # holds, so a rising valve whose feedback stopped would blame a following error (seen at
    # CI: a plant killed mid-rise) for what the watchdog then finds is lost feedback
    if mode != FAULT and fresh:
        if abs(err) > c.follow_limit:
            _latch(s, si, c, faults.FOLLOWING_ERROR, t)
        elif x > c.pos_limit + c.follow_limit:
            _latch(s, si, c, faults.POSITION_LIMIT, t)
        if si[MODE] == FAULT:
            # latched this tick: the fault's close starts now, from the valve (`_latch`
            # planned it from here), not from the reference it could not follow: judged on
            # that one, the latching tick commanded +5.1 A towards the runaway reference
            xr, vr, ar = evaluate_shaped(s[TJ_X0], s[TJ_X1], s[TJ_T0], s[TJ_T],
                                         c.cruise_fraction, c.jerk_fraction,
                                         c.crack_lift_fraction, c.crack_time_fraction, t)
            s[X_REF], s[V_REF], s[A_REF] = xr, vr, ar
            err = xr - x
    v_cmd = c.vel_ff * vr + c.pos_gain * err
    # 6. velocity loop, current limit with I²t fold-back
    limit = c.i_peak
    if s[I2T] >= c.i2t_budget:
        limit = c.i_cont
        si[FLAGS] |= faults.CURRENT_FOLDBACK
    ff = c.acc_ff * ar
    if c.gas_ff > 0.0 and mode in (OPENING, OPEN):
        # the gas force's feed-forward: the pressure difference at opening (scenario or
        # sensor) decaying with the largest lift reached, as the plant's gas load does
        s[X_TOP] = max(s[X_TOP], x)
        ff += c.gas_ff * np.exp(-s[X_TOP] / c.gas_ff_decay)
    i_cmd, integ, _ = pi_step(v_cmd - s[V_EST], s[INTEG], c.vel_gain, c.vel_int_gain, c.dt,
                              ff, limit)
    s[INTEG] = integ
    s[I2T] = max(s[I2T] + (i_cmd * i_cmd - c.i_cont * c.i_cont) * c.dt, 0.0)
    s[I_CMD] = i_cmd
    return i_cmd
