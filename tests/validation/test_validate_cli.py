"""`lvvactl validate` from the command line: report, JSON, files, and one-line refusals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lvvactl.cli import main


def test_help_explains_usage(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["validate", "--help"])
    out = capsys.readouterr().out
    assert "--model" in out and "--columns" in out and "examples" in out


def test_list_effects(capsys) -> None:
    assert main(["validate", "x.csv", "--model", "exhaust", "--list-effects"]) == 0
    out = capsys.readouterr().out
    assert "viscous" in out and "current_skew" in out


def test_text_report_and_files(make_csv, tmp_path: Path, capsys) -> None:
    rec = make_csv("constant")
    assert main(["validate", str(rec), "--model", "exhaust", "--out", str(tmp_path), "-q"]) == 0
    out = capsys.readouterr().out
    assert "MISSING: constant force" in out and "errors before -> after" in out
    assert (tmp_path / f"{rec.stem}.updated.yaml").exists()
    png = tmp_path / f"{rec.stem}.validate.png"
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_json_is_one_document(make_csv, tmp_path: Path, capsys) -> None:
    rec = make_csv("viscous")
    assert main(["validate", str(rec), "--model", "exhaust", "--out", str(tmp_path), "--json",
                 "--no-figure", "--no-sim"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert [e["key"] for e in doc["effects"]] == ["viscous"]
    assert doc["ranking"][0]["key"] == "viscous"
    b, a = doc["errors"]["before"]["force"], doc["errors"]["after"]["force"]
    assert a["relative"] < b["relative"] and a["rms"] < b["rms"]
    assert "[validate" in captured.err  # progress goes to stderr


def test_bad_record_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n" + "\n".join(f"{k * 1e-3},{k * 1e-6}" for k in range(300)))
    assert main(["validate", str(bad), "--model", "exhaust", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("lvvactl validate:") and "column 'i'" in err[-1]


@pytest.mark.parametrize("args, want", [
    (["--model", "no_such_plant.yaml"], "cannot read"),
    (["--model", "exhaust", "--only", "viscus"], "unknown effect"),
    (["--model", "exhaust", "--min-gain", "2"], "--min-gain"),
])
def test_bad_options(make_csv, tmp_path, capsys, args, want) -> None:
    rec = make_csv("none")
    try:
        code = main(["validate", str(rec), "--out", str(tmp_path), "-q", *args])
    except SystemExit as exc:  # a value outside its range: refused by argparse (exit 2)
        code = exc.code
    assert code == 2
    assert want in capsys.readouterr().err


def test_the_emulators_own_trace_validates_clean(tmp_path: Path, capsys) -> None:
    """`lvvactl run` of the paper's bench, traced as CSV (both valves in one file), validated
    for the exhaust valve against the paper's model: nothing named and nothing unexplained, no
    voltage skew (the trace's u_meas is centred on the sample instant, as a record's voltage
    is). Against the trace's own (noise-free) channels its voltage balance is not white: the
    emulator's sub-sample timing, a skew of 0.1 % of the drive, below what an effect must be
    to be named; the report says "not white", never "white", and names nothing for it."""
    run = tmp_path / "run"
    assert main(["run", "leg-10hz", "--quick", "--loop", "inprocess", "--trace-format", "csv",
                 "--no-figure", "--out", str(run)]) == 0
    capsys.readouterr()
    out = tmp_path / "v"
    assert main(["validate", str(run / "trace.csv"), "--model", "exhaust", "--valve",
                 "exhaust", "--out", str(out), "--json", "--no-figure", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["effects"] == [] and doc["unexplained"] == [], doc["stop_reason"]
    for r in doc["residual_analysis"].values():
        w = r["whiteness"]
        assert r["white"] == (w["statistic"] < w["limit"])
        assert r["white"] or w["excess_rms"] < r["size_min"]
    assert doc["nothing_missing"] == all(r["white"] for r in doc["residual_analysis"].values())
    assert doc["samples"]["columns"]["u"] == "u_meas_V"
    assert "valve 'exhaust'" in " ".join(doc["samples"]["notes"])


def test_a_record_too_short_says_what_it_needs_without_blaming_a_flag(make_csv, tmp_path,
                                                                      capsys) -> None:
    """A record too short for the defaults names the record and the ways out (a longer
    record, or a decimation that leaves enough), not a flag its user never gave (an outside
    tester's 1000-row record was told '--folds: 10 folds need at least 400'); the way out it
    names, followed, runs."""
    full = make_csv("none")
    lines = full.read_text().splitlines()
    short = tmp_path / "short.csv"
    short.write_text("\n".join(lines[:1001]) + "\n")   # header + 1000 samples
    assert main(["validate", str(short), "--model", "exhaust", "--out", str(tmp_path / "a"),
                 "-q", "--no-figure"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("lvvactl validate: record:") and "too short: 1000 samples" in err
    assert "--folds:" not in err
    way = err.rsplit("or ", 1)[-1].split()
    assert way[0] == "--decimate"
    assert main(["validate", str(short), "--model", "exhaust", "--out", str(tmp_path / "b"),
                 "-q", "--no-figure", *way]) == 0
