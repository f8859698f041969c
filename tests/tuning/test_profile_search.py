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


@pytest.fixture(scope="module")
def tuned():
    from lvvactl.tuning.profile_search import LOOP_BOX, MarginRule
    base = base_from_scenario(load_scenario("leg-10hz"), "exhaust")
    return base, search_profile(base, PAPER, n=256, box=LOOP_BOX, rule=MarginRule())


def test_loops_and_profile_tuned_together_meet_the_papers_exhaust_opening(tuned):
    """Issue 22, item 7: with the loops' gains and the acceleration feed-forward searched
    with the profile, every point held to PM >= 45 deg and GM >= 6 dB at every loop break,
    the exhaust meets the paper's peak current within 15 % and its peak velocity, lift time
    and energy within 10 % (the profile alone: +41.6 % with the others within 10 %)."""
    _, res = tuned
    best = res.best
    assert res.keeps_margins(best)
    assert abs(best.misses["peak_current_A"]) <= 0.15, best.misses
    for k in ("peak_velocity_m_per_s", "lift_time_s", "energy_cycle_J"):
        assert abs(best.misses[k]) <= 0.10, (k, best.misses)


def test_the_tuned_designs_margins_hold_on_the_tunes_full_loop_model_and_its_figures_rerun(
        tuned):
    """What the search's screen said, checked on the tune's full python-control loops
    (`breaks.loop_margins` of `loops.build_loops`, every break, with and without a tick of
    exchange delay), and the figures it printed equal to the design run on its own."""
    from lvvactl.tuning.batch import apply_case, run_case
    from lvvactl.tuning.breaks import loop_margins
    from lvvactl.tuning.linear import operating_points
    from lvvactl.tuning.loops import build_loops

    base, res = tuned
    best = res.best
    b = apply_case(base, best.case)
    hold = operating_points(b.plant, b.gas, b.lift_m)["hold"]
    for delay in (0, 1):
        ms = loop_margins(build_loops(b.plant, b.gains, hold, delay), b.plant)
        assert len(ms) == 6
        for name, m in ms.items():
            assert m.meets(45.0, 6.0), (delay, name, m.phase_margin_deg, m.gain_margin_db)
    again = run_case(base, best.case)
    for k in PAPER:
        assert again[k] == pytest.approx(best.figures[k], rel=1e-12), k
