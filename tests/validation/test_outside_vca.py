"""`lvvactl validate` on records of a third outside tester's simulator (tests/outside_vca_sim.py,
helper-34, issue 19: its own coil, drive, PD loop with a multisine and a 300 Hz band-limited
current dither, encoder and logger, written without the project's code; the declared model
tests/data/outside_vca/declared.yaml is its). On 148 of its records the tool wrote 28 wrong
effects with nothing said beside them: in 26 of them a moving-mass error of +0.6-0.9 % at
9-17σ (the acceleration's second-order differences read the dither 0.66 % low), and every
residual of a record whose valve never rests judged "white" against a noise floor whose
current and voltage levels were only upper bounds (0.07 A for a logger of 0.0104 A, 1.95 V
for 0.02 V). Of the 40 records it graded WRONG with nothing said, 33 are right now and the
other 7 write their stand-in beside an UNEXPLAINED line."""

from __future__ import annotations

import json
from pathlib import Path

import outside_vca_sim as vca
import pytest

from lvvactl.cli import main

pytestmark = pytest.mark.slow

DECLARED = Path(__file__).parent.parent / "data" / "outside_vca" / "declared.yaml"


def _validate(tmp_path, capsys, seed: int, **truth: float) -> dict:  # noqa: ANN001
    rec = tmp_path / "rec.csv"
    tt, xm, im, um, _ = vca.simulate({**truth, "seed": seed})
    vca.write(str(rec), tt, xm, im, um)
    code = main(["validate", str(rec), "--model", str(DECLARED), "--out", str(tmp_path / "out"),
                 "--json", "-q", "--no-figure"])
    out = capsys.readouterr().out
    assert code == 0
    return json.loads(out)


def _written(doc: dict) -> dict[str, dict]:
    return {p["name"]: p for e in doc["effects"] if e.get("written") for p in e["params"]}


def test_a_dithered_record_does_not_move_the_mass(tmp_path, capsys):
    """Coulomb friction of 1.5 N, the mass as declared: before, `dm = 0.0015 ± 0.00011 kg`
    (+0.67 %, z = +13) was written beside the right Coulomb term."""
    doc = _validate(tmp_path, capsys, 55830, Fc=1.5)
    p = _written(doc)
    assert set(p) == {"Fc"}, p
    assert abs(p["Fc"]["value"] - 1.5) < 3 * p["Fc"]["sigma"]


def test_a_record_that_never_rests_is_not_called_white(tmp_path, capsys):
    """The declared model is the truth; the valve never rests, so the current and voltage
    noise can only be bounded from above: before, "NOTHING MISSING ... white"."""
    doc = _validate(tmp_path, capsys, 16056)
    assert not _written(doc) and not doc["nothing_missing"]
    for b, r in doc["residual_analysis"].items():
        w = r["whiteness"]
        assert w["upper_bound_channels"], b
        assert not r["white"] and not w["judged"], b
        assert w["statistic"] < w["limit"] <= w["statistic_lowest_floor"], b
    assert {u["form"] for u in doc["unexplained"]} == {"not judged"}


def test_an_outside_current_sensor_error_is_not_written_silently(tmp_path, capsys):
    """A current ADC's integral nonlinearity (3 %, outside the library) came out as a current
    gain at z = -42 and a mass at +10σ with nothing said; whatever it writes, an UNEXPLAINED
    line stands beside it, and the report does not call the residual white."""
    doc = _validate(tmp_path, capsys, 26571, i_inl=0.03)
    assert doc["unexplained"] and not doc["nothing_missing"]
    assert not any(r["white"] for r in doc["residual_analysis"].values())
    assert "dm" not in _written(doc)
