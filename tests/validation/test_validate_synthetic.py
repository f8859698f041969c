"""Emulator records with one effect switched on that the model lacks: the validator must name
it, fit it, and leave a parameter file with which the emulator reproduces the record better
(the simulation error falls); on the null record it must report nothing, its residual white and
uncorrelated; an effect outside the library must come out unexplained, not misnamed."""

from __future__ import annotations

import numpy as np
import pytest

from lvvactl.hil.synth import EFFECTS
from lvvactl.identify.diagnosis.report import summary, to_text
from lvvactl.identify.selection.trials import split_theta
from lvvactl.plant.params import load_plant

EXPECTED = {  # effect -> (candidate, parameter index, true value) as the records are made
    "viscous": ("viscous", 0, 3.0),
    "coulomb": ("coulomb", 0, 1.5),
    "stribeck": ("stribeck", 0, 2.0),
    "constant": ("constant", 0, -3.0),
    "spring": ("spring", 0, 600.0),
    "mass": ("mass", 0, 0.27 - 0.224),
    "kf_scale": ("kf_scale", 0, 24.0 / 26.6 - 1),
    "resistance": ("resistance", 0, 7.2 - 6.3),
    "inductance": ("inductance", 0, 2.2e-3 - 1.6e-3),
    "back_emf": ("back_emf", 0, 23.0 / 26.6 - 1),
    "gas_decay": ("gas_decay", 0, 29000.0),
    "resistance_drift": ("resistance_drift", 0, 0.05),
    "current_offset": ("current_offset", 0, 0.03),
    "current_gain": ("current_gain", 0, 1 / 1.08 - 1),
    "encoder_scale": ("encoder_scale", 0, 1 / 1.06 - 1),
    # a skew's share and delay trade off below the filters' bandwidth: their product is what
    # the record determines (test_a_late_channel_is_named_with_its_delay)
    "voltage_gain": ("voltage_gain", 0, 1 / 0.95 - 1),
    "reluctance": ("reluctance", 0, 0.08),
    "voltage_offset": ("voltage_offset", 0, 0.3),
    "viscous_direction": ("viscous_direction", 0, 2.0),
}
# effects at the edge of what a 2 s record proves: named with their value, or unexplained, or
# (the two of them) not distinguishable from each other
MARGINAL = {"seal": ("seal", 0, np.pi * 0.008 * (0.3 * 0.01 - 0.05 * 0.002)),
            "gas_scale": ("gas_scale", 0, 6.5e-4 / 4.91e-4 - 1)}
WITH_EFFECT = [e for e in EFFECTS if e != "none" and not EFFECTS[e].outside
               and e not in MARGINAL]
# effects in the position read alone, which leave the valve's motion and current as they are
READ_ONLY = {"encoder_interpolation"}
# the delay a skew record is made with (hil/synth.py): share·tau must give it
DELAYS = {"current_skew": 2e-4, "position_skew": 2e-4, "voltage_skew": 2.0 / 15000.0,
          "pressure_skew": 5e-4}


def _found(res) -> set[str]:
    return {t.cand.key for t in res.selection.chosen}


@pytest.mark.parametrize("effect", WITH_EFFECT)
def test_names_the_missing_effect_and_the_error_drops(validated, effect: str) -> None:
    res = validated(effect)
    null = validated("none")
    assert _found(res) & EFFECTS[effect].expect, (effect, _found(res), res.selection.stop_reason)
    before, after = res.stages[0]["errors"], res.stages[-1]["errors"]
    floor = {b: null.stages[0]["errors"][b]["relative"] for b in before}
    worst = max(before, key=lambda b: before[b]["relative"] / floor[b])
    # most of the error above what noise and quantisation leave (the null record) is gone
    excess_before = before[worst]["relative"] - floor[worst]
    assert excess_before > 0.1 * floor[worst]
    assert after[worst]["relative"] - floor[worst] < 0.3 * excess_before
    # 1.65: the null record's error fell by a quarter when the samples a landing's impact
    # smears through the position filter were masked (signals.kink_reach); the leftover of a
    # fitted kf(x) or L(x) (the library's 5 knots on the record's stroke against the
    # record's profile) did not, and is 1.55-1.6 times that cleaner reference
    assert after[worst]["relative"] < LEFTOVER.get(effect, 1.65) * floor[worst]


# The fourth-order differences of the acceleration (balances/signals.py) took their bias out of
# the null record's force error: 0.00466 -> 0.00397 of the drive. A fitted eddy current's own
# leftover did not change (its error after 0.00727 -> 0.00710, above the floor in quadrature
# 0.0056 -> 0.0059; τ2 0.2045 -> 0.2043 ms, k 0.6092 -> 0.6095, R2 58.94 -> 58.93 Ω: the same
# fit), so against the cleaner floor it reads 1.79 times it (1.56 before); every other effect
# stays within 1.54 (kf(x) 1.60 -> 1.54)
LEFTOVER = {"eddy_current": 1.85}


