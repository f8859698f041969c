"""The paper's bench, judged on what the emulator's physics and controller produce.

The scenario's trigger sets the lift and the rise + hold (chosen to be the paper's), so lift and
opening duration "match the paper" whatever the physics: they are shown, not judged (and the
tests here check what the commands do not fix: how the valve tracks them). The judged figures
(peak current and voltage, energy, lift time, peak velocity, seating velocity, the stroke sweep,
the gas increment) come from the plant's and controller's equations; their expectations are the
paper's measurements, with the targets the project states in hil/paper.yaml.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.bench import paper_figures, run_bench
from lvvactl.hil.bench_report import format_text, to_json

# The two figures the paper's own model does not reach (issue "The paper as measured data").
KNOWN_MISSES = {("exhaust", "peak_current_A"), ("intake", "energy_cycle_J")}


@pytest.fixture(scope="module")
def traces(leg):
    return run_scenario(leg)


@pytest.fixture(scope="module")
def report(leg, traces):
    return run_bench(leg, traces)


def _row(report, valve, figure):
    return next(r for r in report.rows if r.valve == valve and r.figure == figure)


def test_every_judged_figure_meets_its_target_but_the_two_known_misses(report):
    judged = [r for r in report.rows if r.within is not None]
    assert {(r.valve, r.figure) for r in judged} >= KNOWN_MISSES | {
        (v, f) for v in ("intake", "exhaust")
        for f in ("peak_voltage_V", "energy_cycle_J", "peak_current_A", "lift_time_s")}
    for r in judged:
        expected = (r.valve, r.figure) not in KNOWN_MISSES
        assert r.within is expected, (r.valve, r.figure, round(r.diff_pct, 1))


def test_figures_the_trigger_sets_are_shown_not_judged(report):
    for valve in ("intake", "exhaust"):
        for fig in ("lift_m", "opening_duration_s"):
            r = _row(report, valve, fig)
            assert r.set_by and r.within is None
    text = format_text(report)
    assert "set by the trigger's lift" in text and "set by the trigger's rise + hold" in text


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_the_valve_tracks_what_the_trigger_commands(leg, traces, valve):
    """What the commands do not fix: the valve's own lift and half-lift width against the
    reference the controller generated, cycle by cycle."""
    tr = traces[valve]
    ev = leg.events_for(valve)[0]
    w = tr.window(0.0, leg.sequence.period_s)
    t, x, xr = w["t"], w["x"], w["x_ref"]
    assert abs(x.max() - ev.lift_m) < 0.02 * ev.lift_m  # reaches its lift, small overshoot

    def width(sig):
        above = np.flatnonzero(sig >= 0.5 * ev.lift_m)
        return t[above[-1]] - t[above[0]]

    assert abs(width(x) - width(xr)) < 1e-3  # it lags opening and closing alike


def test_the_gas_increment_matches_the_paper_for_the_intake(report):
    """Energy at the operating pressure difference minus at 0 bar (the gas force's work and
    the seal friction it loads) against the paper's measured increment: the intake's within
    10 % (0.244 J emulated, 0.228 J measured). The exhaust's is not (0.024 J against 0.016 J,
    +53 %): a known miss of the paper's model, asserted so that a change to it is seen."""
    paper = paper_figures()["pressure"]
    by = {(p["valve"], p["pressure_difference_Pa"]): p["emulated_J"] for p in report.pressure}
    diff = {}
    for valve, p1 in (("intake", 177000.0), ("exhaust", 29000.0)):
        emulated = by[(valve, p1)] - by[(valve, 0.0)]
        diff[valve] = emulated / (paper[valve][p1] - paper[valve][0.0]) - 1.0
    assert abs(diff["intake"]) < 0.10
    assert diff["exhaust"] > 0.25


