"""`lvvactl new-rig` (issue 20, item 1): a plant, gains and scenario file for a user's own
actuator from a datasheet's numbers, every value marked where it comes from, checked by the
plant file's own bounds, and a rig that runs, tunes and takes its tuned bundle.

The expectations are physics and the tool's other commands, not the numbers given: the run's
measured lift reaches the trigger's (the generated gains track), its seating velocity stays
under the tune's bound, and the tune confirms a design on the generated spread."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvvactl.cli import main
from lvvactl.hil.trace import load_traces
from lvvactl.plant.params import load_plant

DATASHEET = ["--resistance", "4.2", "--inductance", "2.1e-3", "--force-constant", "18",
             "--mass", "0.3", "--stroke", "8e-3"]


def _main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:   # argparse refuses a flag itself, exit 2
        return int(exc.code)


@pytest.fixture(scope="module")
def rig(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rig")
    assert main(["new-rig", "myvalve", *DATASHEET, "--out", str(out)]) == 0
    return out


def _leaves(doc: object, path: str = "") -> list[tuple[str, object]]:
    """Every number of a document with the mapping that holds it."""
    out = []
    if isinstance(doc, dict):
        if "value" in doc:
            return [(path, doc)]
        for k, v in doc.items():
            out += _leaves(v, f"{path}.{k}" if path else k)
    elif isinstance(doc, list):
        for j, v in enumerate(doc):
            out += _leaves(v, f"{path}[{j}]")
    elif isinstance(doc, int | float) and not isinstance(doc, bool):
        out.append((path, doc))
    return out


def test_every_value_says_where_it_comes_from(rig: Path) -> None:
    plant = yaml.safe_load((rig / "myvalve.yaml").read_text())
    gains = yaml.safe_load((rig / "myvalve-gains.yaml").read_text())
    bare = []
    for doc, skip in ((plant, ("spread.",)), (gains, ("current_limit_A",))):
        for path, leaf in _leaves(doc):
            if path.startswith(skip):
                continue
            if not (isinstance(leaf, dict) and ({"source", "assumed"} & set(leaf))):
                bare.append(path)
    assert bare == []
    given = plant["coils"][0]["resistance_ohm"]
    assert given["value"] == 4.2 and "--resistance" in given["source"]
    assert "assumed" in plant["drive"]["resistance_ohm"]
    kp = plant["drive"]["current_kp_V_per_A"]
    assert kp["source"].startswith("derived") and kp["value"] == pytest.approx(
        2 * np.pi * 1000 * 2.1e-3)
    p = load_plant(rig / "myvalve.yaml")
    assert p.mechanics.moving_mass_kg == 0.3


def test_the_rig_runs_and_its_valve_lifts_to_the_trigger(rig: Path, tmp_path: Path,
                                                         capsys) -> None:  # noqa: ANN001
    out = tmp_path / "run"
    assert main(["run", str(rig / "myvalve-scenario.yaml"), "--loop", "inprocess", "--quick",
                 "--no-fit", "--no-figure", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert list(doc["valves"]) == ["myvalve"]
    sc = yaml.safe_load((rig / "myvalve-scenario.yaml").read_text())
    lift = sc["sequence"]["events"][0]["lift_m"]
    x = load_traces(out / "trace.npz")["myvalve"]["x"]
    assert x.max() == pytest.approx(lift, rel=0.02)   # measured, not the command
    assert x[-1] < 5e-5                                # and back on its seat
    assert doc["valves"]["myvalve"]["seating_velocity_m_per_s"]["emulated"] < 0.05


@pytest.mark.parametrize("flags", [["--control-rate", "1000"], ["--mass", "2"]],
                         ids=["1kHz", "2kg"])
def test_a_slower_loop_or_a_heavier_valve_gets_gains_and_an_opening_it_can_run(
        tmp_path: Path, capsys, flags) -> None:  # noqa: ANN001
    """A 1 kHz loop (the drive's rate across processes) and a 2 kg valve: both were refused
    with the derived gains (the user had to tune first: issue 20). The derived velocity loop
    is a tenth of the rate with its filter below the Nyquist rate, and the rise at least two
    of its periods; the measured lift reaches the trigger's and the valve seats gently."""
    out = tmp_path / "rig"
    assert main(["new-rig", "v", *DATASHEET, *flags, "--out", str(out)]) == 0
    capsys.readouterr()
    gains = yaml.safe_load((out / "v-gains.yaml").read_text())
    rate = gains["control_rate_hz"]["value"]
    assert gains["vel_filter_hz"]["value"] < rate / 2
    assert main(["run", str(out / "v-scenario.yaml"), "--loop", "inprocess", "--quick",
                 "--no-fit", "--no-figure", "--out", str(tmp_path / "run"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    lift = yaml.safe_load((out / "v-scenario.yaml").read_text())["sequence"]["events"][0][
        "lift_m"]
    x = load_traces(tmp_path / "run" / "trace.npz")["v"]["x"]
    assert x.max() == pytest.approx(lift, rel=0.02) and x[-1] < 5e-5
    assert doc["valves"]["v"]["seating_velocity_m_per_s"]["emulated"] < 0.05


@pytest.mark.parametrize(("flags", "says"), [
    (["--mass", "-1"], "--mass"),
    (["--stroke", "0.2"], "--stroke"),
    (["--stroke", "0.05"], "--stroke"),           # the file's bound is open: < 0.05
    (["--preload", "1500"], "--preload"),          # the file's own +-1 kN
    # rigs that load but cannot run their own opening (outside tester: both were written
    # and ran with exit 0, seating at 0.22 and 1.22 m/s, the second past its stop)
    # (the first with the 2.8 ms rise derived then; the rise now derived, at least two
    # periods of the velocity loop, 13.4 ms, runs it)
    # (since issue 21 the firmware refuses an opening faster than its gains are proven at:
    # the 2.8 ms rise given is refused at load, naming it, before the run that seated at 0.2)
    (["--resistance", "1.5", "--inductance", "1.5e-4", "--force-constant", "3", "--mass",
      "0.02", "--stroke", "5e-4", "--rise-time", "0.0028"], "--rise-time"),
    # the derived gains refused by the firmware's judge: the flags they come from named (a
    # 50 Hz velocity loop cannot follow the judge's standard 16 ms opening; 1 kHz, refused
    # before its velocity filter was held below the Nyquist rate, runs: below)
    (["--control-rate", "500"], "--control-rate"),
    (["--encoder", "1e-4", "--stroke", "1e-3"], "--encoder"),
    (["--pressure", "1e5"], "--valve-area"),
    (["--current-limit", "25"], "--current-limit"),
])
def test_a_bad_datasheet_number_is_one_line_naming_its_flag(tmp_path: Path, capsys, flags,
                                                            says) -> None:  # noqa: ANN001
    argv = list(DATASHEET)
    for j in range(0, len(flags), 2):      # a flag given again replaces the datasheet's
        if flags[j] in argv:
            k = argv.index(flags[j])
            del argv[k:k + 2]
    code = _main(["new-rig", "r", *argv, *flags, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and says in err[0], err
    assert list(tmp_path.iterdir()) == []              # nothing written


def test_a_derived_opening_is_raised_to_the_rise_the_gains_are_proven_at(tmp_path: Path,
                                                                         capsys) -> None:
    """A slow coil (20 ohm, 80 mH): its derived opening clipped the supply and was refused
    (`--supply`); the firmware takes no opening faster than its gains pass the judge at, so
    new-rig derives one no faster than that (said in the scenario's sources) and the rig is
    written and runs its opening (the run's checks: to its lift, seated softly)."""
    argv = list(DATASHEET)
    flags = ["--resistance", "20", "--inductance", "0.08", "--force-constant", "30"]
    for j in range(0, len(flags), 2):
        if flags[j] in argv:
            k = argv.index(flags[j])
            del argv[k:k + 2]
    assert _main(["new-rig", "r", *argv, *flags, "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    doc = yaml.safe_load((tmp_path / "r-scenario.yaml").read_text())
    assert "raised to" in doc["sources"]["rise"]
    from lvvactl.hil import assemble
    from lvvactl.hil.scenario import load_scenario

    sc = load_scenario(tmp_path / "r-scenario.yaml")
    proven = assemble.setups_for(sc)[0].ctrl_consts.rise_min
    assert doc["sequence"]["events"][0]["rise_time_s"] == pytest.approx(proven)


def test_a_name_too_long_for_its_files_is_refused_before_anything_is_written(
        tmp_path: Path, capsys) -> None:  # noqa: ANN001
    """A 243-character name wrote two files, then a traceback (ENAMETOOLONG)."""
    assert _main(["new-rig", "w" * 243, *DATASHEET, "--out", str(tmp_path)]) == 2
    assert "at most 64" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_files_there_are_not_overwritten_without_force(rig: Path, capsys) -> None:  # noqa: ANN001
    assert _main(["new-rig", "myvalve", *DATASHEET, "--out", str(rig)]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.slow
def test_tune_confirms_a_design_and_run_takes_its_bundle(rig: Path, tmp_path: Path,
                                                         capsys) -> None:  # noqa: ANN001
    tuned = tmp_path / "tuned"
    assert main(["tune", "myvalve", "--scenario", str(rig / "myvalve-scenario.yaml"),
                 "--out", str(tuned), "--no-figures", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    nominal = report["after"]["emulated"]["lift_time_s"]
    assert main(["run", str(rig / "myvalve-scenario.yaml"), "--gains", str(tuned), "--loop",
                 "inprocess", "--quick", "--no-fit", "--no-figure", "--out",
                 str(tmp_path / "r"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["valves"]["myvalve"]["lift_time_s"]["emulated"] == pytest.approx(nominal,
                                                                                rel=1e-6)


def test_the_figure_draws_the_rigs_own_drive_limits_and_both_energies(tmp_path: Path) -> None:
    """A 24 V / 5 A drive's figure shows 24 V and 5 A, not the paper's 60 V / 15 A; the
    energy panel names net and drawn; the zoomed column is the bench's first averaged cycle."""
    from lvvactl.hil.assemble import run_scenario
    from lvvactl.hil.figures import lift_axes
    from lvvactl.hil.scenario import load_scenario

    assert main(["new-rig", "lowv", *DATASHEET, "--supply", "24", "--current-limit", "5",
                 "--out", str(tmp_path)]) == 0
    traces = run_scenario(load_scenario(tmp_path / "lowv-scenario.yaml"))
    fig = lift_axes(traces)
    current, voltage, energy = fig.axes[2 * 2], fig.axes[3 * 2], fig.axes[4 * 2]
    dashed = {ax: sorted({round(abs(float(ln.get_ydata()[0])), 6) for ln in ax.lines
                          if ln.get_linestyle() == "--"}) for ax in (current, voltage)}
    assert dashed == {current: [5.0], voltage: [24.0]}
    labels = [t.get_text() for t in energy.get_legend().get_texts()]
    assert any("drawn" in t for t in labels) and any("net" in t for t in labels)
    assert "cycle 2" in fig.axes[1].get_title()


def test_the_rigs_bus_run_equals_its_compiled_loop_sample_for_sample(rig: Path) -> None:
    """The README's claim for every scenario, here with a rise off the shipped ones' round
    numbers (new-rig's 16.39 ms): the compiled loop planned from the YAML's 0.01639 s, the
    firmware over the bus from the frame's 1639 x 10 us; the references differed in the last
    bit and, at a mode switch, a tick apart (x up to 0.22 mm; outside tester, issue 20)."""
    from lvvactl.hil.assemble import run_scenario
    from lvvactl.hil.bus import BusSettings
    from lvvactl.hil.lockstep import run_over_bus
    from lvvactl.hil.scenario import load_scenario

    sc = load_scenario(rig / "myvalve-scenario.yaml")
    rise = sc.sequence.events[0].rise_time_s
    assert round(rise * 1e5) != rise * 1e5    # not exactly on the frame's grid as a float
    inproc = run_scenario(sc)["myvalve"].data
    bus = run_over_bus(sc, BusSettings.parse("virtual")).traces["myvalve"].data
    assert inproc.shape == bus.shape
    assert np.array_equal(inproc, bus, equal_nan=True)