@pytest.mark.parametrize("effect", sorted(EXPECTED))
def test_fitted_parameter_lands_on_the_truth(validated, effect: str) -> None:
    key, k, truth = EXPECTED[effect]
    sel = validated(effect).selection
    th = split_theta(sel.chosen, sel.final.theta)
    assert key in th, (effect, list(th))
    assert th[key][k] == pytest.approx(truth, rel=0.08)


@pytest.mark.parametrize("effect", sorted(MARGINAL))
def test_a_marginal_effect_is_named_right_or_unexplained(validated, effect: str) -> None:
    """The seal's friction acts mostly where the valve lands, next to the samples an impact
    smears: 0.45-0.5 % of the drive once those are masked, at the size an effect must have; a
    larger gas area and the seal predict the force balance alike to 0.04 % of the drive (BIC
    within 2, n_eff 1600). Named, the value is the truth; else the force residual is
    unexplained, or the two are said not distinguishable, or the excess above the noise floor
    is said to be below an effect's size; and nothing is written for them. That last: the
    seal's record left 0.182 N above the floor (0.51 % of the drive, over the 0.5 % size) while
    the acceleration's second-order differences read it low, 0.163 N (0.46 %) with the
    fourth-order ones (the null record's force error fell 0.00466 -> 0.00397 of the drive
    with them): the 0.51 % had the derivative's bias in it."""
    res = validated(effect)
    key, k, truth = MARGINAL[effect]
    found = _found(res)
    assert found <= EFFECTS[effect].expect, found
    if key in found:
        th = split_theta(res.selection.chosen, res.selection.final.theta)
        assert th[key][k] == pytest.approx(truth, rel=0.08)
        return
    undecided = res.selection.competition.get("undecided", {})
    assert any(u["balance"] == "force" for u in res.resid["unexplained"]) or (
        key in undecided and undecided[key].startswith("not distinguishable by this record")) \
        or res.resid["balances"]["force"]["whiteness"]["excess_small"]
    assert res.updated_path is None


def test_null_record_reports_nothing_missing(validated) -> None:
    res = validated("none")
    assert not res.selection.chosen
    doc = summary(res)
    assert doc["missing"] is False and doc["effects"] == []
    assert doc["errors"]["before"] == doc["errors"]["after"]
    assert doc["unexplained"] == []
    # against the channels' own noise (not a floor fitted to the residual) the emulator's
    # record is not quite white: its sub-sample timing leaves an excess below the size an
    # effect must have; then "white" is not said, and nothing is named for it
    for r in doc["residual_analysis"].values():
        assert r["uncorrelated"] and not r["structure"]
        w = r["whiteness"]
        assert r["white"] == (w["statistic"] < w["limit"])
        assert r["white"] or w["excess_rms"] < r["size_min"]
    text = to_text(doc)
    if doc["nothing_missing"]:
        assert "NOTHING MISSING" in text
    else:
        assert "NOTHING NAMED" in text and "NOT white" in text and "NOTHING MISSING" not in text
    assert res.updated_path is None


@pytest.mark.parametrize("effect", sorted(DELAYS))
def test_a_late_channel_is_named_with_its_delay(validated, effect: str) -> None:
    """Relative timing of x, i, u and p: the right channel, at the delay it was made with."""
    res = validated(effect)
    t = next(t for t in res.selection.chosen if t.cand.key == effect)
    share = split_theta(res.selection.chosen, res.selection.final.theta)[effect][0]
    assert share * t.nl == pytest.approx(DELAYS[effect], rel=0.15)


def test_a_late_position_is_not_taken_for_a_resistance(validated) -> None:
    """A late position moves the back-EMF in the voltage balance and the inertia in the force
    balance: one physics in both, never a coil resistance written in its place."""
    res = validated("position_skew")
    assert _found(res) == {"position_skew"}
    text = res.updated_path.read_text()
    assert "delay_s" in text and "resistance_ohm: 6.3\n" in text.replace("value: ", "")


def test_an_effect_outside_the_library_is_unexplained_not_misnamed(validated) -> None:
    """A tone the current channel picks up: no candidate is named, and the report says where
    the residual is left: its share, the signal (time) and the frequency."""
    from lvvactl.hil.synth import HUM_HZ

    res = validated("current_hum")
    assert not res.selection.chosen, _found(res)
    doc = summary(res)
    assert not doc["nothing_missing"]
    assert {u["balance"] for u in doc["unexplained"]} == {"force", "voltage"}
    for u in doc["unexplained"]:
        assert u["signal"] == "time" and u["at"] == pytest.approx(HUM_HZ, abs=0.2)
        assert u["share"] > 0.5
    assert "UNEXPLAINED" in to_text(doc) and "Hz" in to_text(doc)


