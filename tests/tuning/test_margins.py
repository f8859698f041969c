"""Margins against an analytic loop, python-control where it is sound, and the pole check."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from lvvactl.tuning.linear import operating_point
from lvvactl.tuning.loops import current_blocks
from lvvactl.tuning.margins import closed_loop_stable, margins


def delayed_integrator(K: float, T: float, d: int) -> control.TransferFunction:
    z = control.tf([1, 0], [1], T)
    return K * T / (z - 1) / z**d


@pytest.mark.parametrize("K,d", [(500.0, 1), (200.0, 2), (900.0, 1)])
def test_delayed_integrator_has_its_analytic_margins(K, d):
    """L = K·T/(z−1)·z^-d: |L| = K·T / (2 sin(ωT/2)), ∠L = −90° − ωT(d + ½)."""
    T = 1e-3
    m = margins(delayed_integrator(K, T, d), "test")
    wc = 2 / T * math.asin(K * T / 2)
    w180 = math.pi / (2 * T * (d + 0.5))
    assert m.stable
    assert m.crossover_hz == pytest.approx(wc / (2 * math.pi), rel=1e-3)
    assert m.phase_margin_deg == pytest.approx(90 - math.degrees(wc * T * (d + 0.5)), abs=0.05)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(2 * math.sin(w180 * T / 2) /
                                                             (K * T)), abs=0.02)
    assert m.verified


def test_gain_margin_is_where_the_closed_loop_loses_stability(hold_loops):
    for loops in hold_loops.values():
        for sys in (loops.current_open, loops.velocity_open, loops.position_open):
            m = margins(sys, "x")
            k = 10 ** (m.gain_margin_db / 20)
            assert closed_loop_stable(sys, 0.98 * k)
            assert not closed_loop_stable(sys, 1.02 * k)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_agrees_with_python_control_on_the_shipped_loops(hold_loops):
    for loops in hold_loops.values():
        for sys in (loops.current_open, loops.velocity_open, loops.position_open):
            m = margins(sys, "x")
            gm, pm, *_ = control.stability_margins(sys)
            assert m.phase_margin_deg == pytest.approx(pm, abs=0.1)
            assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), abs=0.05)


def test_a_loop_that_is_not_closed_loop_stable_gets_no_margin(bases):
    """With the Stribeck slope (a negative damping) in the mass, the current loop alone has
    a slow unstable mode; python-control still quotes a gain margin, the pole check refuses."""
    p = bases["exhaust"].plant
    op = operating_point(p, None, 0.003, "x", friction_slope=True)
    closed, _ = current_blocks(p, op)
    assert np.abs(closed.poles()).max() > 1.0
    sloped = control.series(*(control.ss(s) for s in _open_with_slope(p, op)))
    m = margins(sloped, "current")
    assert not m.stable and math.isnan(m.gain_margin_db)


def _open_with_slope(p, op):  # noqa: ANN001, ANN202
    from lvvactl.tuning.linear import plant_ss

    T = 1 / p.drive.current_loop_hz
    z = control.tf([1, 0], [1], T)
    pi = p.drive.current_kp_V_per_A + p.drive.current_ki_V_per_A_s * T * z / (z - 1)
    plant = control.sample_system(plant_ss(p, op), T, "zoh")[0, 0]
    return pi, 1 / z, plant
