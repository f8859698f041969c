"""Test records made by the emulator with one effect switched on that the model lacks.

The exhaust valve runs in closed loop (the project's own controller, as `lvvactl run` does)
through openings of varied lift and speed. Every effect is the emulator's own, switched on
through parameter overrides: friction and force terms, the coil's L(x) and heating, the
sensors' gains, offsets and record skews (plant/sensors.py); the record is the trace's measured
channels (`*_meas`), as a rig logs them: encoder counts, current to 1 mA with sensor noise,
voltage and pressure with noise. Two effects lie outside what the validator knows (`outside`),
on purpose: a tone picked up by the current channel's wiring, and the encoder's read head
shaken on its bracket (a position error periodic in time); it must call them unexplained, with
where, not misname them.

Effects real actuators have that the validator's library had no candidate for when they were
added (issue 19), each the emulator's own (plant/coil_fx.py, plant/effects.py,
plant/sensors.py). `expect` names the validator's candidate for each (the library has them
all now, so none is `outside`):

| record                | expect (the candidate's name) | plant keys (the exhaust coil's)
|-----------------------|-------------------------------|-------------------------------------
| kf_saturation         | kf_saturation                 | coils[].saturation_current_A 9 A
|                       |                               | (g(5 A) = 0.87 at the records' peak)
| eddy_current          | eddy_current                  | coils[].eddy_resistance_ohm 60,
|                       | (partial: viscous)            | eddy_time_constant_s 2e-4,
|                       |                               | eddy_coupling 0.6: a former moving
|                       |                               | in the gap (eddy_force_share 1)
| shorted_turn          | eddy_current                  | the same, stationary (share 0): in
|                       |                               | the circuit only
| tight_spot            | tight_spot                    | extra_forces.tight_spot_N 3 over
|                       |                               | 2.5-4.0 mm, edges 0.3 mm
| encoder_interpolation | encoder_interpolation         | sensors.position.interpolation_*:
|                       |                               | 4 µm, pitch 0.5 mm, phase 0.7 rad
| resistance_trend      | resistance_drift              | heating with τ = 20 s: R rises
|                       |                               | ~linearly, ~4 % over 2 s

resistance_trend is the existing thermal model (R(T), plant/coil_vary.py) with a time constant
far beyond the record, so nothing new in the plant: a slow trend is what it makes (the
library's resistance_drift searches τ up to 25 record lengths for it).

`partial` names a candidate that is part of the physics but not all of it (a moving former's
motional current is a viscous damping kf·kb/R2 below 1/(2π·τ2)): not wrong, not the whole.

COMBINED holds records with two things at once, each with its `parts` (each part: the names
any of which names it): two effects (inside and outside the library), and declared-model
errors in two parameters (the record made with a plant whose two parameters differ from the
declared exhaust.yaml):

| record                          | parts
|---------------------------------|----------------------------------------------------------
| mass+resistance                 | mass (0.245 kg, declared 0.224) / resistance (5.9 Ω, 6.3)
| resistance+inductance           | resistance (6.9 Ω) / inductance (1.9 mH, declared 1.6)
| kf_scale+mass                   | kf_scale (kf = kb = 24.5, declared 26.6) / mass (0.245)
| viscous+tight_spot              | viscous (3 N·s/m) / tight_spot
| tight_spot+encoder_interpolation| tight_spot / encoder_interpolation
| kf_saturation+eddy_current      | kf_saturation / eddy_current
| viscous+encoder_mount_vibration | viscous / (outside the library: unexplained)

They are apart from EFFECTS, whose every entry not `outside` is a record of one effect that the
validator must name alone (tests/validation/test_validate_synthetic.py); `make_record` makes
either.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lvvactl.errors import ConfigError
from lvvactl.hil.run import run_setup
from lvvactl.hil.scenario import Event, Valve
from lvvactl.hil.setup import setup_valve
from lvvactl.plant.gas import GasLoad
from lvvactl.plant.params import load_plant, merge_overrides

Post = Callable[[dict[str, np.ndarray], np.random.Generator], None]


@dataclass(frozen=True)
class Effect:
    """How a record with this effect is made, and what the validator should name."""

    overrides: dict = field(default_factory=dict)
    post: Post | None = None
    expect: frozenset[str] = frozenset()       # any of these named counts as found
    pressure: bool = True                      # record p_dif
    outside: bool = False                      # an effect no candidate of the validator has
    # a record of several things: per thing, the names any of which names it (expect: their
    # union); empty for one effect, whose one part is `expect`
    parts: tuple[frozenset[str], ...] = ()
    partial: frozenset[str] = frozenset()      # part of the physics, not all of it: not wrong

    @property
    def all_parts(self) -> tuple[frozenset[str], ...]:
        return self.parts or ((self.expect,) if self.expect else ())


def _hum(d: dict, rng: np.random.Generator) -> None:
    """An interference the current channel's wiring picks up (not the coil): a tone at a
    frequency unrelated to the openings (a phase-locked one would mimic an effect of them)."""
    d["i"] = d["i"] + HUM_A * np.sin(2 * np.pi * HUM_HZ * d["t"] + 0.3)


def _mount_vibration(d: dict, rng: np.random.Generator) -> None:
    """The encoder's read head on a bracket that a pump or engine nearby shakes: the position
    read moves by a few micrometres at the machine's frequency, the valve does not (the
    controller's own feedback is the drive's, not the logger's). No candidate has this form (a
    position error periodic in time, not in position): unexplained, periodic in time."""
    d["x"] = d["x"] + VIBRATION_M * np.sin(2 * np.pi * VIBRATION_HZ * d["t"] + 1.1)


def _coil(**extra) -> dict:
    """The exhaust coil with some of its fields changed (the rest as exhaust.yaml has them)."""
    return {"coils": [{"resistance_ohm": 6.3, "inductance_H": 1.6e-3,
                       "force_constant_N_per_A": 26.6, "back_emf_V_s_per_m": 26.6, **extra}]}


def _sensor(channel: str, **values) -> dict:
    return {"sensors": {channel: values}}


def _both(*parts: dict) -> dict:
    """Overrides of several effects laid together (a later coil list replaces an earlier)."""
    out: dict = {}
    for p in parts:
        out = merge_overrides(out, p)
    return out


HUM_A = 0.05
HUM_HZ = 43.0
VIBRATION_M = 5e-6      # the read head's motion on its bracket
VIBRATION_HZ = 137.0    # unrelated to the openings (their pattern repeats every 0.5 s)
# dR/dP = R·α·R_th: 0.05 Ω per watt of coil loss with copper's α and the 6.3 Ω coil (the
# coil warms ~10 K over the record, its resistance ~4 %)
DRIFT_OHM_PER_W = 0.05
DRIFT_R_TH_K_PER_W = DRIFT_OHM_PER_W / (6.3 * 0.00393)
# a slow trend from the same thermal model: τ = 20 s, far beyond the record, so ΔT rises almost
# linearly, R_th·P·t/τ with the record's ~5 W of coil loss: ~10 K (R +4 %) over 2 s
TREND_R_TH_K_PER_W = 20.0
TREND_TAU_S = 20.0

# Effects beyond the library of issue 19 (the table above)
SATURATION = {"saturation_current_A": 9.0}
FORMER = {"eddy_resistance_ohm": 60.0, "eddy_time_constant_s": 2e-4, "eddy_coupling": 0.6}
TIGHT_SPOT = {"extra_forces": {"tight_spot_N": 3.0, "tight_spot_start_m": 0.0025,
                               "tight_spot_end_m": 0.004, "tight_spot_edge_m": 0.0003}}
INTERPOLATION = _sensor("position", interpolation_error_m=4e-6, interpolation_pitch_m=5e-4,
                        interpolation_phase_rad=0.7)


EFFECTS: dict[str, Effect] = {
    "none": Effect(),
    "viscous": Effect({"extra_forces": {"viscous_N_s_per_m": 3.0}}, expect=frozenset({"viscous"})),
    "coulomb": Effect({"extra_forces": {"coulomb_positive_N": 1.5, "coulomb_negative_N": 1.5}},
                      expect=frozenset({"coulomb"})),
    "coulomb_direction": Effect({"extra_forces": {"coulomb_positive_N": 2.5,
                                                  "coulomb_negative_N": 0.5}},
                                expect=frozenset({"coulomb_direction", "constant"})),
    "viscous_direction": Effect({"extra_forces": {"viscous_N_s_per_m": 2.5,
                                                  "viscous_asymmetry_N_s_per_m": 2.0}},
                                expect=frozenset({"viscous_direction"})),
    "stribeck": Effect({"extra_forces": {"stribeck_N": 2.0, "stribeck_velocity_m_per_s": 0.03}},
                       expect=frozenset({"stribeck"})),
    "constant": Effect({"extra_forces": {"constant_N": -3.0}}, expect=frozenset({"constant"})),
    "spring": Effect({"extra_forces": {"spring_N_per_m": 600.0}}, expect=frozenset({"spring"})),
    "mass": Effect({"mechanics": {"moving_mass_kg": 0.27}}, expect=frozenset({"mass"})),
    "kf_scale": Effect(_coil(force_constant_N_per_A=24.0, back_emf_V_s_per_m=24.0),
                       expect=frozenset({"kf_scale"})),
    "kf_profile": Effect({"force_constant_profile": {
        "position_m": [0.0, 0.0015, 0.003, 0.0045, 0.0065],
        "scale": [0.82, 0.95, 1.0, 0.95, 0.8]}}, expect=frozenset({"kf_profile"})),
    "resistance": Effect(_coil(resistance_ohm=7.2), expect=frozenset({"resistance"})),
    "inductance": Effect(_coil(inductance_H=2.2e-3), expect=frozenset({"inductance"})),
    "back_emf": Effect(_coil(back_emf_V_s_per_m=23.0), expect=frozenset({"back_emf"})),
    "reluctance": Effect(_coil(inductance_slope_H_per_m=0.08), expect=frozenset({"reluctance"})),
    "gas_scale": Effect({"valve_area_m2": 6.5e-4}, expect=frozenset({"gas_scale"})),
    # the seal lip pressed by the gas acts only in motion and against it: at opening it looks
    # like a larger area, which is why either name counts
    "seal": Effect({"friction": {"seal_coefficient": 0.3, "seal_contact_length_m": 0.01}},
                   expect=frozenset({"seal", "gas_scale"})),
    "gas_decay": Effect(pressure=False, expect=frozenset({"gas_decay"})),
    # copper warming with its own losses (τ = 0.5 s, so a 2 s record sees it): 0.05 Ω per W
    "resistance_drift": Effect(_coil(thermal_resistance_K_per_W=DRIFT_R_TH_K_PER_W,
                                     thermal_time_constant_s=0.5),
                               expect=frozenset({"resistance_drift"})),
    "current_offset": Effect(_sensor("current", offset_A=0.03),
                             expect=frozenset({"current_offset"})),
    "current_gain": Effect(_sensor("current", gain=1.08), expect=frozenset({"current_gain"})),
    "encoder_scale": Effect(_sensor("position", gain=1.06), expect=frozenset({"encoder_scale"})),
    "current_skew": Effect(_sensor("current", delay_s=2e-4), expect=frozenset({"current_skew"})),
    "position_skew": Effect(_sensor("position", delay_s=2e-4),
                            expect=frozenset({"position_skew"})),
    # two samples at the drive's 15 kHz: a logger's channel a whole sample or two late (a
    # fractional shift of the stepping voltage would be smoothed by the interpolation itself)
    "voltage_skew": Effect(_sensor("voltage", delay_s=2.0 / 15000.0),
                           expect=frozenset({"voltage_skew"})),
    "pressure_skew": Effect(_sensor("pressure", delay_s=5e-4),
                            expect=frozenset({"pressure_skew"})),
    "voltage_offset": Effect(_sensor("voltage", offset_V=0.3),
                             expect=frozenset({"voltage_offset"})),
    "voltage_gain": Effect(_sensor("voltage", gain=0.95), expect=frozenset({"voltage_gain"})),
    "current_hum": Effect(post=_hum, outside=True),
    # issue 19: effects real actuators need (module docstring); `expect` is the name of the
    # validator's candidate for each
    "kf_saturation": Effect(_coil(**SATURATION), expect=frozenset({"kf_saturation"})),
    "eddy_current": Effect(_coil(**FORMER), expect=frozenset({"eddy_current"}),
                           partial=frozenset({"viscous"})),
    "shorted_turn": Effect(_coil(**FORMER, eddy_force_share=0.0),
                           expect=frozenset({"eddy_current"})),
    "tight_spot": Effect(TIGHT_SPOT, expect=frozenset({"tight_spot"})),
    "encoder_interpolation": Effect(INTERPOLATION, expect=frozenset({"encoder_interpolation"})),
    "resistance_trend": Effect(_coil(thermal_resistance_K_per_W=TREND_R_TH_K_PER_W,
                                     thermal_time_constant_s=TREND_TAU_S),
                               expect=frozenset({"resistance_drift"})),
    # kept outside the library on purpose (no candidate has their form): the right answer is
    # "unexplained", with where
    "encoder_mount_vibration": Effect(post=_mount_vibration, outside=True),
}


def _combined(overrides: dict, *parts: frozenset[str], outside: bool = False,
              partial: frozenset[str] = frozenset()) -> Effect:
    return Effect(overrides, expect=frozenset().union(*parts), parts=parts, outside=outside,
                  partial=partial)


MASS = {"mechanics": {"moving_mass_kg": 0.245}}     # the declared model's 0.224 kg is low
# Two things in one record (module docstring): declared-model errors in two parameters, and
# two effects at once. A coil list replaces the file's whole, so two coil changes are one.
COMBINED: dict[str, Effect] = {
    "mass+resistance": _combined(_both(MASS, _coil(resistance_ohm=5.9)),
                                 frozenset({"mass"}), frozenset({"resistance"})),
    "resistance+inductance": _combined(_coil(resistance_ohm=6.9, inductance_H=1.9e-3),
                                       frozenset({"resistance"}), frozenset({"inductance"})),
    "kf_scale+mass": _combined(
        _both(MASS, _coil(force_constant_N_per_A=24.5, back_emf_V_s_per_m=24.5)),
        frozenset({"kf_scale"}), frozenset({"mass"})),
    "viscous+tight_spot": _combined(
        _both({"extra_forces": {"viscous_N_s_per_m": 3.0}}, TIGHT_SPOT),
        frozenset({"viscous"}), frozenset({"tight_spot"})),
    "tight_spot+encoder_interpolation": _combined(
        _both(TIGHT_SPOT, INTERPOLATION), frozenset({"tight_spot"}),
        frozenset({"encoder_interpolation"})),
    "kf_saturation+eddy_current": _combined(
        _coil(**SATURATION, **FORMER), frozenset({"kf_saturation"}),
        frozenset({"eddy_current"}), partial=frozenset({"viscous"})),
    # one effect inside the library and one outside it: the first written (if it survives the
    # vetoes beside the unexplained rest), the second unexplained
    "viscous+encoder_mount_vibration": Effect(
        {"extra_forces": {"viscous_N_s_per_m": 3.0}}, post=_mount_vibration,
        expect=frozenset({"viscous"}), parts=(frozenset({"viscous"}),), outside=True),
}


def find_effect(name: str) -> Effect:
    """An entry of EFFECTS or of COMBINED (one line naming the known ones if neither)."""
    if name in EFFECTS:
        return EFFECTS[name]
    if name in COMBINED:
        return COMBINED[name]
    raise ConfigError(f"synthetic record '{name}'", "unknown effect; known: "
                      + ", ".join([*EFFECTS, *COMBINED]))

# Openings of varied lift [m], rise time [s] and hold [s], one every 100 ms (10 Hz LEG). Made
# with the controller's compiled loop as the paper's bench would run it, without the
# firmware's shortest-proven-rise refusal (issue 21): 3.5 mm in 8 ms and 2.5 mm in 6 ms land
# the exhaust at 0.24 and 0.48 m/s, a firmware run refuses them, and a replay of these
# records goes through `hil.run.run_setup` as they were made.
PATTERN = ((0.00624, 0.0145, 0.0255), (0.0035, 0.008, 0.02), (0.005, 0.02, 0.03),
           (0.0025, 0.006, 0.015), (0.006, 0.011, 0.02))
NOISE = {"i": 0.002, "u": 0.02, "p_dif": 100.0}
CURRENT_LSB_A = 1e-3


GAS_PA = {"exhaust": 29000.0, "intake": 177000.0}   # the paper's pressure at opening


def events(seconds: float, period: float = 0.1, valve: str = "exhaust") -> list[Event]:
    n = int(seconds / period)
    return [Event(time_s=0.01 + k * period, valve=valve, action="open",
                  lift_m=PATTERN[k % len(PATTERN)][0], rise_time_s=PATTERN[k % len(PATTERN)][1],
                  hold_s=PATTERN[k % len(PATTERN)][2]) for k in range(n)]


def make_record(effect: str, seconds: float = 2.0, seed: int = 0, plant: str = "exhaust",
                rate_hz: float | None = None) -> dict[str, np.ndarray]:
    """Columns t, x, i, u, x_ref (and p_dif unless the effect hides it), sampled at the drive's
    current-loop rate or resampled to `rate_hz` (the encoder then re-quantised)."""
    spec = find_effect(effect)
    params = load_plant(plant, spec.overrides or None)
    gas = GasLoad(profile="decay_with_lift", pressure_difference_Pa=GAS_PA.get(plant, 29000.0),
                  decay_lift_m=5e-4)
    valve = Valve(name=plant, node=2, plant=plant, gains=plant, gas=gas)
    setup = setup_valve(valve, f"synthetic record '{effect}'", plant=params)
    tr = run_setup(setup, events(seconds, valve=plant), seconds)
    rng = np.random.default_rng(seed)
    d = {"t": tr["t"].copy(), "x": tr["x_meas"].copy(), "i": tr["i_meas"].copy(),
         "u": tr["u_meas"].copy(), "x_ref": tr["x_ref"].copy(),
         "p_dif": tr["p_dif_meas"].copy()}
    if rate_hz is not None:
        t_new = np.arange(0.0, d["t"][-1], 1.0 / rate_hz)
        d = {k: np.interp(t_new, d["t"], v) for k, v in d.items() if k != "t"} | {"t": t_new}
        d = {k: d[k] for k in ("t", "x", "i", "u", "x_ref", "p_dif")}
    if spec.post is not None:
        spec.post(d, rng)
    res = params.encoder.resolution_m
    d["x"] = np.floor(d["x"] / res + 1e-9) * res     # counts (again, if resampled)
    d["i"] = np.round((d["i"] + rng.normal(0, NOISE["i"], d["i"].size)) / CURRENT_LSB_A) \
        * CURRENT_LSB_A
    d["u"] = d["u"] + rng.normal(0, NOISE["u"], d["u"].size)
    d["p_dif"] = d["p_dif"] + rng.normal(0, NOISE["p_dif"], d["p_dif"].size)
    if not spec.pressure:
        del d["p_dif"]
    return d


def write_csv(path: str | Path, d: dict[str, np.ndarray]) -> Path:
    """The record as CSV with the validator's default column names."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    names = list(d)
    np.savetxt(p, np.column_stack([d[n] for n in names]), delimiter=",",
               header=",".join(names), comments="", fmt="%.10g")
    return p


def scenario_file(path: str | Path, plant_ref: str | Path, seconds: float,
                  plant: str = "exhaust") -> Path:
    """A scenario for `lvvactl run` that replays the record's openings with `plant_ref`."""
    period = 0.1 * len(PATTERN)
    rows = "\n".join(
        f"    - {{time_s: {0.01 + 0.1 * k:.3f}, valve: {plant}, action: open, lift_m: {lift}, "
        f"rise_time_s: {rise}, hold_s: {hold}}}" for k, (lift, rise, hold) in enumerate(PATTERN))
    text = f"""# made by lvvactl.hil.synth: the openings of the synthetic records
name: synthetic-record
description: openings of varied lift and speed, as in the validator's test records
duration_s: {seconds}
valves:
  - name: {plant}
    node: 2
    plant: {plant_ref}
    gains: {plant}
    gas: {{profile: decay_with_lift, pressure_difference_Pa: {GAS_PA.get(plant, 29000.0)},
           decay_lift_m: 0.0005}}
sequence:
  period_s: {period:.3f}
  cycles: {max(1, round(seconds / period))}
  events:
{rows}
"""
    p = Path(path)
    p.write_text(text)
    return p
