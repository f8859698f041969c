"""The energy/lift-time front, the paper's finding on it, and the spread and grid cases."""

from __future__ import annotations

import numpy as np
import pytest

from lvvactl.errors import ConfigError
from lvvactl.tuning import spread, tradeoff
from lvvactl.tuning.batch import apply_case, run_chunk
from lvvactl.tuning.search import Constraints


@pytest.fixture(scope="module")
def intake_rows(bases):
    return tradeoff.runs(bases["intake"], Constraints(), run_chunk, n_rise=6)


def test_more_energy_buys_a_shorter_lift(intake_rows):
    for direction in tradeoff.DIRECTIONS:
        fr = tradeoff.front(intake_rows, direction)
        t_key, e_key = tradeoff.DIRECTIONS[direction]
        assert len(fr) >= 3
        assert np.all(np.diff([r[t_key] for r in fr]) > 0)
        assert np.all(np.diff([r[e_key] for r in fr]) < 0)


def test_the_gas_load_makes_opening_dearer_than_closing(intake_rows):
    def pair(gas):  # noqa: ANN001, ANN202
        rows = [r for r in intake_rows if r["gas"] == gas and r["design"] == "as given"
                and r["feasible"]]
        return (np.array([r["energy_open_J"] for r in rows]),
                np.array([r["energy_close_J"] for r in rows]))

    open_, close = pair("operating")
    assert np.all(open_ > 1.2 * close)
    open0, close0 = pair("0 bar")
    assert np.allclose(open0, close0, rtol=0.25)  # without gas the strokes cost about alike


def test_spread_is_reproducible_and_moves_the_right_values(bases):
    c1, d1 = spread.spread_cases(20, spread.Spread(), seed=5)
    c2, _ = spread.spread_cases(20, spread.Spread(), seed=5)
    assert c1 == c2
    hot = max(range(20), key=lambda k: d1[k]["coil_temp_C"])
    r = apply_case(bases["exhaust"], c1[hot])
    assert r.plant.coils[0].resistance_ohm == pytest.approx(
        bases["exhaust"].plant.coils[0].resistance_ohm * d1[hot]["resistance_factor"])
    assert r.plant.coils[0].back_emf_V_s_per_m / r.plant.coils[0].force_constant_N_per_A == (
        pytest.approx(1.0))
    table = spread.rows(d1, run_chunk(bases["exhaust"], c1), Constraints())
    s = spread.summary(table)
    assert s["runs"] == 20 and 0.0 <= s["feasible_share"] <= 1.0
    assert s["energy_cycle_J"]["p5"] <= s["energy_cycle_J"]["p95"]


def test_grid_and_vary_parsing():
    g = spread.grid([spread.parse_vary("gains.vel_gain_A_s_per_m=10:30:3"),
                     spread.parse_vary("gains.pos_gain_1_per_s=100,200")])
    assert len(g) == 6 and g[0] == {"gains.vel_gain_A_s_per_m": 10.0,
                                    "gains.pos_gain_1_per_s": 100.0}
    for bad in ("x", "a=1:2", "a=1:2:0", "a=q,w"):
        with pytest.raises(ConfigError):
            spread.parse_vary(bad)
    with pytest.raises(ConfigError, match="once"):
        spread.grid([("a", [1.0]), ("a", [2.0])])
