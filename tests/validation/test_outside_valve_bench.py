"""`lvvactl validate` on records of a third outside tester's bench (tests/outside_valve_bench:
its own drive with a tick of voltage delay, its own PID loop at 5 kHz, a logger that averages
the voltage over each sample; the pressure recorded). It graded 160 records on 874515e: 3
confident wrong answers, each a larger gas area written as a constant force and a viscous
term with no UNEXPLAINED line: the forward search took the constant first (the simpler,
explaining 71 % of the held-out residual against the gas area's 93 %), a viscous term beside
it, and the gas area was then too small to add; the exchange search, one effect at a time,
never judged the gas area alone. Now two of an answer are also exchanged for one of the pool,
and each of the pool is judged alone."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from outside_valve_bench import bench, cases

from lvvactl.cli import main

pytestmark = pytest.mark.slow

PATHS = {"gas_scale": ("valve_area_m2",), "mass": ("mechanics", "moving_mass_kg")}
ALIKE = {("mass+15 gas+25", 3)}   # the gas area alike to constant + viscous (the test's doc)


def _validate(tmp_path: Path, capsys, case: str, seed: int) -> dict:  # noqa: ANN001
    rec = tmp_path / "rec.csv"
    bench.simulate(cases.CASES[case], seed, str(rec))
    code = main(["validate", str(rec), "--model", "exhaust", "--out", str(tmp_path / "out"),
                 "--json", "-q", "--no-figure"])
    out = capsys.readouterr().out
    assert code == 0
    return json.loads(out)


def _value(model: dict, path: tuple[str, ...]) -> float:
    for k in path:
        model = model[k]
    return model["value"] if isinstance(model, dict) else model


@pytest.mark.parametrize(("case", "seed"), [("gas+30", 2), ("gas+20", 1), ("mass+15 gas+25", 3),
                                            ("gas+30", 7)])
def test_a_larger_gas_area_is_written_as_the_gas_area(tmp_path, capsys, case, seed):
    """On "mass+15 gas+25" seed 3 the gas area may instead be said not distinguishable from a
    constant and a viscous term, beside an UNEXPLAINED line, the mass written alone. With the
    acceleration's second-order differences, {gas area, mass} left a force SSE of 2.17 against
    2.49 for {constant, mass, viscous}; with the fourth-order ones 1.73 against 1.68 (ΔBIC 2.1,
    below 2·ln 99 = 9.2): the derivative's bias, which the gas column took up better, had told
    them apart. With the truth declared the record's force residual still holds a viscous-like
    leftover (z = 4.9, 7 % of it, 0.13 % of the drive) of the bench's own, which the pair then
    matches as well as the gas area does."""
    doc = _validate(tmp_path, capsys, case, seed)
    truth = cases.CASES[case]["expect"]
    written = {e["key"] for e in doc["effects"] if e.get("written")}
    if (case, seed) in ALIKE and "gas_scale" not in written:
        assert "gas_scale" in doc["competition"]["undecided"] and doc["unexplained"], doc
        truth = {k: v for k, v in truth.items() if k != "gas_scale"}
    assert written == set(truth), (written, doc["competition"]["taken"])
    model = yaml.safe_load(Path(doc["updated_model"]).read_text())
    for key, value in truth.items():
        assert _value(model, PATHS[key]) == pytest.approx(value, rel=0.03), key


@pytest.mark.parametrize(("case", "seed"), [("cubic", 1), ("dahl", 1), ("piecewise", 2),
                                            ("backlash", 3), ("lugre", 5), ("ripple2N", 2)])
def test_an_effect_outside_the_library_is_unexplained_not_a_stand_in(tmp_path, capsys, case,
                                                                      seed):
    """On 6ea1440 (before the dominance veto) each wrote a stand-in beside its UNEXPLAINED line:
    directional damping and a constant for a cubic spring, viscous and constant for Dahl
    friction, directional damping for a piecewise spring, a mass for backlash, a tight spot
    for LuGre friction, directional damping for a force ripple. Each removed about as much of
    the force residual as it left unexplained along a state (0.19-1650 of it). A stand-in the
    selection does not take needs no veto: on backlash seed 3 the mass took 9.1 % of the
    held-out force residual with the acceleration's second-order differences, was kept by the
    subset search and refused by the veto (4.6 times its energy left unexplained); with the
    fourth-order ones it takes 8.8 % and the subset search already drops it."""
    doc = _validate(tmp_path, capsys, case, seed)
    written = [e["key"] for e in doc["effects"] if e.get("written")]
    assert doc["unexplained"] and written == [], written
    assert doc.get("updated_model") is None
    why = " ".join(doc["vetoes"]["rejected"].values())
    assert "unexplained" in why or not doc["vetoes"]["rejected"], doc["vetoes"]["rejected"]
    assert not doc["effects"] or "unexplained" in why, doc["effects"]


@pytest.mark.parametrize(("case", "seed"), [("mass-6 viscous3", 1), ("L+30 mass-10", 2),
                                            ("deadtime", 1)])
def test_right_terms_beside_the_bench_leftovers_are_still_written(tmp_path, capsys, case,
                                                                  seed):
    """The other side of the dominance veto: right terms removing 50-1000x what the bench's
    own leftovers leave unexplained are still written (the leftover is this bench's, not an
    effect: its null records come out clean)."""
    doc = _validate(tmp_path, capsys, case, seed)
    written = {e["key"] for e in doc["effects"] if e.get("written")}
    truth = set(cases.CASES[case]["expect"])
    assert doc["unexplained"] and written == truth, (written, truth)
