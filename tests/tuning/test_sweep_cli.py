"""`lvvactl sweep` through the dispatcher (registered here until cli.COMMANDS lists it)."""

from __future__ import annotations

import argparse
import csv
import json

import pytest

from lvvactl import cli
from lvvactl.commands import sweep


@pytest.fixture
def run_cli(monkeypatch):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if "sweep" not in sub.choices:
        sweep.register(sub)
    monkeypatch.setattr(cli, "build_parser", lambda: parser)

    def main(argv: list[str]) -> int:
        try:
            return cli.main(argv)
        except SystemExit as exc:  # a value refused at parse time (argparse exits 2 itself)
            return exc.code

    return main


def test_gain_sweep_writes_a_row_a_point(run_cli, tmp_path, capsys):
    code = run_cli(["sweep", "gains", "exhaust", "--vary", "gains.pos_gain_1_per_s=150:250:3",
                    "--vary", "gains.vel_gain_A_s_per_m=6,9", "--executor", "serial",
                    "--out", str(tmp_path), "--json"])
    assert code == 0
    rows = list(csv.DictReader((tmp_path / "gains.csv").open()))
    assert len(rows) == 6
    assert {r["gains.pos_gain_1_per_s"] for r in rows} == {"150", "200", "250"}
    summary = json.loads(capsys.readouterr().out)
    assert summary["runs"] == 6 and (tmp_path / "gains.png").exists()


def test_sweep_bad_input_is_one_line(run_cli, tmp_path, capsys):
    code = run_cli(["sweep", "gains", "exhaust", "--vary", "gains.pos_gain=1:2:2",
                    "--executor", "serial", "--out", str(tmp_path)])
    assert code == 2
    assert "did you mean 'pos_gain_1_per_s'" in capsys.readouterr().err


def test_spread_sweep_reports_the_executor_start_apart(run_cli, tmp_path, capsys):
    code = run_cli(["sweep", "spread", "exhaust", "--samples", "12", "--delay", "0:1",
                    "--executor", "serial", "--out", str(tmp_path), "--json", "--no-figure"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["runs"] == 12 and summary["executor_start_s"] >= 0.0
    assert summary["valve_seconds_per_wall_second"] == pytest.approx(
        summary["simulated_s"] / summary["wall_s"])
    rows = list(csv.DictReader((tmp_path / "spread.csv").open()))
    assert {r["delay_ticks"] for r in rows} <= {"0", "1"}


@pytest.mark.parametrize("argv,words", [(["--delay", "3:1"], "--delay"),
                                        (["--supply-spread", "0.7"], "--supply-spread"),
                                        (["--samples", "0"], "--samples")])
def test_bad_spread_options_are_one_line(run_cli, tmp_path, capsys, argv, words):
    code = run_cli(["sweep", "spread", "exhaust", *argv, "--executor", "serial", "--out",
                    str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and words in err[-1]


def test_a_spread_sweep_without_json_prints_a_table_of_its_summary(run_cli, tmp_path, capsys):
    """Without --json the spread prints a table to read (it printed the JSON either way:
    issue 20), its figures those of summary.json: the median lift time in ms."""
    code = run_cli(["sweep", "spread", "exhaust", "--samples", "6", "--executor", "serial",
                    "--out", str(tmp_path), "--no-figure"])
    assert code == 0
    out = capsys.readouterr().out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)
    summary = json.loads((tmp_path / "summary.json").read_text())
    row = next(line for line in out.splitlines() if line.startswith("lift time"))
    p5, p50, p95 = (float(v) for v in row.split()[-3:])
    assert p50 == pytest.approx(1e3 * summary["lift_time_s"]["p50"], rel=1e-3)
    assert p5 <= p50 <= p95
    assert out.startswith("6 plants of the spread")