@pytest.mark.parametrize("effect", WITH_EFFECT)
def test_the_updated_file_reproduces_the_record_better(validated, effect: str) -> None:
    """Every effect the tool names is one the emulator has: replayed with the updated file, the
    record's input gives outputs closer to the record (the simulation error falls)."""
    res = validated(effect)
    if effect == "gas_decay":   # the gas load is the scenario's: the replay carries it
        assert "scenario" in res.outcome["gas_decay"]
    else:
        assert res.updated_path is not None, res.outcome
        load_plant(res.updated_path)
    b, a = res.simulation["before"]["voltage"], res.simulation["after"]["voltage"]
    if effect in READ_ONLY:
        # an error in what the encoder reads: the motion and the current are the same with it
        # or without it, so only the position read can come closer (the current's error,
        # ten times the position's, would hide it in their sum); the current must not worsen
        assert a["x_rel"] < 0.97 * b["x_rel"] and a["i_rel"] <= 1.001 * b["i_rel"], (b, a)
    else:
        assert a["x_rel"] + a["i_rel"] < 0.97 * (b["x_rel"] + b["i_rel"]), (b, a)


@pytest.mark.parametrize("seed, rate", [(7, None), (11, 10000.0)])
def test_null_holds_for_other_noise_and_rates(make_csv, tmp_path, seed, rate) -> None:
    from lvvactl.identify.pipeline import Options, validate
    res = validate(make_csv("none", seconds=1.5, seed=seed, rate_hz=rate), "exhaust",
                   opts=Options(out_dir=tmp_path, simulate=False))
    assert not res.selection.chosen, [t.cand.key for t in res.selection.chosen]


def test_collinear_direction_friction_is_flagged(validated) -> None:
    """Coulomb friction differing by direction and a constant force look the same in motion."""
    res = validated("coulomb_direction")
    assert {"coulomb", "constant"} <= _found(res)
    assert "constant" in res.selection.flags["coulomb_direction"]


def test_sensor_effects_are_written_as_the_plants_sensors(validated) -> None:
    """A current gain is the current sensor's (what the drive regulates and the log holds)."""
    res = validated("current_gain")
    p = load_plant(res.updated_path)
    assert p.sensors.current.gain == pytest.approx(1.08, rel=0.01)
    assert "lvvactl validate" in res.updated_path.read_text()
    p = load_plant(validated("resistance_drift").updated_path)
    dr_dp = p.coils[0].resistance_ohm * p.coils[0].temperature_coefficient_per_K \
        * p.coils[0].thermal_resistance_K_per_W
    assert dr_dp == pytest.approx(0.05, rel=0.1)
    assert p.coils[0].thermal_time_constant_s == pytest.approx(0.5, rel=0.25)


def test_multi_branch_intake_record(make_csv, tmp_path) -> None:
    from lvvactl.identify.pipeline import Options, validate
    res = validate(make_csv("viscous", plant="intake"), "intake",
                   opts=Options(out_dir=tmp_path, simulate=False))
    assert _found(res) == {"viscous"}
    th = split_theta(res.selection.chosen, res.selection.final.theta)
    assert th["viscous"][0] == pytest.approx(3.0, rel=0.1)
    assert np.isfinite(res.stages[-1]["errors"]["voltage"]["relative"])


def _run_trace(scenario):
    """The scenario's exhaust valve run as the synthetic records are made (hil/synth.py: the
    compiled loop without the firmware's shortest-proven-rise refusal, which `lvvactl run`
    has since issue 21 and which refuses the records' 6 and 8 ms openings at load): the same
    `hil.run.run_setup` and the same set-up, with the scenario's plant file."""
    from lvvactl.hil.run import run_setup
    from lvvactl.hil.scenario import load_scenario
    from lvvactl.hil.setup import setup_valve

    sc = load_scenario(scenario)
    v = sc.valve("exhaust")
    return run_setup(setup_valve(v, sc.path), sc.events_for(v.name), sc.duration_s,
                     sc.record_every)


@pytest.mark.parametrize("effect", ["viscous", "mass", "resistance", "current_gain",
                                    "reluctance"])
def test_the_updated_file_run_as_the_record_was_made_reproduces_it_better(
        validated, make_csv, tmp_path, effect) -> None:
    from lvvactl.hil.synth import scenario_file
    from lvvactl.identify.records.record import read_record

    res = validated(effect)
    rec = read_record(make_csv(effect))
    seconds = float(rec.t[-1]) + 1e-3
    errs = {}
    for tag, plant in (("before", "exhaust"), ("after", res.updated_path)):
        tr = _run_trace(scenario_file(tmp_path / f"{tag}.yaml", plant, seconds))
        # the channels as the rig logged them: the trace's sensor readings
        errs[tag] = sum(np.linalg.norm(np.interp(rec.t, tr["t"], tr[f"{ch}_meas"])
                                       - getattr(rec, ch)) / np.linalg.norm(getattr(rec, ch))
                        for ch in ("i", "u"))
    assert errs["after"] < 0.8 * errs["before"], errs


