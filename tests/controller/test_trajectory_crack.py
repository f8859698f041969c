"""The crack-then-accelerate opening: a slow crack move plus the main move, both S-curves.

Expectations from the construction, not from the code's own numbers: the move ends at its
lift at its duration, never runs backwards, has a continuous velocity, starts gentler than the
single S-curve (its first acceleration is the crack move's, q·d over τ·T) and leaves closing
moves and q = 0 exactly as they were.
"""

from __future__ import annotations

import numpy as np
import pytest

from lvvactl.controller.trajectory import evaluate, evaluate_shaped, peak_acceleration

D, T = 6.24e-3, 0.016


def _samples(q: float, tau: float, jerk: float = 0.3, x0: float = 0.0, x1: float = D,
             n: int = 20001) -> np.ndarray:
    ts = np.linspace(-1e-3, T + 1e-3, n)
    return ts, np.array([evaluate_shaped(x0, x1, 0.0, T, 0.0, jerk, q, tau, t) for t in ts])


@pytest.mark.parametrize("q,tau", [(0.03, 0.2), (0.1, 0.4), (0.5, 1.0)])
def test_ends_at_the_lift_monotone_and_continuous(q, tau):
    ts, xva = _samples(q, tau)
    x, v = xva[:, 0], xva[:, 1]
    assert x[0] == 0.0 and x[-1] == pytest.approx(D, abs=1e-12)
    assert np.all(np.diff(x) >= -1e-15) and np.all(v >= -1e-12)
    dt = ts[1] - ts[0]
    # velocity continuous: no step larger than the largest acceleration allows in one sample
    assert np.abs(np.diff(v)).max() <= np.abs(xva[:, 2]).max() * dt * 1.01
    # position is the integral of the velocity
    assert np.trapezoid(v, ts) == pytest.approx(D, rel=1e-3)


def test_starts_gentler_than_the_single_s_curve():
    q, tau, jerk = 0.03, 0.4, 0.3
    a_crack = peak_acceleration(q * D, tau * T, 0.0, jerk)
    a_single = peak_acceleration(D, T, 0.0, jerk)
    ts, xva = _samples(q, tau, jerk)
    early = (ts > 0) & (ts < 0.25 * tau * T)  # before the main move starts at τT/2
    assert np.abs(xva[early, 2]).max() == pytest.approx(a_crack, rel=1e-6)
    assert a_crack < 0.5 * a_single


def test_off_and_closing_moves_are_the_plain_s_curve_bit_for_bit():
    for t in np.linspace(-1e-3, T + 1e-3, 997):
        plain = evaluate(0.0, D, 0.0, T, 0.1, 0.3, t)
        assert evaluate_shaped(0.0, D, 0.0, T, 0.1, 0.3, 0.0, 0.3, t) == plain
        down = evaluate(D, -2e-5, 0.0, T, 0.1, 0.3, t)
        assert evaluate_shaped(D, -2e-5, 0.0, T, 0.1, 0.3, 0.1, 0.3, t) == down
