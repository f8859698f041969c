"""The Python API (lvvactl.api, re-exported by the package; issue 20, item 5): its docstring
examples run as doctests here, and each job returns what its command wrote, read back.

The expectations come from elsewhere than the call: the synth record's true mass (hil/synth),
the tune report's own nominal run for the bundle's lift, argparse's own refusal for a bad flag.
"""

from __future__ import annotations

import doctest
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import lvvactl
from lvvactl import api
from lvvactl.errors import ConfigError
from lvvactl.hil import scenario, synth
from lvvactl.tuning import spread


@pytest.mark.parametrize("module", [api, scenario, spread], ids=["api", "scenario", "spread"])
def test_the_docstring_examples_run(module) -> None:  # noqa: ANN001
    res = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 0 and res.failed == 0, res


def test_importing_the_package_loads_no_emulator() -> None:
    """`import lvvactl` stays as light as `lvvactl --help` (the CLI's lazy imports)."""
    code = ("import sys, lvvactl; print(sorted(m for m in ('numpy', 'numba', 'can', 'control', "
            "'lvvactl.hil.scenario') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
    assert lvvactl.Scenario is scenario.Scenario


def test_a_bad_or_unknown_option_is_a_config_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--step"):
        lvvactl.run("leg-10hz", step=-1.0, out=tmp_path)
    with pytest.raises(ConfigError, match="--velocity"):
        lvvactl.run("leg-10hz", velocity=3, out=tmp_path)
    with pytest.raises(ConfigError, match="no such scenario.*leg-10hz"):
        lvvactl.run("leg10hz", out=tmp_path)


def test_validate_returns_the_written_model_and_what_is_left(tmp_path: Path) -> None:
    rec = synth.write_csv(tmp_path / "mass.csv", synth.make_record("mass", 2.0, 3))
    res = lvvactl.validate(rec, "plant/exhaust.yaml", out=tmp_path / "v", no_figure=True)
    written = [e["key"] for e in res.report["effects"] if e.get("written")]
    assert written == ["mass"] and res.report["unexplained"] == []
    model = yaml.safe_load(Path(res.report["updated_model"]).read_text())
    mass = model["mechanics"]["moving_mass_kg"]
    truth = synth.EFFECTS["mass"].overrides["mechanics"]["moving_mass_kg"]
    assert (mass["value"] if isinstance(mass, dict) else mass) == pytest.approx(truth, rel=0.01)
    assert res.files["report.txt"].read_text() == res.text


@pytest.mark.slow
def test_tune_then_run_with_its_bundle(tmp_path: Path) -> None:
    """tune -> run(gains=[bundle]): the run's lift is the report's nominal one (the bus and
    the compiled loop give the same trace; here the compiled loop)."""
    tuned = lvvactl.tune("exhaust", delay="0:0", no_figures=True, out=tmp_path / "t")
    assert tuned.status == 0 and (tuned.out / "bundle.yaml").is_file()
    nominal = tuned.report["after"]["emulated"]["lift_time_s"]
    res = lvvactl.run("leg-10hz", loop="inprocess", quick=True, no_fit=True, no_figure=True,
                      gains=[tuned.out], out=tmp_path / "r")
    lift = res.report["valves"]["exhaust"]["lift_time_s"]["emulated"]
    assert lift == pytest.approx(nominal, rel=1e-6)
    untuned = lvvactl.run("leg-10hz", loop="inprocess", quick=True, no_fit=True,
                          no_figure=True, out=tmp_path / "u")
    assert abs(untuned.report["valves"]["exhaust"]["lift_time_s"]["emulated"] - nominal) > 1e-4


def test_what_an_outside_tester_found_in_the_api(tmp_path: Path) -> None:
    """check=True raised FileNotFoundError (nothing written to read back); a switch given 0
    or "false" was refused naming the value, not the option; sweep's optional valve could not
    be left out; a missing trace was a bare FileNotFoundError (helper-28, issue 20)."""
    checked = lvvactl.run("leg-10hz", loop="inprocess", check=True, out=tmp_path / "c")
    assert checked.status == 0 and checked.traces == {} and "check" in checked.text
    assert not (tmp_path / "c" / "trace.npz").exists()
    for value in (0, "false"):
        with pytest.raises(ConfigError, match="quick: .*a switch takes True or False"):
            lvvactl.run("leg-10hz", loop="inprocess", quick=value, out=tmp_path)
    assert lvvactl.sweep("tradeoff", check=True, out=tmp_path / "s").status == 0
    with pytest.raises(ConfigError, match="nope.npz: cannot read a trace"):
        lvvactl.load_traces(tmp_path / "nope.npz")
