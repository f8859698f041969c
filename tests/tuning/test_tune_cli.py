"""`lvvactl tune` end to end: what it writes holds when measured again from the files alone,
what it reports is true, what it cannot do it refuses with the option and value that would."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvvactl.cli import main
from lvvactl.controller.gains import load_gains
from lvvactl.hil import cycles
from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.trace import Trace
from lvvactl.plant.params import load_plant
from lvvactl.tuning.batch import base_from_scenario
from lvvactl.tuning.breaks import loop_margins
from lvvactl.tuning.constraints import Constraints
from lvvactl.tuning.linear import circuit, operating_points
from lvvactl.tuning.loops import build_loops
from lvvactl.tuning.robust import Robustness, SpreadCheck
from lvvactl.tuning.search import gains_case
from lvvactl.tuning.spread import Spread

# asked, so the drive file differs from the shipped one (point 9); 900 Hz, not 700 as before:
# with a 700 Hz current loop the tuned exhaust gains landed the firmware's standard opening
# at 0.079 m/s, so every run with them was refused at load (now tune says so: below)
CURRENT_HZ = 900.0


def _written(out: Path, valve: str):  # noqa: ANN202
    g = load_gains(out / f"{valve}-gains.yaml")
    p = load_plant(valve, yaml.safe_load((out / f"{valve}-drive.yaml").read_text()))
    t = yaml.safe_load((out / f"{valve}-trigger.yaml").read_text())
    return g, p, t["rise_time_s"]["value"], t["hold_s"]["value"]


# Over the plant file's spread (0-1 tick of exchange delay) no gain set of the family keeps
# every break's margins on every draw and lands the valve softly: `tune exhaust` is refused
# and names --delay 0:0 (test_remedies_converge follows it). What it writes is tested on
# that spread, where a design exists.
NO_DELAY = ["--delay", "0:0"]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    code = main(["tune", "exhaust", "--current-bw", str(CURRENT_HZ), "--out", str(out),
                 "--json", "--no-figures", *NO_DELAY])
    return code, out, json.loads((out / "report.json").read_text())


def test_the_written_gains_hold_when_measured_again_from_the_files(tuned, leg):
    code, out, doc = tuned
    assert code == 0 and doc["verdict"]["confirmed"]
    g, p, rise, hold = _written(out, "exhaust")
    assert "lvvactl tune" in g.provenance.entries["vel_gain_A_s_per_m"][1]
    # the drive's current loop is the asked design: Cp = w L, Ci = w R (pole-zero cancel)
    c = circuit(p)
    w = 2 * math.pi * CURRENT_HZ
    assert p.drive.current_kp_V_per_A == pytest.approx(w * c.inductance_H, rel=1e-4)
    assert p.drive.current_ki_V_per_A_s == pytest.approx(w * c.resistance_ohm, rel=1e-4)
    # every loop break, on the python-control systems built from the files
    base = base_from_scenario(leg, "exhaust", p, g)
    op = operating_points(p, base.gas, base.lift_m)["hold"]
    ms = loop_margins(build_loops(p, g, op), p)
    assert all(m.meets(45.0, 6.0) for m in ms.values()), {k: m.phase_margin_deg
                                                           for k, m in ms.items()}
    # the spread, drawn afresh with another seed than the search's and its check
    v = SpreadCheck(base, Robustness(seed=7, spread=Spread(delay_ticks=(0, 0))),
                    Constraints()).judge(gains_case(g, rise, hold), stop_early=False)
    assert v.passed >= 0.97 * v.total  # 99 % claimed on the search's draws (see README)
    # Copley's one documented gain scaling: Vff 16384 = 100 % (CME 2 User Guide)
    vff = next(r for r in doc["after"]["copley"] if r["name"] == "Vff")
    assert vff["drive_value"] == round(16384 * g.vel_ff)
    assert all(r["drive_value"] is None for r in doc["after"]["copley"] if r["name"] != "Vff")


def test_what_the_report_says_is_true(tuned):
    _, _, doc = tuned
    rows = {r["figure"]: r for r in doc["after"]["agreement"]}
    for fig in ("lift_time_s", "close_time_s", "response_time_s", "peak_velocity_m_per_s"):
        assert rows[fig]["agree"], fig  # linear model and emulator, figures that can part
    seat = rows["seating_velocity_m_per_s"]
    assert not seat["agree"] and "seat" in seat["note"]  # the linear model has none
    for side in ("before", "after"):
        for st in doc[side]["steps"].values():
            for model in ("linear", "emulated"):
                f = st[model]
                assert f["overshoot_pct"] >= 0.0
                assert f["reached"] or "never reached" in f["words"]
    # the breakdown's 'both' row is the compiled kernel's run; the proof's is the harness's
    both, emu = doc["breakdown"]["both"], doc["after"]["emulated"]
    for k in ("lift_time_s", "energy_cycle_J", "peak_current_A"):
        assert both[k] == pytest.approx(emu[k], rel=1e-9), k
    # the shipped exhaust gains miss the actuator break's 45 deg (36.7, issue 11's model)
    assert not doc["before"]["margins_met"]
    act = doc["before"]["margins"]["hold"]["actuator"]
    assert act["phase_margin_deg"] == pytest.approx(36.7, abs=0.3)
    assert act["broken_at"] == "current command"


def test_the_tuned_drive_file_through_a_scenario_changes_the_run_as_the_tuner_predicted(
        tuned, leg, tmp_path):
    _, out, doc = tuned
    rise, hold = (doc["after"][k] for k in ("rise_time_s", "hold_s"))
    sc = yaml.safe_load(Path(leg.path).read_text())
    ex = next(v for v in sc["valves"] if v["name"] == "exhaust")
    ex["plant_overrides"] = str(out / "exhaust-drive.yaml")
    ex["gains"] = str(out / "exhaust-gains.yaml")
    for ev in sc["sequence"]["events"]:
        if ev["valve"] == "exhaust":
            ev["rise_time_s"], ev["hold_s"] = rise, hold
    sc["valves"] = [ex]
    sc["sequence"]["events"] = [e for e in sc["sequence"]["events"] if e["valve"] == "exhaust"]
    sc["duration_s"], sc["sequence"]["cycles"] = 0.101, 1  # a tick past the cycle, as tune
    (tmp_path / "sc.yaml").write_text(yaml.safe_dump(sc))
    tr = run_scenario(load_scenario(tmp_path / "sc.yaml"))["exhaust"]
    dt = 1 / load_gains(out / "exhaust-gains.yaml").control_rate_hz
    n = round(0.1 / dt) * round(tr.meta["dt_current"] ** -1 * dt) + 1
    trig = round(sc["sequence"]["events"][0]["time_s"] / dt)
    got = cycles.figures_of_run(Trace(tr.data[:n], tr.meta), trig, dt,
                                sc["sequence"]["events"][0]["lift_m"], rise, hold, 2e-5)
    for k in ("lift_time_s", "peak_current_A", "peak_voltage_V", "energy_cycle_J",
              "seating_velocity_m_per_s"):
        assert got[k] == pytest.approx(doc["after"]["emulated"][k], rel=1e-9), k
    assert not np.isclose(got["peak_voltage_V"], doc["before"]["emulated"]["peak_voltage_V"],
                          rtol=0.01)


def test_gains_the_firmware_would_refuse_are_not_confirmed_nor_written(tmp_path):
    """tune's own checks (its trigger, margins, spread) passed a 700 Hz current loop's exhaust
    gains whose standard opening (hil.gains_judge: 5.52 mm in 16 ms) lands at 0.079 m/s: the
    firmware refuses them at every run's load and on a master's SDO write. The verdict says
    why and nothing is written."""
    code = main(["tune", "exhaust", "--current-bw", "700", "--out", str(tmp_path), "--json",
                 "--no-figures", *NO_DELAY])
    doc = json.loads((tmp_path / "report.json").read_text())
    assert code == 1 and not doc["verdict"]["confirmed"]
    assert "the firmware would refuse them" in doc["verdict"]["reason"]
    assert "landed at" in doc["verdict"]["reason"]
    assert not (tmp_path / "exhaust-gains.yaml").exists()


def test_an_asked_bandwidth_is_honoured_in_the_gains_written(tmp_path, leg):
    """Issue 11: '--velocity-bw 60' and '--position-ratio 1.2' wrote the default gains."""
    code = main(["tune", "exhaust", "--velocity-bw", "80", "--position-ratio", "4",
                 "--no-figures", "--out", str(tmp_path), *NO_DELAY])
    assert code == 0
    g, p, _, _ = _written(tmp_path, "exhaust")
    base = base_from_scenario(leg, "exhaust", p, g)
    ms = loop_margins(build_loops(p, g, operating_points(p, base.gas, base.lift_m)["hold"]))
    assert ms["velocity"].crossover_hz == pytest.approx(80.0, rel=2e-3)
    assert ms["position"].crossover_hz == pytest.approx(20.0, rel=2e-3)


@pytest.mark.parametrize("argv,where,words", [
    (["--velocity-bw", "1600"], "--velocity-bw", "Nyquist"),
    (["--velocity-bw", "300"], "--velocity-bw", "allow at most"),
    (["--position-ratio", "1.2", "--velocity-bw", "80"], "--position-ratio", "at least"),
    (["--max-voltage", "5"], "--max-voltage", "needs"),
    (["--objective", "energy", "--max-lift-time", "3"], "--max-lift-time", "out of reach"),
    # (since issue 18 these are refused at parse time, by argparse, with the flag's range)
    (["--current-bw", "-5"], "--current-bw", "outside (0, 50000] Hz"),
    (["--samples", "50"], "--samples", "200"),
    (["--delay", "2:1"], "--delay", "LO must not exceed HI"),
    (["--delay", "a:b"], "--delay", "LO:HI"),
    (["--pass-rate", "1.5"], "--pass-rate", "(0, 1]"),
    (["--exchange-delay", "-1"], "--exchange-delay", "[0, 16] ticks"),
])
def test_impossible_inputs_are_one_line_and_exit_2(argv, where, words, capsys, tmp_path):
    try:
        code = main(["tune", "exhaust", "--out", str(tmp_path), *argv])
    except SystemExit as exc:  # refused by argparse, which exits 2 itself
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith((f"lvvactl tune: {where}", f"lvvactl tune: argument {where}")) \
        and words in err[-1], err[-1]
    assert not (tmp_path / "exhaust-gains.yaml").exists()


def test_no_gains_holding_is_refused_with_the_values_that_would(capsys, tmp_path):
    """The issue's suggested spread (0-2 ticks of exchange delay) with one tick inside every
    margin: no gain set of the family lands the intake softly at 2 ticks (measured: every
    2-tick sample of every candidate fails). The refusal says so, by delay; and since the
    margins are now judged on each draw with its own delay (issue 22; a tick costs the
    actuator break about 16 deg), no remedy it can check lets the closest candidate hold
    (limits and margins with PM at least 10 deg, a pass rate of at least 0.5, the shorter
    range 0:1 searched again), so none is offered rather than one that would not hold.
    Nothing is written."""
    code = main(["tune", "intake", "--exchange-delay", "1", "--delay", "0:2", "--no-figures",
                 "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 2 and err.startswith("lvvactl tune: spread: no gains hold")
    two = re.search(r"2 tick\(s\) (\d+)/(\d+)", err)
    assert two and int(two.group(1)) == 0 and int(two.group(2)) > 0
    assert err.endswith("would hold with: none found"), err
    assert not list(tmp_path.glob("*.yaml"))


def test_a_linear_design_that_breaks_a_limit_is_reported_not_written(tmp_path):
    """--no-search proves the linear design; asked to land at 1 mm/s it cannot: exit 1,
    the broken constraint named, and no gains file (gains that do not hold are never
    written)."""
    code = main(["tune", "intake", "--no-search", "--no-figures", "--max-seating-velocity",
                 "0.001", "--out", str(tmp_path)])
    doc = json.loads((tmp_path / "report.json").read_text())
    assert code == 1 and not doc["verdict"]["confirmed"]
    assert "seating velocity" in doc["verdict"]["reason"]
    assert not (tmp_path / "intake-gains.yaml").exists()
    assert doc["after"]["margins_met"]  # the design itself keeps its margins
