"""The search: feasible, better than the start by its objective, caps honoured."""

from __future__ import annotations

import dataclasses
import math

import pytest

from lvvactl.tuning.batch import run_case, run_chunk
from lvvactl.tuning.limits import rise_limits
from lvvactl.tuning.search import Constraints, gains_case, search, violations


@pytest.fixture(scope="module")
def exhaust_lift(bases, points):
    b = bases["exhaust"]
    lim = rise_limits(b.plant, b.gas, b.gains, b.lift_m, 15.0, 60.0)
    return search(b, points["exhaust"]["hold"], "lift-time", Constraints(), lim.shortest_s,
                  b.rise_time_s, run_chunk, seed=1)


def test_lift_time_search_beats_the_start_and_keeps_every_constraint(bases, exhaust_lift):
    res = exhaust_lift
    assert res.start.feasible and res.best is not None and res.best.feasible
    assert res.best.figures["lift_time_s"] < 0.9 * res.start.figures["lift_time_s"]
    assert all(m.meets(45.0, 6.0) for m in res.best.margins.values())
    # the winner rerun on its own gives the same figures and breaks nothing
    b = bases["exhaust"]
    again = run_case(b, gains_case(res.best.gains, res.best.rise_time_s, res.best.hold_s))
    assert again == pytest.approx(res.best.figures, nan_ok=True)
    assert violations(again, Constraints()) == []
    # the opening duration (rise + hold) is the scenario's
    assert res.best.rise_time_s + res.best.hold_s == pytest.approx(b.rise_time_s + b.hold_s)


def test_a_binding_constraint_is_named_in_the_search_record(exhaust_lift):
    assert exhaust_lift.binding, "a lift-time search must run into some constraint"
    assert exhaust_lift.runs > exhaust_lift.feasible_runs > 0


def test_energy_search_stays_under_its_lift_time_cap(bases, points):
    b = bases["exhaust"]
    cap = 1.02 * run_case(b)["lift_time_s"]
    c = dataclasses.replace(Constraints(), max_lift_time_s=cap)
    res = search(b, points["exhaust"]["hold"], "energy", c, 0.9 * b.rise_time_s,
                 1.2 * b.rise_time_s, run_chunk, seed=2)
    assert res.best is not None and res.best.figures["lift_time_s"] <= cap
    assert res.best.figures["energy_cycle_J"] <= res.start.figures["energy_cycle_J"]
    assert math.isfinite(res.best.figures["energy_cycle_J"])
