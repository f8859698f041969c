"""Trajectory generator: a jerk-limited S-curve move of distance d in a set time T.

Like the Copley drive's profiles: accelerate, cruise, decelerate, mirrored about T/2.
`cruise_fraction` c is the share of T spent at constant velocity (peak velocity
2d / (T·(1 + c))); `jerk_fraction` r is the share of each acceleration phase spent ramping the
acceleration at constant jerk (r = 0: the trapezoidal-velocity move of the drive's "trap"
mode; r = 1: all jerk). Plan once, evaluate at any time; acceleration × mass / force constant
is the current feed-forward.

Crack-then-accelerate (`crack_lift_fraction` q > 0, opening moves only): the sum of two moves
of this same shape, a slow crack move of q·d over the first τ·T (`crack_time_fraction` τ),
where the gas pressure difference acts and decays, and the main move of (1 − q)·d from τ·T/2
to T. The valve leaves its seat gently against the gas force and accelerates hard once it
has decayed; both parts are jerk-limited and monotone, so is their sum, which ends at d at T.
Closing moves and q = 0 keep the single move, bit for bit.
"""

from __future__ import annotations

from numba import njit


def peak_velocity(distance: float, duration: float, cruise_fraction: float) -> float:
    return 2.0 * abs(distance) / (duration * (1.0 + cruise_fraction))


def peak_acceleration(distance: float, duration: float, cruise_fraction: float,
                      jerk_fraction: float) -> float:
    ta = duration * (1.0 - cruise_fraction) / 2.0
    return peak_velocity(distance, duration, cruise_fraction) / (ta * (1.0 - jerk_fraction / 2))


@njit(cache=True)
def _first_half(t: float, ta: float, amax: float, tr: float) -> tuple[float, float, float]:
    """Unit move's first half: the acceleration pulse on [0, ta] (ramps tr), then cruise."""
    if tr > 0.0 and t <= tr:
        j = amax / tr
        return j * t**3 / 6.0, j * t * t / 2.0, j * t
    v1 = amax * tr / 2.0
    x1 = amax * tr * tr / 6.0
    t2 = ta - tr
    if t <= t2:
        u = t - tr
        return x1 + v1 * u + amax * u * u / 2.0, v1 + amax * u, amax
    v2 = v1 + amax * (t2 - tr)
    x2 = x1 + v1 * (t2 - tr) + amax * (t2 - tr) ** 2 / 2.0
    j = amax / tr if tr > 0.0 else 0.0
    if t <= ta:
        u = t - t2
        return (x2 + v2 * u + amax * u * u / 2.0 - j * u**3 / 6.0,
                v2 + amax * u - j * u * u / 2.0, amax - j * u)
    u = tr
    x3 = x2 + v2 * u + amax * u * u / 2.0 - j * u**3 / 6.0
    v3 = v2 + amax * u - j * u * u / 2.0
    return x3 + v3 * (t - ta), v3, 0.0


@njit(cache=True)
def evaluate(x0: float, x1: float, t0: float, duration: float, cruise_fraction: float,
             jerk_fraction: float, t: float) -> tuple[float, float, float]:
    """(position, velocity, acceleration) of the move at time t (held at the ends)."""
    if t <= t0:
        return x0, 0.0, 0.0
    if t >= t0 + duration:
        return x1, 0.0, 0.0
    d = x1 - x0
    ta = duration * (1.0 - cruise_fraction) / 2.0
    vmax = 2.0 / (duration * (1.0 + cruise_fraction))
    r = jerk_fraction
    if r * ta / 2.0 < 1e-9 * duration:  # a vanishing ramp is no ramp: its jerk would overflow
        r = 0.0  # (and the acceleration is the trapezoid's, or the move would miss its end)
    amax = vmax / (ta * (1.0 - r / 2.0))
    tr = r * ta / 2.0
    tau = t - t0
    if tau <= duration / 2.0:
        p, v, a = _first_half(tau, ta, amax, tr)
        return x0 + d * p, d * v, d * a
    p, v, a = _first_half(duration - tau, ta, amax, tr)
    return x1 - d * p, d * v, -d * a


@njit(cache=True)
def evaluate_shaped(x0: float, x1: float, t0: float, duration: float, cruise_fraction: float,
                    jerk_fraction: float, crack_lift_fraction: float, crack_time_fraction: float,
                    t: float) -> tuple[float, float, float]:
    """`evaluate`, or the crack-then-accelerate move for an opening with q > 0."""
    if crack_lift_fraction <= 0.0 or x1 <= x0:
        return evaluate(x0, x1, t0, duration, cruise_fraction, jerk_fraction, t)
    xc = x0 + crack_lift_fraction * (x1 - x0)
    tc = crack_time_fraction * duration
    p1, v1, a1 = evaluate(0.0, xc - x0, t0, tc, cruise_fraction, jerk_fraction, t)
    p2, v2, a2 = evaluate(0.0, x1 - xc, t0 + 0.5 * tc, duration - 0.5 * tc, cruise_fraction,
                          jerk_fraction, t)
    return x0 + p1 + p2, v1 + v2, a1 + a2
