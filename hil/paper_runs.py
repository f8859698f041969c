"""The paper's figures as one-cycle emulator runs: the conditions each figure was measured at,
and a runner that gives the emulator's figures for a plant, gains and gas load at each.

The paper's tables are measured data (hil/paper.yaml): the operating point of each valve, the
energy per cycle against stroke and against pressure difference, the forward and backward
stroke energies of its Fig. 20. Each figure was measured at one condition (valve, stroke,
pressure difference); the runner runs each distinct condition once through the sweep kernel
(`lvvactl.hil.sweep_kernel`: one cycle from rest on the seat, the figures of
`lvvactl.hil.cycles`), so a whole set of about twenty figures costs about ten runs of a few
milliseconds each. The bench (`lvvactl run`) takes the mean of cycles 2..3 of the scenario's
run instead; a test holds the two within a few per cent of each other.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lvvactl.controller import cascade
from lvvactl.controller.gains import ControllerGains, load_gains
from lvvactl.hil import sweep_kernel
from lvvactl.hil.bench import paper_figures
from lvvactl.hil.cycles import as_figures
from lvvactl.hil.scenario import Scenario, Valve
from lvvactl.hil.setup import reconcile, timebase
from lvvactl.plant import model
from lvvactl.plant.gas import GasLoad
from lvvactl.plant.params import PlantParams, check_plant, plant_file
from lvvactl.protocol import frames
from lvvactl.protocol.frames import CURRENT_LSB_A
from lvvactl.schema import Provenance, load_record, read_yaml

# the operating-point figures the cycle runs produce and the controller does not set: the
# trigger sets lift and opening duration, the gains the holding current; the paper's response
# time and position error are approximate ("about 3 ms", "0.02 mm") with no definition given
OPERATING = ("lift_time_s", "peak_velocity_m_per_s", "peak_current_A", "peak_voltage_V",
             "seating_velocity_m_per_s", "energy_cycle_J")
DEFAULT_TOLERANCE_PCT = 10.0


@dataclass(frozen=True)
class Condition:
    """Where a figure was measured: stroke and pressure difference at opening."""

    lift_m: float
    pressure_Pa: float


@dataclass(frozen=True)
class PaperFigure:
    valve: str
    name: str             # a unique label: "energy_cycle_J @ 3.94 mm"
    figure: str           # the cycle figure (lvvactl.hil.cycles.FIELDS)
    condition: Condition
    value: float
    tolerance_pct: float  # the project's target for it (paper.yaml), else 10 %
    upper_bound: bool = False   # the paper gives "< value": only an excess is a miss


def paper_record(sc: Scenario) -> list[PaperFigure]:
    """The paper's figures for the scenario's valves (hil/paper.yaml), each at its condition."""
    doc = paper_figures()
    out: list[PaperFigure] = []
    for valve in sc.valves:
        op = doc["operating_point"].get(valve.name)
        if op is None:
            continue
        lift = float(op["lift_m"]["value"])
        p_op = valve.gas.pressure_difference_Pa
        here = Condition(lift, p_op)
        for fig in OPERATING:
            spec = op[fig]
            out.append(PaperFigure(valve.name, fig, fig, here, float(spec["value"]),
                                   float(spec.get("tolerance_pct", DEFAULT_TOLERANCE_PCT))))
        sweep_tol = float(doc["stroke_sweep"]["tolerance_pct"])
        for stroke, e in doc["stroke_sweep"].get(valve.name, {}).items():
            if abs(float(stroke) - lift) < 1e-9:
                continue  # the operating point's energy, already in
            out.append(PaperFigure(valve.name, f"energy_cycle_J @ {float(stroke) * 1e3:.2f} mm",
                                   "energy_cycle_J", Condition(float(stroke), p_op), float(e),
                                   sweep_tol))
        for p, e in doc["pressure"].get(valve.name, {}).items():
            if abs(float(p) - p_op) < 1e-6:
                continue
            out.append(PaperFigure(valve.name, f"energy_cycle_J @ {float(p) / 1e5:.2f} bar",
                                   "energy_cycle_J", Condition(lift, float(p)), float(e),
                                   DEFAULT_TOLERANCE_PCT))
        for fig, e in doc.get("stroke_energy_bounds", {}).get(valve.name, {}).items():
            out.append(PaperFigure(valve.name, f"{fig} (< {e:g})", fig, here, float(e),
                                   0.0, upper_bound=True))
    return out


@dataclass(frozen=True)
class Variant:
    """What a candidate effect may change: the plant file's raw mapping (with its
    {value:, source:} entries, as `lvvactl validate` writes it), the gas load's fields
    (a scenario's) and the controller's gains."""

    plant_doc: dict
    gas: dict
    gains: dict


def base_variant(valve: Valve) -> Variant:
    doc = read_yaml(plant_file(valve.plant))
    if valve.plant_overrides:
        from lvvactl.plant.params import merge_overrides

        doc = merge_overrides(doc, valve.plant_overrides)
    return Variant(doc, {}, {})


def copy_variant(v: Variant) -> Variant:
    return Variant(copy.deepcopy(v.plant_doc), dict(v.gas), dict(v.gains))


def plant_of(v: Variant, where: str) -> PlantParams:
    """The variant's plant, checked as `load_plant` checks a file."""
    params = load_record(PlantParams, v.plant_doc, where, Provenance())
    check_plant(params, where)
    return params


def inputs_fingerprint(sc: Scenario) -> str:
    """A hash of what a fit of this scenario depends on: the scenario, plant and gains files
    and hil/paper.yaml, so a cached fit result can tell it is stale."""
    import hashlib

    from lvvactl.controller.gains import gains_file
    from lvvactl.hil.bench import PAPER_FILE

    h = hashlib.sha256()
    files = [Path(sc.path), PAPER_FILE]
    for v in sc.valves:
        files += [plant_file(v.plant), gains_file(v.gains)]
    for f in files:
        h.update(Path(f).read_bytes())
    return h.hexdigest()[:16]


class Runner:
    """The emulator's figures at each condition of a valve's paper figures."""

    def __init__(self, sc: Scenario, valve: str) -> None:
        self.valve = sc.valve(valve)
        opens = [ev for ev in sc.events_for(valve) if ev.action == "open"]
        self.event = opens[0]
        self.period_s = sc.sequence.period_s
        self.where = f"{sc.path}: valves.{valve}"
        self.runs = 0

    def figures(self, variant: Variant, conditions: list[Condition]
                ) -> dict[Condition, dict[str, float]]:
        """One cycle per condition: {condition: figures}. A variant the plant or the
        gains refuse raises ConfigError (one line)."""
        plant = plant_of(variant, self.where)
        gains: ControllerGains = load_gains(self.valve.gains, variant.gains or None)
        gains, _ = reconcile(plant, gains, self.where)
        tb = timebase(plant, gains, self.where)
        cc = cascade.ctrl_consts(gains, plant.encoder.resolution_m)
        ev = self.event
        out: dict[Condition, dict[str, float]] = {}
        for cond in conditions:
            gas = GasLoad(**{**_gas_fields(self.valve.gas), **variant.gas,
                             "pressure_difference_Pa": cond.pressure_Pa})
            pc = model.plant_consts(plant, gas, tb.step_s)
            row = np.empty(len(sweep_kernel.FIELDS))
            sweep_kernel.run_one(pc, cc, tb.ticks(self.period_s), tb.periods_per_tick,
                                 tb.tick_of(ev.time_s % self.period_s),
                                 *frames.trigger_as_carried(cond.lift_m, ev.rise_time_s,
                                                            ev.hold_s), CURRENT_LSB_A, row)
            self.runs += 1
            out[cond] = as_figures(row)
        return out


def _gas_fields(gas: GasLoad) -> dict:
    return {"profile": gas.profile, "pressure_difference_Pa": gas.pressure_difference_Pa,
            "decay_lift_m": gas.decay_lift_m, "table_lift_m": list(gas.table_lift_m),
            "table_pressure_Pa": list(gas.table_pressure_Pa)}
