"""Small reusable blocks: a PI with clamp anti-windup, a first-order low-pass."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def pi_step(err: float, integ: float, kp: float, ki: float, dt: float, feedforward: float,
            limit: float) -> tuple[float, float, bool]:
    """PI plus feed-forward, clamped at ±limit; returns (output, integrator, saturated).

    The integrator stops while the output is saturated in the direction the error pushes,
    so it cannot wind up against the current limit.
    """
    raw = kp * err + integ + feedforward
    out = min(max(raw, -limit), limit)
    saturated = out != raw
    if not saturated or (raw > 0.0) != (err > 0.0):
        integ += ki * err * dt
    return out, integ, saturated


def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """Smoothing factor of a discrete first-order low-pass (exact pole placement)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)