def test_encoder_zero_off_the_seat_is_noticed(tmp_path) -> None:
    from lvvactl.hil.synth import make_record, write_csv
    from lvvactl.identify.pipeline import Options, validate
    d = make_record("viscous", 1.5, 3)
    d["x"] = d["x"] + 60e-6
    res = validate(write_csv(tmp_path / "off.csv", d), "exhaust",
                   opts=Options(out_dir=tmp_path, simulate=False))
    assert any("seat reads at" in n for n in res.rec.notes)
    assert _found(res) == {"viscous"}
    # the emulator has a position sensor: the updated file carries its zero, and read through
    # it the record's seat is at zero again
    p = load_plant(res.updated_path)
    assert p.sensors.position.offset_m == pytest.approx(60e-6, abs=3e-6)
    again = validate(res.rec.path, res.updated_path, opts=Options(out_dir=None, simulate=False))
    assert not any("seat reads at" in n for n in again.rec.notes)


def test_several_effects_at_once(tmp_path) -> None:
    """Five effects in one record: each named once, nothing extra, values on the truth."""
    from lvvactl.hil import synth
    from lvvactl.identify.pipeline import Options, validate
    combo = synth.Effect({"extra_forces": {"viscous_N_s_per_m": 2.0, "constant_N": -1.5,
                                           "coulomb_positive_N": 0.8, "coulomb_negative_N": 0.8},
                          "mechanics": {"moving_mass_kg": 0.25},
                          "coils": [{"resistance_ohm": 7.0, "inductance_H": 1.6e-3,
                                     "force_constant_N_per_A": 26.6,
                                     "back_emf_V_s_per_m": 26.6}]})
    synth.EFFECTS["_combo"] = combo
    try:
        path = synth.write_csv(tmp_path / "combo.csv", synth.make_record("_combo", 3.0, 5))
    finally:
        del synth.EFFECTS["_combo"]
    res = validate(path, "exhaust", opts=Options(out_dir=tmp_path, simulate=False))
    assert _found(res) == {"mass", "resistance", "constant", "viscous", "coulomb"}
    th = split_theta(res.selection.chosen, res.selection.final.theta)
    for key, truth in (("mass", 0.026), ("resistance", 0.7), ("constant", -1.5),
                       ("viscous", 2.0), ("coulomb", 0.8)):
        assert th[key][0] == pytest.approx(truth, rel=0.1), key


def test_a_sensor_and_a_plant_effect_at_once(tmp_path) -> None:
    """A late position channel, a current sensor reading 5 % high and viscous damping in one
    record: each named in its own terms, none taken for another."""
    from lvvactl.hil import synth
    from lvvactl.identify.pipeline import Options, validate
    combo = synth.Effect({"extra_forces": {"viscous_N_s_per_m": 2.5},
                          "sensors": {"position": {"delay_s": 2e-4},
                                      "current": {"gain": 1.05}}})
    synth.EFFECTS["_mixed"] = combo
    try:
        path = synth.write_csv(tmp_path / "mixed.csv", synth.make_record("_mixed", 2.0, 6))
    finally:
        del synth.EFFECTS["_mixed"]
    res = validate(path, "exhaust", opts=Options(out_dir=tmp_path, simulate=False))
    assert _found(res) == {"viscous", "position_skew", "current_gain"}, res.selection.flags
    th = split_theta(res.selection.chosen, res.selection.final.theta)
    # the viscous term is a force on the true current's scale: 2.5 N·s/m read through 1/1.05
    assert th["viscous"][0] == pytest.approx(2.5, rel=0.1)
    assert th["current_gain"][0] == pytest.approx(1 / 1.05 - 1, rel=0.1)
    t = next(t for t in res.selection.chosen if t.cand.key == "position_skew")
    assert th["position_skew"][0] * t.nl == pytest.approx(2e-4, rel=0.15)


def test_an_effect_that_helps_one_balance_and_hurts_the_other_is_a_conflict(validated) -> None:
    """A force constant 10 % low: a current gain would explain the force balance as well, but
    with the same parameter it makes the voltage balance worse (R·i and L·di/dt scale with
    it, the back-EMF does not): reported as a conflict, not chosen; kf_scale is."""
    res = validated("kf_scale")
    assert _found(res) == {"kf_scale"}
    why = res.selection.flags["current_gain"]
    assert why.startswith("conflict: ") and "force" in why and "voltage residual" in why
    assert "conflict" in to_text(summary(res))
