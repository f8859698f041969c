"""One place sets a valve up: limits reconciled the same on every path, one timebase, plant
overrides applied or refused, one lumped view of the coil branches."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvvactl.controller.gains import gains_file, load_gains
from lvvactl.errors import ConfigError
from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.lockstep import run_over_bus
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.setup import setup_valve, timebase
from lvvactl.plant.params import load_plant
from lvvactl.tuning.batch import base_from_scenario, run_case


def _scenario(tmp_path, leg, gains_changes=None, valve_changes=None, rise_s=None):
    """leg-10hz with the intake's gains file and valve entry changed."""
    doc = yaml.safe_load(Path(leg.path).read_text())
    intake = next(v for v in doc["valves"] if v["name"] == "intake")
    if gains_changes:
        g = yaml.safe_load(gains_file("intake").read_text())
        g.update(gains_changes)
        (tmp_path / "g.yaml").write_text(yaml.safe_dump(g))
        intake["gains"] = str(tmp_path / "g.yaml")
    intake.update(valve_changes or {})
    if rise_s is not None:
        for ev in doc["sequence"]["events"]:
            if ev["valve"] == "intake":
                ev["rise_time_s"] = rise_s
    doc["duration_s"] = 0.1
    doc["sequence"]["cycles"] = 1
    (tmp_path / "sc.yaml").write_text(yaml.safe_dump(doc))
    return load_scenario(tmp_path / "sc.yaml")


def test_a_25_A_gains_file_runs_alike_in_process_and_over_the_bus(tmp_path, leg):
    """The controller's 25 A is clamped to the drive's limit at set-up, on both paths, and the
    clamp bites. The drive here is one of 7 A (a plant override): at the shortest rise the
    firmware takes (12 ms, hil.gains_judge.shortest_rise) the intake asks for 7.8 A at most,
    so against the paper's 15 A drive the clamp never bites (a 6 ms rise, which asked for
    more than 15 A, is now refused: it is faster than the gains are proven at)."""
    drive = {"plant_overrides": {"drive": {"current_limit_A": {"value": 7.0,
                                                                "source": "test"}}}}
    sc = _scenario(tmp_path, leg, {"current_limit_A": 25.0}, drive, rise_s=0.012)
    setup = setup_valve(sc.valve("intake"), sc.path)
    assert setup.gains.current_limit_A == 7.0
    assert any("25 A clamped to 7 A" in n and "drive.current_limit_A" in n
               for n in setup.notes)
    inproc, bus = run_scenario(sc), run_over_bus(sc).traces
    for name in inproc:
        assert np.array_equal(inproc[name].data, bus[name].data), name
    assert np.abs(inproc["intake"]["i_cmd"]).max() == pytest.approx(7.0, abs=1e-3)


def test_a_scenario_opening_faster_than_the_gains_are_proven_at_is_refused_at_load(tmp_path,
                                                                                   leg):
    """One line naming the event and both rises, before any run (the firmware would refuse
    the trigger on every path and the valve never open)."""
    sc = _scenario(tmp_path, leg, rise_s=0.006)
    with pytest.raises(ConfigError) as e:
        run_scenario(sc)
    assert "valve intake" in e.value.where and e.value.where.endswith("rise_time_s")
    assert "6 ms opens faster than the 12 ms the gains are proven at" in e.value.reason


def test_a_limit_within_the_drive_is_kept_as_it_is(leg):
    setup = setup_valve(leg.valve("intake"), leg.path)
    assert setup.gains.current_limit_A == load_gains("intake").current_limit_A
    assert setup.notes == ()


def test_the_rate_check_is_one_and_the_same_for_the_harness_and_the_sweeps(leg):
    """A control rate that does not divide the current loop: the same refusal everywhere."""
    g = dataclasses.replace(load_gains("intake"), control_rate_hz=4000.0)
    with pytest.raises(ConfigError, match="must divide the current loop rate") as a:
        setup_valve(leg.valve("intake"), leg.path, gains=g)
    base = base_from_scenario(leg, "intake", gains=g)
    with pytest.raises(ConfigError, match="must divide the current loop rate") as b:
        run_case(base)
    assert a.value.reason == b.value.reason


def test_the_timebase_is_derived_once_from_the_records(intake):
    tb = timebase(intake, load_gains("intake"), "t")
    assert tb.control_dt_s == 1.0 / 3000.0 and tb.current_dt_s == 1.0 / 15000.0
    assert tb.periods_per_tick == 5 and tb.steps_per_period == 2
    assert tb.ticks(0.1) == 300 and tb.tick_of(0.03) == 90
    with pytest.raises(ConfigError, match="no larger than the current-loop period"):
        timebase(intake, load_gains("intake"), "t", step_s=1e-3)


