"""One set of gains shown on the emulator, over the spread and by the linear model.

A `Proof` is what the report and the figures read: the ordinary harness's run
(`lvvactl.hil.run.run_setup`, a full trace), the linear prediction beside it, every loop
break's margins at the nominal and the crack-open point with the exchange delay of the
design, the delay's cost (the actuator and velocity breaks at 0, 1 and 2 ticks), the
position's compliance to the gas force, small steps at lift, encoder noise, and the verdict
over the spread.

The emulated proof runs in process (commands act in the tick they were computed for, delay
0), so the prediction it is compared with is built with delay 0 as well; the margins are the
design's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lvvactl.controller import cascade
from lvvactl.controller.gains import ControllerGains
from lvvactl.hil import cycles, gains_judge
from lvvactl.hil.run import run_setup
from lvvactl.hil.scenario import Event, Valve
from lvvactl.hil.setup import setup_valve
from lvvactl.hil.trace import Trace
from lvvactl.plant.params import PlantParams
from lvvactl.tuning.batch import Base, apply_case
from lvvactl.tuning.breaks import BREAKS, compliance, loop_margins, loop_responses
from lvvactl.tuning.linear import OperatingPoint, operating_point, stroke_point
from lvvactl.tuning.loops import build_loops, plant_part
from lvvactl.tuning.margins import Margins
from lvvactl.tuning.predict import predict_cycle, quantisation_noise
from lvvactl.tuning.robust import SpreadCheck, Verdict
from lvvactl.tuning.search import gains_case
from lvvactl.tuning.steptest import step_test

SMALL_STEP_M = 5e-4  # linear theory should hold: no limit near, gas decayed
TINY_STEP_M = 2e-5  # 20 counts: friction and quantisation show
SENSITIVITY_TICKS = (0, 1, 2)


@dataclass
class Proof:
    """One set of gains, shown on the emulator and by the linear model."""

    label: str
    plant: PlantParams
    gains: ControllerGains
    rise_time_s: float
    hold_s: float
    trace: Trace
    emulated: dict[str, float]
    linear: dict[str, float]
    linear_signals: dict
    margins: dict[str, dict[str, Margins]]  # operating point -> break -> margins
    delay_ticks: int  # the exchange delay inside `margins`
    delay_cost: dict[int, dict[str, Margins]]  # ticks -> {"actuator", "velocity"} at "hold"
    compliance: dict[str, float]  # position's answer to a force, every loop closed
    steps: dict[str, dict]  # "small"/"tiny" -> step_test result
    noise: dict[str, float]  # encoder quantisation through the loops at the lift
    verdict: Verdict | None  # over the spread
    worst: dict[str, dict] = field(default_factory=dict)  # break -> its worst draw (below)
    # why the firmware would not take these gains and this opening (hil.gains_judge: its
    # model's standard opening, and the shortest rise the gains are proven at); None: it does
    firmware: str | None = None


def _emulate(base: Base, plant: PlantParams, g: ControllerGains, rise: float, hold: float
             ) -> tuple[Trace, dict[str, float]]:
    dt = g.control_period_s
    n_ticks, trig = round(base.period_s / dt), round(base.trigger_s / dt)
    ev = Event(time_s=trig * dt, valve=plant.name, lift_m=base.lift_m, rise_time_s=rise,
               hold_s=hold)
    setup = setup_valve(Valve(name=plant.name, node=1, gas=base.gas), "tune", plant=plant,
                        gains=g)
    tr = run_setup(setup, [ev], (n_ticks + 1) * dt)
    tr = Trace(tr.data[: n_ticks * setup.periods_per_tick + 1], tr.meta)
    return tr, cycles.figures_of_run(tr, trig, dt, base.lift_m, rise, hold,
                                     setup.gains.seat_band_m)


def prove(label: str, base: Base, plant: PlantParams, g: ControllerGains, rise: float,
          hold: float, points: dict[str, OperatingPoint], delay: int,
          check: SpreadCheck | None) -> Proof:
    """Everything the report shows of gains g on this plant (see the module docstring);
    `check`: the spread to judge them over (None: not judged)."""
    tr, emulated = _emulate(base, plant, g, rise, hold)
    dt = g.control_period_s
    n_ticks, trig = round(base.period_s / dt), round(base.trigger_s / dt)
    stroke = build_loops(plant, g, stroke_point(plant, base.lift_m))
    linear, sim = predict_cycle(plant, g, base.gas, stroke, n_ticks, trig, base.lift_m, rise,
                                hold)
    parts = {name: plant_part(plant, op, g.control_rate_hz) for name, op in points.items()}
    margins = {name: loop_margins(build_loops(plant, g, op, delay, parts[name]), plant,
                                  compare=name == "hold")
               for name, op in points.items()}
    cost = {}
    for d in SENSITIVITY_TICKS:
        lp = build_loops(plant, g, points["hold"], d, parts["hold"])
        ms = loop_margins(lp, None)
        cost[d] = {"actuator": ms["actuator"], "velocity": ms["velocity"]}
    hold_d = build_loops(plant, g, points["hold"], delay, parts["hold"])
    hold_0 = build_loops(plant, g, points["hold"], 0, parts["hold"])  # as the emulator runs
    steps = {}
    for key, delta in (("small", SMALL_STEP_M), ("tiny", TINY_STEP_M)):
        if base.lift_m + delta <= g.position_limit_m:
            steps[key] = step_test(plant, g, base.gas, hold_0, base.lift_m, rise, delta)
    verdict = (check.judge(gains_case(g, rise, hold), stop_early=False, validate=True,
                           tally=False)
               if check is not None else None)
    worst = worst_draws(check, verdict, g) if verdict is not None else {}
    return Proof(label, plant, g, rise, hold, tr, emulated, linear, sim, margins, delay, cost,
                 compliance(hold_d), steps, quantisation_noise(hold_0,
                                                               plant.encoder.resolution_m),
                 verdict, worst, firmware_refusal(base, plant, g, rise))


def firmware_refusal(base: Base, plant: PlantParams, g: ControllerGains, rise: float
                     ) -> str | None:
    """Why the firmware would refuse gains g with this opening's rise, or None: its judge's
    standard opening on the plant (a master's SDO write and every run are judged so), then
    the shortest rise the gains are proven at (a faster LEG trigger is refused). Before, tune
    wrote exhaust gains (700 Hz current loop) whose standard opening landed at 0.079 m/s:
    every run with them was refused at load."""
    setup = setup_valve(Valve(name=plant.name, node=1, gas=base.gas), "tune", plant=plant,
                        gains=g)
    why, rise_min = gains_judge.proven(setup)
    if why:
        return why
    if rise < rise_min - cascade.RISE_SLACK_S:
        return (f"its opening's {rise * 1e3:.3g} ms rise is faster than the {rise_min * 1e3:g} "
                "ms its gains are proven at (hil.gains_judge.shortest_rise)")
    return None


def worst_draws(check: SpreadCheck, v: Verdict, g: ControllerGains) -> dict[str, dict]:
    """Per break, the draw (of the search's and the fresh draw) with the least phase margin
    there, or an unstable one: its drawn values and its margins and loop response computed
    again on the python-control systems of that draw's plant (`breaks.loop_margins`), not
    the spread's batched reading, so what the report prints of it is exact."""
    out: dict[str, dict] = {}
    sets = [("search", check, v)] + ([("fresh", check.validation, v.validation)]
                                     if v.validation is not None else [])
    for name in BREAKS:
        best = None
        for label, chk, w in sets:
            m = w.margins.get(name)
            if chk is None or m is None or not m["stable"].size:
                continue
            pm = np.where(m["stable"], m["phase_margin_deg"], -np.inf)
            k = int(np.argmin(pm))
            if best is None or pm[k] < best[0]:
                best = (float(pm[k]), label, chk, int(w.judged[k]))
        if best is None:
            continue
        _, label, chk, idx = best
        case = chk.cases[idx]
        b = apply_case(chk.base, {k: x for k, x in case.items() if not k.startswith("bus.")})
        delay = int(chk.drawn[idx]["delay_ticks"])
        op = operating_point(b.plant, b.gas, b.lift_m, "hold")
        loops = build_loops(b.plant, g, op, delay)
        exact = loop_margins(loops, b.plant, probe=False)[name]
        w_, L = loop_responses(loops, b.plant)[name]
        out[name] = {"draw": idx, "of": label, "drawn": chk.drawn[idx], "margins": exact,
                     "response": (w_ / (2 * np.pi), L), "delay_ticks": delay}
    return out
