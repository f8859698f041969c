"""The exhaust's printed peak-current bound, recomputed from the plant file and the gas profile.

The bound the bench prints (`lvvactl.hil.least_current`) is checked three ways against numbers
worked out here from the YAML files themselves (not from the parsed records the bound reads):
a time-stepped point mass under the best bang-bang force finds the same least force; no S-curve
of the controller's family (any jerk or cruise share) needs less; and the paper's 1.11 A is
above it, so the paper's exhaust figures are not shown inconsistent by this model (the issue's
hand estimate: max(m·v²/L, F_gas)/kf ≈ 1.0 A).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvvactl.controller.trajectory import evaluate
from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.bench import current_bound, paper_figures, run_bench
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.setup import setup_valve

ROOT = Path(__file__).resolve().parents[2]
V_PEAK, LIFT = 0.86, 6.24e-3          # the paper's exhaust figures


def _v(node):  # noqa: ANN001, ANN202
    return node["value"] if isinstance(node, dict) else node


@pytest.fixture(scope="module")
def raw():
    """The exhaust's loads straight from plant/exhaust.yaml and the scenario's gas entry."""
    plant = yaml.safe_load((ROOT / "plant" / "exhaust.yaml").read_text())
    sc = yaml.safe_load((ROOT / "hil" / "scenarios" / "leg-10hz.yaml").read_text())
    gas = next(v["gas"] for v in sc["valves"] if v["name"] == "exhaust")
    fr = plant["friction"]
    seal_per_pa = (_v(fr["seal_coefficient"]) * math.pi * _v(fr["rod_diameter_m"])
                   * _v(fr["seal_contact_length_m"]))
    p0, lam, area = _v(gas["pressure_difference_Pa"]), _v(gas["decay_lift_m"]), _v(
        plant["valve_area_m2"])
    assert gas["profile"] == "decay_with_lift"

    def load(x: float) -> float:  # gas + seal + sliding friction, against opening
        p = p0 * math.exp(-x / lam)
        return p * area + seal_per_pa * p + _v(fr["dynamic_N"])

    return {"m": _v(plant["mechanics"]["moving_mass_kg"]), "load": load,
            "kf": _v(plant["coils"][0]["force_constant_N_per_A"]),
            "crack": p0 * area + seal_per_pa * p0 + _v(fr["static_N"])}


def _bang_bang(force: float, x_switch: float, m: float, load, dt: float = 2e-6
               ) -> tuple[float, float]:
    """Full force to x_switch, full reverse force until the valve stops: (peak v, stop x)."""
    x = v = vmax = 0.0
    while True:
        f = force if x < x_switch else -force
        v += (f - load(x)) / m * dt
        if v <= 0.0:
            return vmax, x
        x += v * dt
        vmax = max(vmax, v)


def _least_force(raw) -> float:  # noqa: ANN001
    """Least bang-bang force that reaches V_PEAK and stops within LIFT (nested bisection)."""
    m, load = raw["m"], raw["load"]

    def best_peak(force: float) -> float:  # switch so that it stops at the lift
        lo, hi = 0.0, LIFT
        for _ in range(22):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _bang_bang(force, mid, m, load)[1] < LIFT else (lo, mid)
        return _bang_bang(force, lo, m, load)[0]

    lo, hi = 10.0, 60.0
    for _ in range(18):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if best_peak(mid) < V_PEAK else (lo, mid)
    return max(hi, raw["crack"])


@pytest.fixture(scope="module")
def bound():
    sc = load_scenario("leg-10hz")
    valve = next(v for v in sc.valves if v.name == "exhaust")
    return current_bound(setup_valve(valve, sc.path), paper_figures()["operating_point"][
        "exhaust"], valve.gas)


def test_bound_matches_a_time_stepped_bang_bang(raw, bound):
    force = _least_force(raw)
    assert bound.force_N == pytest.approx(force, rel=0.005)
    assert bound.current_A == pytest.approx(force / raw["kf"], rel=0.005)
    # the loadless figure the old note printed, and the crack force at opening
    assert bound.inertial_force_N == pytest.approx(raw["m"] * V_PEAK**2 / LIFT, rel=1e-6)
    assert bound.crack_force_N == pytest.approx(raw["crack"], rel=1e-6)


def test_no_s_curve_of_the_controllers_family_needs_less(raw, bound):
    """Each S-curve that reaches the paper's peak velocity within the lift: its peak force
    m·a + R(x) (the loads at the reference's position) is at least the bound."""
    m, load = raw["m"], raw["load"]
    least = math.inf
    for jerk in (0.0, 0.3, 0.6, 1.0):
        for cruise in (0.0, 0.2, 0.4):
            # the rise time giving the paper's peak velocity: v = 2L / (T (1 + c))
            rise = 2 * LIFT / (V_PEAK * (1 + cruise))
            ts = np.linspace(0.0, rise, 4000)
            xva = np.array([evaluate(0.0, LIFT, 0.0, rise, cruise, jerk, t) for t in ts])
            need = max(abs(m * a + (load(x) if v > 0 else 0.0)) for x, v, a in xva)
            least = min(least, need)
    assert least >= bound.force_N * 0.999
    assert least > bound.force_N * 1.2   # the S-curves are far from the bang-bang's least


def test_paper_peak_current_is_above_the_bound(bound):
    """The paper's 1.11 A exceeds the least any profile needs (≈ 1.0 A): the old printed
    explanation (≥ 1.54 A, gas at full strength while accelerating) does not hold."""
    assert 0.95 < bound.current_A < 1.11


def test_the_printed_note_carries_the_recomputed_bound(raw):
    sc = load_scenario("leg-10hz")
    report = run_bench(sc, run_scenario(sc), extras=False)
    note = next(n for n in report.notes if n.startswith("exhaust:"))
    printed = float(re.search(r"at least ([0-9.]+) A", note).group(1))
    assert printed == pytest.approx(_least_force(raw) / raw["kf"], abs=0.006)
    assert "paper is consistent" in note and "not all consistent" not in note
    at = report.current_bounds["exhaust"]["peak_at"]
    assert at["x_m"] < 0.5e-3   # the emulated peak is at cracking, not at full acceleration
