"""The profile search against the paper's exhaust figures (measured on the emulator).

What it must show: the shapes it searches (crack-then-accelerate, gas feed-forward, rise,
jerk) cut the worst miss well below the bench's own profile's (+56 % in peak current), and
the peak current is the figure that cannot be met with the other three: with peak velocity,
lift time and energy within 10 % the least peak current stays above the paper's 1.11 A by
more than its 15 % target. (The physical bound is 1.02 A, tests/hil/test_least_current.py:
the gap is the controller family's, not the paper's.)
"""

from __future__ import annotations

import pytest

from lvvactl.hil.scenario import load_scenario
from lvvactl.tuning.batch import base_from_scenario
from lvvactl.tuning.profile_search import search_profile

PAPER = {"peak_current_A": 1.11, "peak_velocity_m_per_s": 0.86, "lift_time_s": 12.88e-3,
         "energy_cycle_J": 0.207}


@pytest.fixture(scope="module")
def res():
    return search_profile(base_from_scenario(load_scenario("leg-10hz"), "exhaust"), PAPER,
                          n=256)


def test_search_improves_on_the_bench_profile(res):
    base = res.runs[0]
    assert base.case.get("gains.crack_lift_fraction", 0.0) == 0.0
    assert base.misses["peak_current_A"] > 0.4        # the bench's miss, +56 %
    assert res.best.worst < 0.7 * base.worst


def test_peak_current_is_the_figure_that_cannot_be_met_with_the_others(res):
    others = res.least("peak_current_A", 0.10)
    assert others is not None                   # velocity, lift time, energy: all within 10 %
    assert others.misses["peak_current_A"] > 0.15
    for fig in ("peak_velocity_m_per_s", "lift_time_s", "energy_cycle_J"):
        assert res.least(fig, 0.15) is None or abs(
            res.least(fig, 0.15).misses["peak_current_A"]) <= 0.15


def test_deterministic(res):
    again = search_profile(base_from_scenario(load_scenario("leg-10hz"), "exhaust"), PAPER,
                           n=256)
    assert again.best.case == res.best.case
