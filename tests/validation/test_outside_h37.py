"""`lvvactl validate` on records of a fourth outside tester's generator (tests/outside_h37_gen.py,
helper-37: its own PI drive under a PD loop, RK4 at 10 us, an encoder floored at 1 um, its own
current and voltage loggers). A declared noise three times the loggers' made the floor so
high that a model error passed as "white" (statistic 0) with a wrong current gain written and
nothing said; with the noise declared right the same clean record is NOTHING MISSING."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lvvactl.cli import main

pytestmark = pytest.mark.slow

HERE = Path(__file__).parent.parent
MODEL = HERE / "data" / "outside_h37" / "plant_nofric.yaml"


def _validate(tmp_path, capsys, noise: tuple[float, float], *gen: str) -> dict:  # noqa: ANN001
    rec = tmp_path / "rec.csv"
    subprocess.run([sys.executable, str(HERE / "outside_h37_gen.py"), str(rec), *gen],
                   check=True, capture_output=True, timeout=300)
    code = main(["validate", str(rec), "--model", str(MODEL), "--noise", f"i={noise[0]}",
                 "--noise", f"u={noise[1]}", "--out", str(tmp_path / "out"), "--json", "-q",
                 "--no-figure"])
    out = capsys.readouterr().out
    assert code == 0
    return json.loads(out)


def test_a_noise_declared_too_high_cannot_make_a_residual_white(tmp_path, capsys):
    """The clean record (seed 11, moving) with the loggers' 0.01 A and 0.02 V declared 3x: the
    residual lies at 0.4 of the floor those levels make in RMS; before, "white" (statistic
    0) and NOTHING MISSING; now NOT JUDGED on both balances, said beside the rest."""
    doc = _validate(tmp_path, capsys, (0.03, 0.06), "--seed", "11", "--fscale", "6")
    assert not doc["nothing_missing"]
    for b, r in doc["residual_analysis"].items():
        w = r["whiteness"]
        assert w["floor_above_residual"] and not r["white"] and not w["judged"], b
        assert w["residual_rms"] < 0.7 * w["noise_floor_rms"], b
    assert {u["form"] for u in doc["unexplained"]} == {"not judged"}


def test_the_same_record_with_its_noise_declared_right_is_nothing_missing(tmp_path, capsys):
    doc = _validate(tmp_path, capsys, (0.01, 0.02), "--seed", "11", "--fscale", "6")
    assert doc["nothing_missing"]
    assert not any(r["whiteness"]["floor_above_residual"]
                   for r in doc["residual_analysis"].values())
