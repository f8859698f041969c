"""From tune to run in one flag (issue 20, item 2): the folder `lvvactl tune --out DIR` writes is
one bundle (bundle.yaml: gains, drive overrides, trigger, and what the report proved) that
`run`, `sequence`, `sweep`, `plant` and `controller` take whole with `--gains DIR`.

Every figure asserted comes from a real tune run (its report.json and report.txt), never from
this file: the run's measured lift time against the report's nominal run, the spread sweep's
figures against the report's spread, as printed."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvvactl.cli import main
from lvvactl.hil.bundle import apply_bundles, entry_digest, load_bundle
from lvvactl.hil.bus import multicast_on_loopback
from lvvactl.hil.lockstep import run_over_bus
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.trace import load_traces

VALVE = "exhaust"
# The exhaust over the plant file's spread without exchange delay: the tune the README
# reports confirmed (its 0-1 tick spread holds no design, tests/tuning/test_tune_cli.py); about
# 10-20 s on the shared 2 cores once the kernels are compiled.
TUNE = ["tune", VALVE, "--delay", "0:0", "--no-figures"]
GROUP = "239.74.163.7"


def _main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # refused by argparse, which exits 2 itself
        return int(exc.code)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tuned")
    assert main([*TUNE, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def report(bundle: Path) -> dict:
    return json.loads((bundle / "report.json").read_text())


def _report_cell(bundle: Path, row: str) -> str:
    """The 'after' column of a spread row of tune's own report.txt (as printed)."""
    line = next(x for x in (bundle / "report.txt").read_text().splitlines()
                if x.strip().startswith(row))
    return line.split()[-1]


def test_tune_writes_one_bundle_naming_its_files_and_what_the_report_proved(bundle, report):
    doc = yaml.safe_load((bundle / "bundle.yaml").read_text())
    assert doc["report"] == "report.json" and str(bundle / "bundle.yaml") in report["files"]
    entry = doc["valves"][VALVE]
    for key in ("gains", "drive", "trigger"):
        assert (bundle / entry[key]).is_file(), key
    after = report["after"]
    assert entry["nominal"]["lift_time_s"] == after["emulated"]["lift_time_s"]
    sp = entry["spread"]
    q = after["spread"]["quantiles"]
    assert sp["lift_time_p50_s"] == q["lift_time_s"]["p50"]
    assert sp["seating_velocity_p95_m_per_s"] == q["seating_velocity_m_per_s"]["p95"]
    assert (sp["samples"], sp["seed"], sp["options"]) == (200, 0, {"delay_ticks": [0, 0]})
    assert sp["passed"] == after["spread"]["passed"]
    trig = yaml.safe_load((bundle / entry["trigger"]).read_text())
    assert trig["rise_time_s"]["value"] == after["rise_time_s"]
    # every value's unit in its key: a number sits under a key ending in its unit
    units = ("_s", "_J", "_A", "_V", "_m", "_m_per_s", "_deg", "_db")
    counts = ("samples", "seed", "draws", "passed", "margins_met", "limits_met", "pass_rate",
              "limit_margin", "delay_ticks", "format")

    def walk(d: dict, at: str = "") -> None:
        for k, v in d.items():
            if isinstance(v, dict):
                walk(v, f"{at}{k}.")
            elif isinstance(v, float | int) and not isinstance(v, bool):
                assert k.endswith(units) or k in counts, f"{at}{k}"

    walk(doc)


