"""Many emulator runs of one valve: a base setup, and cases that each change a few values.

A case is a mapping of dotted names to numbers:
  gains.<field>      a ControllerGains field (pos_gain_1_per_s, vel_gain_A_s_per_m, ...)
  drive.<field>      the drive's (current_kp_V_per_A, current_ki_V_per_A_s, resistance_ohm, ...)
  mechanics.<field>, friction.<field>, extra_forces.<field>, encoder.<field>  plant records
  coils.<field>      that field of every coil branch (resistance_ohm, force_constant_N_per_A ...)
  coils[j].<field>   that field of branch j alone (a spread's coil temperature, per branch)
  valve_area_m2      the plant's valve area
  gas.<field>        the gas load (pressure_difference_Pa, decay_lift_m)
  event.<field>      the opening trigger (lift_m, rise_time_s, hold_s)
  bus.exchange_delay_ticks  whole controller ticks between a command's computation and its use
                     (0: the in-process loop and lockstep; a bus adds one or two)
A name ending in '*' scales instead of setting: coils.resistance_ohm* = 1.2 is 20 % more
resistance in every branch (each keeps its own value), gas.pressure_difference_Pa* = 0.9 ...
Every run is one cycle from rest on the seat through `lvvactl.hil.sweep_kernel`, so a case gives the
same figures wherever and in whatever company it runs.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import re
import typing
from dataclasses import dataclass, fields

import numpy as np

from lvvactl.controller import cascade
from lvvactl.controller.gains import ControllerGains, load_gains
from lvvactl.errors import ConfigError
from lvvactl.hil import sweep_kernel
from lvvactl.hil.scenario import Scenario
from lvvactl.hil.setup import reconcile, timebase, valve_plant
from lvvactl.plant import model
from lvvactl.plant.gas import GasLoad
from lvvactl.plant.params import PlantParams, check_plant
from lvvactl.protocol import frames
from lvvactl.protocol.frames import CURRENT_LSB_A
from lvvactl.schema import _check_bounds
from lvvactl.tuning.blas import once_per_process

Case = dict[str, float]
PLANT_RECORDS = ("drive", "mechanics", "friction", "extra_forces", "encoder")
EVENT_FIELDS = ("lift_m", "rise_time_s", "hold_s")
HEADS = ("gains", *PLANT_RECORDS, "coils", "valve_area_m2", "gas", "event", "bus")
BUS_FIELDS = ("exchange_delay_ticks",)
MAX_DELAY_TICKS = 16  # beyond this a "delay" is a lost bus, which the fault path handles


@dataclass(frozen=True)
class Base:
    """One valve's cycle: plant, gains, gas load and the opening trigger."""

    plant: PlantParams
    gains: ControllerGains
    gas: GasLoad
    lift_m: float
    rise_time_s: float
    hold_s: float
    trigger_s: float
    period_s: float
    exchange_delay_ticks: int = 0


@functools.cache
def _numeric_fields(cls: type) -> dict[str, dataclasses.Field]:
    hints = typing.get_type_hints(cls)
    return {f.name: f for f in fields(cls) if f.init and hints[f.name] is float}