def test_the_fit_explanation_shows_only_when_fresh(leg, traces, tmp_path):
    """`lvvactl run` shows fit-paper's best explanation beside the paper's model from the
    fit's report: missing -> says so; made from these files -> a 'best fit' column and the
    unexplained figures; made from other files -> not shown as this model's explanation."""
    path = tmp_path / "fit-paper" / "report.json"
    missing = run_bench(leg, traces, extras=False, fit_path=path)
    assert "no fit result for these files (none yet" in format_text(missing)
    r = subprocess.run([sys.executable, "-m", "lvvactl.cli", "fit-paper", "--effects",
                        "viscous,constant", "--no-pairs", "--no-profile-search", "--no-figure",
                        "--out", str(path.parent)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    fresh = run_bench(leg, traces, extras=False, fit_path=path)
    text = format_text(fresh)
    assert fresh.fit["status"] == "fresh" and "best fit" in text
    intake = fresh.fit["valves"]["intake"]
    assert "viscous" in intake["best"]  # the only candidate of the two that helps the intake
    assert intake["after"]["rms_miss_pct"] < intake["before"]["rms_miss_pct"]
    # the exhaust's: no plant effect moves it
    assert "unexplained by any candidate: peak_current_A" in text
    doc = json.loads(path.read_text())
    doc["inputs"] = "0" * 16
    path.write_text(json.dumps(doc))
    stale = run_bench(leg, traces, extras=False, fit_path=path)
    assert stale.fit["status"] == "stale" and "best fit" not in format_text(stale)


def test_the_design_tuned_for_the_paper_shows_as_its_own_column(leg, traces, tmp_path):
    """fit-paper's profile search with the loops (issue 22, item 7) writes the design it
    tuned for the paper's figures; the bench shows it as a 'tuned' column beside the paper's
    model (which the verdict still judges): the exhaust's peak current within 15 % of the
    paper's 1.11 A in that column, and the column's figure is the one the report wrote."""
    path = tmp_path / "fit-paper" / "report.json"
    r = subprocess.run([sys.executable, "-m", "lvvactl.cli", "fit-paper", "--effects",
                        "viscous", "--no-pairs", "--no-figure", "--out", str(path.parent)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    tuned = json.loads(path.read_text())["profile_search"]["exhaust"]["tuned_for_paper"]
    assert tuned["found"] and tuned["meets"]
    assert all(v["every_break_meets"] for v in tuned["margins_by_delay"].values())
    text = format_text(run_bench(leg, traces, extras=False, fit_path=path))
    head = next(line for line in text.splitlines() if line.startswith("valve"))
    assert "tuned" in head
    row = next(line for line in text.splitlines()
               if line.startswith("exhaust") and "peak current" in line)
    assert f"{tuned['figures']['peak_current_A']:.3g}" in row
    assert abs(tuned["figures"]["peak_current_A"] / 1.11 - 1) <= 0.15
    assert "'tuned' column" in text
    # a valve whose nearest design misses the paper gets no column, a line with its misses
    # (the intake, whose energy the paper's model misses by -46 %: measured +17 % current)
    intake = json.loads(path.read_text())["profile_search"]["intake"]["tuned_for_paper"]
    shown = any(line.startswith("intake") and "peak current" in line
                and f"{intake['figures']['peak_current_A']:.3g}" in line
                for line in text.splitlines())
    said = "intake: no design of its loops and opening profile found that meets" in text
    assert (shown, said) == ((True, False) if intake["meets"] else (False, True))


def test_stroke_sweep_exhaust_within_20_percent(report):
    ex = [s for s in report.sweep if s["valve"] == "exhaust"]
    assert len(ex) == 4 and all(abs(s["diff_pct"]) <= 20 for s in ex)
    energies = [s["emulated_J"] for s in sorted(ex, key=lambda s: s["stroke_m"])]
    assert energies == sorted(energies)  # more stroke costs more


def test_text_and_json_carry_the_same_figures(report):
    doc = json.loads(to_json(report))
    e = doc["valves"]["intake"]["energy_cycle_J"]
    assert e["unit"] == "J" and e["paper"] == 1.40
    assert f"{e['emulated']:.3g}" in format_text(report)


def test_cli_writes_table_figure_trace_and_json(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "lvvactl.cli", "run", "--quick", "--json",
                        "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["valves"]) == {"intake", "exhaust"}
    assert (out / "lift.png").stat().st_size > 10_000
    assert (out / "trace.npz").exists() and (out / "report.txt").exists()