@pytest.mark.parametrize("loop", ["inprocess", "bus"])
def test_a_run_with_the_bundle_lifts_as_the_report_proved(bundle, report, loop, tmp_path):
    """`run --gains DIR` is the valve tune proved: its lift time is the report's nominal run.
    Tolerance: in the compiled loop 1e-9 s on the lift time and 1e-5 on the peak current (the
    same loop and trigger, but the bench's figure is the mean of cycles 2..3 of the scenario,
    the report's the first cycle from rest: the valve starts the later cycles seated, its
    holding current's integrator not quite where it began; measured 0 s and 6e-7). Over the
    bus, one current-loop period (1/15 kHz = 66.7 us, the lift time's own resolution) and 1 %:
    the trigger frame carries rise and hold in 10 us steps, so the tuned 20.19227 ms rise goes
    out as 20.19 ms (measured 0 s and 0.08 %)."""
    out = tmp_path / "run"
    argv = ["run", "--gains", str(bundle), "--loop", loop, "--quick", "--no-fit",
            "--no-figure", "--out", str(out)]
    assert main(argv) == 0
    got = json.loads((out / "report.json").read_text())["valves"][VALVE]
    want = report["after"]["emulated"]
    tol = 1e-9 if loop == "inprocess" else 1 / 15e3
    assert abs(got["lift_time_s"]["emulated"] - want["lift_time_s"]) <= tol
    assert got["peak_current_A"]["emulated"] == pytest.approx(
        want["peak_current_A"], rel=1e-5 if loop == "inprocess" else 0.01)
    # the scenario's own gains and trigger lift otherwise (a bundle that did nothing fails)
    assert main(["run", "--loop", loop, "--quick", "--no-fit", "--no-figure", "--out",
                 str(tmp_path / "plain")]) == 0
    plain = json.loads((tmp_path / "plain" / "report.json").read_text())["valves"][VALVE]
    assert abs(plain["lift_time_s"]["emulated"] - want["lift_time_s"]) > 1e-3