def test_plant_overrides_are_applied(tmp_path, leg):
    """A drive with a slower current loop (the way `lvvactl tune` writes its drive file) must
    change the run: half the shipped loop's bandwidth (Kp 6.75 V/A, Ki 9267 V/(A s) against
    13.51 and 18535) follows the commanded current worse (RMS error 0.40 A against 0.25 A at
    the scenario's 14 ms rise, measured; at least 1.3 times at the 20 ms run here), inline or
    as a file alike; a loop too slow to follow (Kp 1 V/A, Ki 10) is
    refused before any run, in process as on the bus (the firmware's judge: its model's
    standard opening faults)."""
    def drive(kp: float, ki: float) -> dict:
        return {"drive": {"current_kp_V_per_A": {"value": kp, "source": "test"},
                          "current_ki_V_per_A_s": ki}}

    def rms_error(tr) -> float:  # noqa: ANN001
        return float(np.sqrt(np.mean((tr["i"] - tr["i_cmd"]) ** 2)))

    (tmp_path / "drive.yaml").write_text(yaml.safe_dump(drive(6.75, 9267.0)))
    # a 20 ms rise: the slower loop's gains are proven at 15 ms, not at the scenario's 14
    shipped = run_scenario(_scenario(tmp_path, leg, rise_s=0.02))["intake"]
    inline = _scenario(tmp_path, leg, valve_changes={"plant_overrides": drive(6.75, 9267.0)},
                       rise_s=0.02)
    as_file = _scenario(tmp_path, leg, valve_changes={"plant_overrides": "drive.yaml"},
                        rise_s=0.02)
    assert setup_valve(inline.valve("intake"), "t").plant.drive.current_kp_V_per_A == 6.75
    a, b = run_scenario(inline)["intake"], run_scenario(as_file)["intake"]
    assert np.array_equal(a.data, b.data)
    assert rms_error(a) > 1.3 * rms_error(shipped)
    slow = _scenario(tmp_path, leg, valve_changes={"plant_overrides": drive(1.0, 10.0)},
                     rise_s=0.02)
    with pytest.raises(ConfigError, match="standard opening .* faulted"):
        run_scenario(slow)


def test_an_override_the_plant_file_cannot_take_is_refused_with_its_name(tmp_path, leg):
    sc = _scenario(tmp_path, leg, valve_changes={
        "plant_overrides": {"drive": {"current_kp_V_per_a": 1.0}}})
    with pytest.raises(ConfigError) as e:
        setup_valve(sc.valve("intake"), sc.path)
    text = str(e.value)
    assert "plant_overrides" in text and "did you mean 'current_kp_V_per_A'" in text


def test_the_lumped_circuit_of_unequal_branches(intake):
    """R, L, kf, kb of two unequal branches behind R0, against the circuit by hand."""
    doc = {"coils": [{"resistance_ohm": 4.0, "inductance_H": 4e-3, "force_constant_N_per_A": 40.0,
                      "back_emf_V_s_per_m": 40.0},
                     {"resistance_ohm": 6.0, "inductance_H": 2e-3, "force_constant_N_per_A": 30.0,
                      "back_emf_V_s_per_m": 30.0}], "drive": {"resistance_ohm": 0.3}}
    p = load_plant("intake", doc)
    c = p.lumped
    assert c.resistance_ohm == pytest.approx(0.3 + 4 * 6 / 10)
    assert c.inductance_H == pytest.approx(1 / (1 / 4e-3 + 1 / 2e-3))
    assert c.current_share == pytest.approx((0.6, 0.4))  # conductance shares at DC
    assert c.force_constant_N_per_A == pytest.approx(0.6 * 40 + 0.4 * 30)
    assert c.back_emf_V_s_per_m == pytest.approx(0.6 * 40 + 0.4 * 30)


def test_bench_tuner_and_identification_use_the_one_lumped_view(intake):
    from lvvactl.identify.balances.balance import view_plant
    from lvvactl.tuning.linear import circuit

    kf = intake.lumped.force_constant_N_per_A
    assert kf == pytest.approx(41.2)  # two equal coils share the drive current evenly
    assert circuit(intake) == intake.lumped
    v = view_plant(intake)
    assert (v.kf, v.kb, v.r_eq, v.l_eq) == (kf, intake.lumped.back_emf_V_s_per_m,
                                            intake.lumped.resistance_ohm,
                                            intake.lumped.inductance_H)
