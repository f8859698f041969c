"""`lvvactl validate` on records of a second outside tester's bench simulator
(tests/outside_bench_sim.py: its own coil, friction with sticking, drive, loop and logger; the
gas pressure recorded). Its grading of 152 records on the form veto's first version: 111 ok,
37 WRONG, 2 MISSED, 2 FALSE; these are the cases the veto's structural form (a candidate's
`built_of`) decides, and stand-ins that explain little more than they leave unexplained."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import outside_bench_sim as bench
import pytest
import yaml

from lvvactl.cli import main

pytestmark = pytest.mark.slow


def _validate(tmp_path, capsys, seed: int, *effects: str) -> dict:  # noqa: ANN001
    rec = tmp_path / "rec.csv"
    bench.main([str(rec), "--seed", str(seed), *[a for e in effects for a in ("--effect", e)]])
    capsys.readouterr()
    code = main(["validate", str(rec), "--model", "exhaust", "--out", str(tmp_path / "out"),
                 "--json", "-q", "--no-figure"])
    out = capsys.readouterr().out
    assert code == 0
    return json.loads(out)


def _written(doc: dict) -> list[str]:
    return [e["key"] for e in doc["effects"] if e.get("written")]


def test_a_right_mass_beside_an_outside_force_ripple_is_still_written(tmp_path, capsys):
    """The residual a position ripple leaves lies along the current (where the drive pushes
    against it); an acceleration is nearly proportional to the current there, so a form veto
    judged by correlation took the right mass for a stand-in (it is not built of the
    current: its candidate says so)."""
    doc = _validate(tmp_path, capsys, 11, "mass", "force_ripple")
    assert "mass" in _written(doc) and doc["unexplained"]
    model = yaml.safe_load(Path(doc["updated_model"]).read_text())
    mass = model["mechanics"]["moving_mass_kg"]
    mass = mass["value"] if isinstance(mass, dict) else mass
    assert mass == pytest.approx(0.245, rel=0.01)  # the bench's true mass


def test_a_lugre_friction_is_unexplained_not_coulomb(tmp_path, capsys):
    """A LuGre friction (outside the library) came out as Coulomb 1.03 N beside its
    UNEXPLAINED line."""
    doc = _validate(tmp_path, capsys, 11, "lugre")
    assert doc["unexplained"] and _written(doc) == []
    before = doc["simulation"]["before"]
    assert all(np.isfinite(row["x_rel"]) for row in before.values())


@pytest.mark.parametrize(("seed", "effect"), [(11, "cubic_spring")])
def test_outside_effects_are_not_written_as_stand_ins(tmp_path, capsys, seed, effect):
    """Was strict xfail: a directional damping and a constant written for a cubic spring
    beside its UNEXPLAINED line. What such a stand-in removes is about what stays unexplained
    in its balance (vetoes.DOMINANCE)."""
    doc = _validate(tmp_path, capsys, seed, effect)
    assert doc["unexplained"] and _written(doc) == [], _written(doc)


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="issue 19, open: this bench's Dahl friction (level 1.0 N) is written "
                   "as a Coulomb friction of 0.66 N beside an UNEXPLAINED line whose energy is "
                   "2.8 % of what the Coulomb term removed (under vetoes.DOMINANCE): its "
                   "presliding is too small a part of the record to tell the forms apart")
def test_a_dahl_friction_is_not_written_as_coulomb(tmp_path, capsys):
    doc = _validate(tmp_path, capsys, 11, "dahl")
    assert doc["unexplained"] and "coulomb" not in _written(doc), _written(doc)


@pytest.mark.parametrize("seed", [3, 5])
def test_a_larger_gas_area_is_not_written_as_a_seal(tmp_path, capsys, seed):
    """The bench's gas area 30 % larger than declared: the forward search took the gas area,
    with the pressure-loaded seal nearly collinear beside it (R² 0.997); the subsets'
    criterion then preferred the seal by 17-18 BIC (every held-out segment for it: the
    bench's gas and friction physics are not the model's, and what the record holds apart of
    the two columns carries that misfit too), and the seal was written at 65 times its
    declared coefficient with no UNEXPLAINED line. Now the two are not distinguishable by
    this record, neither is written, and the residual is unexplained."""
    doc = _validate(tmp_path, capsys, seed, "gas_scale")
    assert _written(doc) == []
    undecided = doc["competition"]["undecided"]
    assert {"gas_scale", "seal"} <= set(undecided)
    assert "nearly collinear" in undecided["seal"]
    assert doc["unexplained"]