def _updated(record: object, changes: dict[str, float], where: str) -> object:
    """The record with these numeric fields set, each checked against its field's bounds;
    a name ending in '*' multiplies the field by the value instead."""
    if not changes:
        return record
    known = _numeric_fields(type(record))
    changes = {(n[:-1] if n.endswith("*") else n): (v * getattr(record, n[:-1]) if n.endswith(
        "*") and n[:-1] in known else v) for n, v in changes.items()}
    for name, value in changes.items():
        if name not in known:
            close = difflib.get_close_matches(name, list(known), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else f"; valid: {', '.join(known)}"
            raise ConfigError(f"{where}.{name}", f"not a number a case can set{hint}")
        _check_bounds(float(value), known[name], where, name)
    # A shallow copy with the fields set: what dataclasses.replace gives for these plain
    # records (no __post_init__), at a tenth of its cost, which shows in a 0.2 ms run.
    out = copy.copy(record)
    for name, value in changes.items():
        object.__setattr__(out, name, float(value))
    return out


def apply_case(base: Base, case: Case) -> Base:
    """The base with the case's values set (each checked against its field's bounds)."""
    groups: dict[str, dict[str, float]] = {}
    branches: dict[int, dict[str, float]] = {}
    for key, value in case.items():
        head, _, tail = key.partition(".")
        branch = _BRANCH.fullmatch(head)
        if branch and tail:
            branches.setdefault(int(branch.group(1)), {})[tail] = float(value)
            continue
        if head not in HEADS or (head == "valve_area_m2") != (not tail):
            close = difflib.get_close_matches(head, HEADS, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"case {key}", f"unknown name (start with one of "
                              f"{', '.join(HEADS)}){hint}")
        groups.setdefault(head, {})[tail or head] = float(value)
    plant = base.plant
    for head in PLANT_RECORDS:
        if head in groups:
            plant = dataclasses.replace(plant, **{head: _updated(
                getattr(plant, head), groups[head], f"case {head}")})
    if "coils" in groups:
        plant = dataclasses.replace(plant, coils=[_updated(c, groups["coils"], "case coils")
                                                  for c in plant.coils])
    if branches:
        coils = list(plant.coils)
        for j, changes in sorted(branches.items()):
            if j >= len(coils):
                raise ConfigError(f"case coils[{j}]", f"the plant has {len(coils)} coil "
                                  f"branch(es): coils[0]..coils[{len(coils) - 1}]")
            coils[j] = _updated(coils[j], changes, f"case coils[{j}]")
        plant = dataclasses.replace(plant, coils=coils)
    if "valve_area_m2" in groups:
        plant = _updated(plant, groups["valve_area_m2"], "case")
    event = groups.get("event", {})
    for name, value in event.items():
        if name not in EVENT_FIELDS or (value <= 0.0 and name != "hold_s") or value < 0.0:
            raise ConfigError(f"case event.{name}", f"must be one of {', '.join(EVENT_FIELDS)} "
                              f"with a value > 0 (hold_s >= 0), got {value:g}")
    for name, value in groups.get("bus", {}).items():
        if name not in BUS_FIELDS or value != int(value) or not 0 <= value <= MAX_DELAY_TICKS:
            raise ConfigError(f"case bus.{name}", f"must be {', '.join(BUS_FIELDS)}, a whole "
                              f"number of ticks 0..{MAX_DELAY_TICKS}, got {value:g}")
    out = copy.copy(base)  # as dataclasses.replace, cheaper (see _updated)
    for name, value in (("plant", plant), ("gains", _updated(base.gains, groups.get(
            "gains", {}), "case gains")), ("gas", _updated(base.gas, groups.get("gas", {}),
                                                           "case gas")), *event.items()):
        object.__setattr__(out, name, value)
    for name, value in groups.get("bus", {}).items():
        object.__setattr__(out, name, int(value))
    return out


_BRANCH = re.compile(r"coils\[(\d+)\]")
RUN_HEADS = ("gains.", "event.", "bus.")  # what a case changes besides the plant


def _plant_key(case: Case) -> tuple:
    return tuple(sorted((k, v) for k, v in case.items() if not k.startswith(RUN_HEADS)))


def _run_part(case: Case) -> Case:
    return {k: v for k, v in case.items() if k.startswith(RUN_HEADS)}


def _clock_key(p: PlantParams) -> tuple:
    """The plant values the valve setup's checks and clocks read (`_timing`): cases whose
    plants agree on them share their controller constants."""
    return (p.mechanics.stop_position_m, p.drive.current_limit_A, p.drive.current_loop_hz,
            p.current_period_s, p.numerics.step_s, p.encoder.resolution_m)


def _timing(b: Base, where: str) -> tuple[ControllerGains, int, int, int]:
    """(the gains as the valve setup reconciles them, periods per tick, ticks per cycle,
    trigger tick): the checks and clocks of `lvvactl.hil.setup`, for one case."""
    gains, _ = reconcile(b.plant, b.gains, where)
    tb = timebase(b.plant, gains, where)
    if b.lift_m > gains.position_limit_m:
        raise ConfigError(f"{where}: event.lift_m", f"lift {b.lift_m:g} m beyond the position "
                          f"limit {gains.position_limit_m:g} m")
    return gains, tb.periods_per_tick, tb.ticks(b.period_s), tb.tick_of(b.trigger_s)


def _prepared(base: Base, case: Case, memo: dict, where: str, build: bool = True
              ) -> tuple[Base, model.PlantConsts | None, tuple]:
    """(the case's run part applied to the base: gains, trigger, bus; its plant's compiled
    constants; (controller constants, periods per tick, ticks, trigger tick)), each built
    once per distinct value and kept in `memo`: the plant part per set of plant values, the
    run part per set of those, the controller's constants per run part and the plant values
    its clocks read. The returned base's plant is the base's: use the constants for it."""
    plants, runs, ctrls = (memo.setdefault(k, {}) for k in ("plants", "runs", "ctrls"))
    items = sorted(case.items())  # one pass splits the case in its plant and run parts
    pkey = tuple(kv for kv in items if not kv[0].startswith(RUN_HEADS))
    rkey = tuple(kv for kv in items if kv[0].startswith(RUN_HEADS))
    entry = plants.get(pkey)
    if entry is None:
        pb = apply_case(base, dict(pkey))
        check_plant(pb.plant, where)
        entry = plants[pkey] = [pb, None, _clock_key(pb.plant), len(plants)]
    if build and entry[1] is None:
        entry[1] = model.plant_consts(entry[0].plant, entry[0].gas)
    rb = runs.get(rkey)
    if rb is None:
        rb = runs[rkey] = apply_case(base, dict(rkey))  # checks the run part's names, bounds
    ckey = (rkey, entry[2])
    if ckey not in ctrls:
        b = copy.copy(rb)  # the run part's values on this case's plant and gas
        object.__setattr__(b, "plant", entry[0].plant)
        object.__setattr__(b, "gas", entry[0].gas)
        gains, ppt, n_ticks, trig = _timing(b, where)
        ctrls[ckey] = (cascade.ctrl_consts(gains, b.plant.encoder.resolution_m), ppt, n_ticks,
                       trig)
    memo["plant_index"] = entry[3]  # which distinct plant the case has
    return rb, entry[1], ctrls[ckey]


def check_cases(base: Base, cases: list[Case]) -> list[int]:
    """Every case's names, bounds and timing, here, before any run is sent anywhere (an
    error raised in a worker process would come back as a traceback, not one line).
    Returns each case's plant: the index of its distinct set of plant values."""
    memo: dict = {}
    out = []
    for k, case in enumerate(cases):
        _prepared(base, case, memo, f"case {k}", build=False)
        out.append(memo["plant_index"])
    return out


def run_chunk(base: Base, cases: list[Case], memo: dict | None = None) -> np.ndarray:
    """Figures (rows in `sweep_kernel.FIELDS` order) of each case; the executors' task.

    What a case needs is built once per distinct value and reused across the chunk
    (`_prepared`: a grid of gains over a spread of plants builds each plant's constants
    once). `memo` (a dict the caller keeps for one base) carries them to the next call."""
    once_per_process()  # OpenBLAS's threads would spin against the kernel (tuning.blas)
    out = np.empty((len(cases), len(sweep_kernel.FIELDS)))
    memo = {} if memo is None else memo
    for k, case in enumerate(cases):
        b, pc, (cc, ppt, n_ticks, trig) = _prepared(base, case, memo, f"case {k}")
        # the trigger as its frame carries it: the numbers a run's firmware plans from
        lift, rise, hold = frames.trigger_as_carried(b.lift_m, b.rise_time_s, b.hold_s)
        sweep_kernel.run_one(pc, cc, n_ticks, ppt, trig, lift, rise, hold,
                             CURRENT_LSB_A, out[k], b.exchange_delay_ticks)
    return out


def run_case(base: Base, case: Case | None = None) -> dict[str, float]:
    """One case on its own: what every sweep's row must equal."""
    row = run_chunk(base, [case or {}])[0]
    return {name: float(row[k]) for k, name in enumerate(sweep_kernel.FIELDS)}


def base_from_scenario(sc: Scenario, valve: str, plant: PlantParams | None = None,
                       gains: ControllerGains | None = None) -> Base:
    """The valve's first opening of the scenario as a one-cycle base."""
    try:
        v = sc.valve(valve)
    except KeyError:
        names = ", ".join(x.name for x in sc.valves)
        raise ConfigError(f"{sc.path}: valves", f"no valve '{valve}' (have: {names})") from None
    opens = [ev for ev in sc.events_for(valve) if ev.action == "open"]
    if not opens:
        raise ConfigError(f"{sc.path}: sequence.events", f"valve '{valve}' never opens")
    ev = opens[0]
    period = sc.sequence.period_s
    return Base(plant=plant or valve_plant(v), gains=gains or load_gains(v.gains),
                gas=v.gas, lift_m=ev.lift_m, rise_time_s=ev.rise_time_s, hold_s=ev.hold_s,
                trigger_s=ev.time_s % period, period_s=period)