def test_sweep_spread_with_the_bundle_checks_what_the_report_proved(bundle, report, tmp_path,
                                                                     capsys):
    """The issue's miss (lift p50 11.33 ms against the report's 10.3): the sweep ran the
    scenario's trigger and the file's drive gains. With the bundle it runs tune's draws, each
    as tune ran it, and prints the report's figures beside its own, the same to every digit
    printed; the numbers themselves agree exactly (the same kernel on the same cases)."""
    out = tmp_path / "sweep"
    code = main(["sweep", "spread", VALVE, "--gains", str(bundle), "--executor", "serial",
                 "--no-figure", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert f"checking what {bundle / 'report.json'} proved" in text
    row = next(x for x in text.splitlines() if "lift time [ms] p5/p50/p95" in x).split()
    mine, theirs = row[-2], row[-1]
    assert mine == theirs == _report_cell(bundle, "lift time [ms] p5/p50/p95")
    assert "the same figures as the report" in text
    check = json.loads((out / "summary.json").read_text())["check"]
    spread = report["after"]["spread"]
    assert check["quantiles"]["lift_time_s"] == spread["quantiles"]["lift_time_s"]
    assert (check["passed"], check["margins_met"]) == (spread["passed"], spread["margins_met"])
    # the gains file alone, over the same draws: the scenario's trigger and drive, other lifts
    code = main(["sweep", "spread", VALVE, "--gains", str(bundle / f"{VALVE}-gains.yaml"),
                 "--samples", "200", "--delay", "0:0", "--executor", "serial", "--no-figure",
                 "--json", "--out", str(tmp_path / "file")])
    alone = json.loads(capsys.readouterr().out)
    assert code == 0
    assert abs(alone["lift_time_s"]["p50"] - spread["quantiles"]["lift_time_s"]["p50"]) > 1e-3


def test_a_check_that_does_not_find_the_reports_figures_says_so_and_exits_1(bundle, tmp_path,
                                                                          capsys):
    """A report figure the runs do not give (here the bundle's lift p50 moved by 1 ms, as a
    tune on another emulator would have it): the check prints both and exits 1."""
    def later(b: dict) -> None:
        entry = b["valves"][VALVE]
        entry["spread"]["lift_time_p50_s"] += 1e-3
        # as that tune would have written it: its digest of its own figures (an edit that
        # leaves the digest stale is said not proved, without a check: the test above)
        entry["sha256"]["entry"] = entry_digest(entry)

    bad = _broken(bundle, tmp_path, lambda d: _set(d / "bundle.yaml", later))
    code = main(["sweep", "spread", VALVE, "--gains", str(bad), "--executor", "serial",
                 "--no-figure", "--out", str(tmp_path / "out")])
    assert code == 1
    assert "DIFFERS from the report: lift time [ms]" in capsys.readouterr().out


@pytest.mark.parametrize("argv,why", [
    (["--samples", "20"], "--samples 20 (the report's 200)"),
    (["--seed", "3"], "--seed 3 (the report's 0)"),
    (["--delay", "0:1"], "spread options other than tune's"),
    (["--scenario", "exhaust-3khz"], "(tune ran "),
])
def test_a_sweep_that_asks_for_another_draw_says_it_is_not_what_was_proved(
        bundle, tmp_path, capsys, argv, why):
    code = main(["sweep", "spread", VALVE, "--gains", str(bundle), *argv, "--executor",
                 "serial", "--no-figure", "--out", str(tmp_path)])
    first = capsys.readouterr().out.splitlines()[0]
    assert code == 0
    assert first.startswith(f"not what {bundle / 'report.json'} proved (") and why in first


def test_a_gain_sweep_on_the_bundle_starts_from_the_tuned_valve(bundle, report, tmp_path):
    """`sweep gains --gains DIR`: its base is the tuned valve (gains, drive, trigger), so the
    point at the tuned gain's own value is the report's nominal run (the compiled kernel and
    the harness agree to 1e-9, tests/tuning/test_tune_cli.py)."""
    pp = report["after"]["gains"]["pos_gain_1_per_s"]
    assert main(["sweep", "gains", VALVE, "--gains", str(bundle), "--vary",
                 f"gains.pos_gain_1_per_s={pp!r}", "--executor", "serial", "--no-figure",
                 "--out", str(tmp_path)]) == 0
    row = (tmp_path / "gains.csv").read_text().splitlines()
    got = dict(zip(row[0].split(","), row[1].split(","), strict=True))
    assert float(got["lift_time_s"]) == pytest.approx(
        report["after"]["emulated"]["lift_time_s"], rel=1e-6)  # the csv's 9 digits


@pytest.mark.parametrize("command", [["run"], ["sequence"], ["plant"], ["controller"],
                                     ["sweep", "spread", VALVE]])
def test_every_command_takes_the_bundle(bundle, command, capsys):
    assert main([*command, "--gains", str(bundle), "--check"]) == 0
    assert f"{VALVE}: the gains, drive Cp/Ci and trigger" in capsys.readouterr().err


def _broken(bundle: Path, tmp_path: Path, edit) -> Path:  # noqa: ANN001
    copy = tmp_path / "bundle"
    shutil.copytree(bundle, copy)
    edit(copy)
    return copy


def _set(path: Path, change) -> None:  # noqa: ANN001
    doc = yaml.safe_load(path.read_text())
    change(doc)
    path.write_text(yaml.safe_dump(doc))


BROKEN = {
    "a valve the scenario lacks": (
        lambda d: _set(d / "bundle.yaml", lambda b: b["valves"].update(
            nope=b["valves"].pop(VALVE))),
        r"bundle\.yaml: valves\.nope: no valve 'nope' in .*leg-10hz\.yaml"),
    "a missing file": (
        lambda d: (d / f"{VALVE}-trigger.yaml").unlink(),
        rf"bundle\.yaml: valves\.{VALVE}\.trigger: no file .*{VALVE}-trigger\.yaml"),
    "a bad value": (
        lambda d: _set(d / "bundle.yaml", lambda b: b["valves"][VALVE].update(lift_m=-1)),
        rf"bundle\.yaml: valves\.{VALVE}\.lift_m: must be > 0, got -1"),
    "a bad trigger": (
        lambda d: _set(d / f"{VALVE}-trigger.yaml",
                       lambda t: t["rise_time_s"].update(value="fast")),
        rf"{VALVE}-trigger\.yaml: rise_time_s: expected a number, got 'fast'"),
    "a bad drive override": (
        lambda d: _set(d / f"{VALVE}-drive.yaml",
                       lambda t: t["drive"]["current_kp_V_per_A"].update(value=-3.0)),
        rf"valves\.{VALVE}\.drive: .*{VALVE}-drive\.yaml: .*current_kp_V_per_A"),
    "a misspelt key": (
        lambda d: _set(d / "bundle.yaml", lambda b: b["valves"][VALVE].update(
            triger=b["valves"][VALVE].pop("trigger"))),
        rf"valves\.{VALVE}\.triger: unknown key; did you mean 'trigger'\?"),
}


@pytest.mark.parametrize("case", BROKEN)
@pytest.mark.parametrize("command", [["run"], ["plant"], ["sweep", "spread", VALVE]])
def test_a_broken_bundle_is_one_line_naming_file_and_key_exit_2(bundle, tmp_path, case,
                                                                command, capsys):
    edit, words = BROKEN[case]
    bad = _broken(bundle, tmp_path, edit)
    code = _main([*command, "--gains", str(bad), "--check"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and re.search(words, err[-1]), err[-1]
    assert str(bad) in err[-1]


def test_a_folder_without_a_bundle_is_refused_at_parse_time(tmp_path, capsys):
    assert _main(["run", "--gains", str(tmp_path), "--check"]) == 2
    assert "no bundle.yaml in it" in capsys.readouterr().err


def test_sequence_keeps_its_valve_file_form_and_refuses_two_sources(bundle, capsys):
    gains = bundle / f"{VALVE}-gains.yaml"
    assert main(["sequence", "--gains", f"{VALVE}={gains}", "--check"]) == 0
    capsys.readouterr()
    code = _main(["sequence", "--gains", str(bundle), "--gains", f"{VALVE}={gains}", "--check"])
    assert code == 2
    assert "gains come from the bundle" in capsys.readouterr().err.strip().splitlines()[-1]


def test_a_tune_that_does_not_confirm_leaves_no_bundle(bundle, tmp_path):
    """A bundle left from an earlier run would name a report that now proves nothing."""
    out = tmp_path / "again"
    shutil.copytree(bundle, out)
    assert main(["tune", VALVE, "--no-search", "--no-figures", "--out", str(out)]) == 1
    assert not (out / "bundle.yaml").exists()


def _spawn(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason="multicast does not route via lo: run under tools/netns-run.sh")
def test_plant_controller_and_sequencer_given_the_bundle_run_the_tuned_valve(bundle,
                                                                            tmp_path):
    """Three processes, each given the same bundle (the plant the drive's Cp/Ci, the
    controller the gains, the sequencer the trigger): the plant's trace is the in-process
    lockstep run of the bundle's scenario, sample for sample."""
    common = ["--bus", f"udp_multicast:{GROUP}", "--gains", str(bundle)]
    procs = [_spawn(["controller", *common], tmp_path), _spawn(["sequence", *common], tmp_path)]
    plant = _spawn(["plant", *common, "--trace", "t.npz"], tmp_path)
    _, err = plant.communicate(timeout=300)
    for p in procs:
        p.wait(timeout=30)
    assert plant.returncode == 0, err
    sc, _ = apply_bundles(load_scenario("leg-10hz"), [load_bundle(bundle)])
    want = run_over_bus(sc).traces
    got = load_traces(tmp_path / "t.npz")
    assert all(np.array_equal(got[k]["x"], want[k]["x"]) for k in want)


@pytest.mark.parametrize("edit", ["gains", "nominal", "plant"])
def test_a_bundle_edited_since_tune_wrote_it_is_said_not_proved(bundle, tmp_path, capsys,
                                                                edit):
    """An outside tester's edits ran silently as 'the valve tune proved': the velocity gain
    doubled in the gains file, the nominal lift time in bundle.yaml, the plant's R after the
    tune. Each file's sha256 (and the entry's own digest) is in bundle.yaml now: a run says
    it is not the proved one, and sweep spread does not claim the report."""
    copy = tmp_path / "b"
    shutil.copytree(bundle, copy)
    doc = yaml.safe_load((copy / "bundle.yaml").read_text())
    entry = doc["valves"][VALVE]
    if edit == "gains":
        g = yaml.safe_load((copy / entry["gains"]).read_text())
        g["vel_gain_A_s_per_m"]["value"] *= 2
        (copy / entry["gains"]).write_text(yaml.safe_dump(g))
    elif edit == "nominal":
        entry["nominal"]["lift_time_s"] = 0.02
        (copy / "bundle.yaml").write_text(yaml.safe_dump(doc))
    else:
        plant = yaml.safe_load(Path(entry["plant"]).read_text()) if Path(
            entry["plant"]).is_file() else yaml.safe_load(
                (Path(__file__).parent.parent / "plant" / f"{entry['plant']}.yaml").read_text())
        plant["coils"][0]["resistance_ohm"] = 6.9
        (copy / "mine.yaml").write_text(yaml.safe_dump(plant))
        entry["plant"] = str(copy / "mine.yaml")
        entry["sha256"]["plant"] = "0" * 64     # as tune had digested another file
        (copy / "bundle.yaml").write_text(yaml.safe_dump(doc))
    assert _main(["run", "leg-10hz", "--gains", str(copy), "--loop", "inprocess", "--quick",
                  "--no-fit", "--no-figure", "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert "this run is not the one its report proved" in err, err
    assert _main(["sweep", "spread", VALVE, "--gains", str(copy), "--executor", "serial",
                  "--out", str(tmp_path / "s")]) in (0, 1)
    out = capsys.readouterr()
    assert "not what" in out.out + out.err and "checking what" not in out.out + out.err
