"""One place sets a valve up: its plant and gains loaded, reconciled, and its clocks derived.

Every path that runs a valve (the in-process loop, each bus node in its own process, the sweep
kernel, the tuner, the bench) goes through `reconcile` and `timebase` here, so a file runs the
same everywhere. The rules:
- **current limit**: the controller's peak current is clamped to the least of its gains'
  `current_limit_A`, the drive's `drive.current_limit_A` (the 15 A supply) and what the
  command frame can carry (the DBC's range); its continuous current to that peak. A clamp is
  said once in the setup's notes, with both numbers and where they come from (SimpleFOC's
  habit: limits clamped to the driver's at init), never silently applied on one path only.
- **rates**: the control rate divides the current-loop rate into whole periods; the plant
  step divides the current-loop period (`PlantParams` checks that) and is no larger than it.
- **position limit**: the controller's software limit lies inside the plant's open stop.
- **overrides**: a scenario's `plant_overrides` are merged into the plant file before it is
  checked, so they are applied on every path or refused with the file's own one-line error.

>>> from lvvactl.hil.scenario import load_scenario
>>> s = setup_valve(load_scenario("leg-10hz").valve("intake"), "leg-10hz")
>>> s.timebase.periods_per_tick, round(s.timebase.control_dt_s * 1e6, 1)
(5, 333.3)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from lvvactl.controller import cascade, stability
from lvvactl.controller.cascade import CtrlConsts
from lvvactl.controller.gains import ControllerGains, load_gains
from lvvactl.errors import ConfigError
from lvvactl.hil.scenario import Event, Valve
from lvvactl.plant import model
from lvvactl.plant.model import PlantConsts
from lvvactl.plant.params import PlantParams, load_plant, merge_overrides
from lvvactl.protocol import frames


@dataclass(frozen=True)
class Timebase:
    """A valve's clocks, derived once: the controller's tick, the drive's current-loop period
    and the plant's integration step, each a whole number of the next."""

    control_dt_s: float
    current_dt_s: float
    step_s: float
    periods_per_tick: int
    steps_per_period: int

    def ticks(self, duration_s: float) -> int:
        """Control ticks in `duration_s` (rounded to the nearest)."""
        return round(duration_s / self.control_dt_s)

    def tick_of(self, time_s: float) -> int:
        """The control tick at which an event at `time_s` takes effect."""
        return round(time_s / self.control_dt_s)


def _whole(ratio: float) -> int | None:
    n = round(ratio)
    return n if n >= 1 and abs(ratio - n) <= 1e-6 else None


def timebase(plant: PlantParams, gains: ControllerGains, where: str,
             step_s: float | None = None) -> Timebase:
    """The clocks of this plant and these gains; a ConfigError names what does not divide."""
    if step_s is not None and not 0.0 < step_s <= plant.current_period_s:
        raise ConfigError(f"{where}: step_s", f"plant step {step_s:g} s must be > 0 and no "
                          f"larger than the current-loop period {plant.current_period_s:g} s")
    step = step_s or plant.numerics.step_s
    ppt = _whole(plant.drive.current_loop_hz / gains.control_rate_hz)
    if ppt is None:
        raise ConfigError(f"{where}: gains.control_rate_hz",
                          f"control rate {gains.control_rate_hz:g} Hz must divide the current "
                          f"loop rate {plant.drive.current_loop_hz:g} Hz into whole periods")
    spp = _whole(plant.current_period_s / step)
    if spp is None:
        raise ConfigError(f"{where}: step_s", f"plant step {step:g} s must divide the "
                          f"current-loop period {plant.current_period_s:g} s into whole steps")
    return Timebase(gains.control_period_s, plant.current_period_s, step, ppt, spp)


def reconcile(plant: PlantParams, gains: ControllerGains, where: str
              ) -> tuple[ControllerGains, tuple[str, ...]]:
    """The gains with their current limits clamped to the drive's and the protocol's, and the
    notes that say what was clamped; ConfigError if the position limit is outside the stop."""
    if gains.position_limit_m >= plant.mechanics.stop_position_m:
        raise ConfigError(f"{where}: gains.position_limit_m",
                          f"software limit {gains.position_limit_m:g} m must lie inside the "
                          f"open stop ({plant.mechanics.stop_position_m:g} m)")
    ceilings = (("the drive's drive.current_limit_A", plant.drive.current_limit_A),
                ("the command frame's range (DBC current_command)", frames.CURRENT_MAX_A))
    why, ceiling = min(ceilings, key=lambda c: c[1])
    notes = []
    changes: dict[str, float] = {}
    if gains.current_limit_A > ceiling:
        changes["current_limit_A"] = ceiling
        notes.append(f"{where}: gains current_limit_A {gains.current_limit_A:g} A clamped to "
                     f"{ceiling:g} A, {why}")
    peak = changes.get("current_limit_A", gains.current_limit_A)
    if gains.continuous_current_A > peak:
        changes["continuous_current_A"] = peak
        notes.append(f"{where}: gains continuous_current_A {gains.continuous_current_A:g} A "
                     f"clamped to the peak {peak:g} A")
    if not changes:
        return gains, ()
    out = dataclasses.replace(gains, **changes)
    object.__setattr__(out, "provenance", gains.provenance)
    return out, tuple(notes)


def valve_plant(valve: Valve, extra: dict | None = None) -> PlantParams:
    """The valve's plant file with its scenario's `plant_overrides` (then `extra`) applied,
    and the result checked as a whole."""
    overrides = merge_overrides(valve.plant_overrides or {}, extra or {})
    if not overrides:
        return load_plant(valve.plant)
    try:
        return load_plant(valve.plant, overrides)
    except ConfigError as exc:  # say that the value came from the scenario, not the file
        raise ConfigError(f"valves.{valve.name}.plant_overrides", str(exc)) from None


@dataclass(frozen=True)
class ValveSetup:
    """Everything one valve's run needs, checked against each other."""

    valve: Valve
    plant: PlantParams
    gains: ControllerGains  # as reconciled: what the controller runs
    plant_consts: PlantConsts
    ctrl_consts: CtrlConsts
    timebase: Timebase
    notes: tuple[str, ...] = field(default=())

    @property
    def periods_per_tick(self) -> int:
        return self.timebase.periods_per_tick


def setup_valve(valve: Valve, where: str, step_s: float | None = None,
                plant: PlantParams | None = None, gains: ControllerGains | None = None
                ) -> ValveSetup:
    """Load (unless given), reconcile and compile one valve of a scenario."""
    plant = plant or valve_plant(valve)
    from_file = gains is None
    gains, notes = reconcile(plant, gains or load_gains(valve.gains),
                             f"{where}: valves.{valve.name}")
    tb = timebase(plant, gains, f"{where}: valves.{valve.name}", step_s)
    pc = model.plant_consts(plant, valve.gas, tb.step_s)
    cc = cascade.ctrl_consts(gains, plant.encoder.resolution_m)
    if from_file:  # a gains file the firmware would take: a stable loop on this motor
        why = stability.unstable_reason(cc, stability.motor_gain(plant))
        if why:
            raise ConfigError(f"{where}: valves.{valve.name}: gains {valve.gains}", why)
    return ValveSetup(valve, plant, gains, pc, cc, tb, notes)


def drive_limits(setup: ValveSetup) -> dict[str, float]:
    """What a trace carries of the drive for its figures: the supply and the current limit
    (a user's rig has its own, not the paper's 60 V / 15 A)."""
    d = setup.plant.drive
    return {"supply_V": d.supply_V, "current_limit_A": d.current_limit_A}


def check_events(events: list[Event], setup: ValveSetup, where: str) -> None:
    """Each opening's lift within the position limit and its rise no shorter than the gains
    are proven at (`ctrl_consts.rise_min`, once judged: the firmware refuses a faster one on
    every path, and a run would show a valve that never opens); rise and hold within what a
    trigger frame can carry (so a bus run cannot fail at its start on what the file asked)."""
    lift_max, time_max = frames.LIFT_MAX_M, frames.TIME_MAX_S
    for ev in events:
        at = f"{where}: sequence.events (valve {setup.valve.name}, t={ev.time_s:g} s)"
        if ev.action == "open" and ev.lift_m > setup.gains.position_limit_m:
            raise ConfigError(f"{at}.lift_m",
                              f"lift {ev.lift_m:g} m beyond the position limit "
                              f"{setup.gains.position_limit_m:g} m (stop at "
                              f"{setup.plant.mechanics.stop_position_m:g} m)")
        rise_min = setup.ctrl_consts.rise_min
        if ev.action == "open" and ev.rise_time_s < rise_min - cascade.RISE_SLACK_S:
            raise ConfigError(f"{at}.rise_time_s",
                              f"{ev.rise_time_s * 1e3:g} ms opens faster than the "
                              f"{rise_min * 1e3:g} ms the gains are proven at "
                              "(hil.gains_judge.shortest_rise: the firmware refuses it); "
                              "give a longer rise or gains proven faster")
        if ev.lift_m > lift_max:
            raise ConfigError(f"{at}.lift_m", f"{ev.lift_m:g} m beyond what a trigger frame "
                              f"carries ({lift_max:g} m)")
        for name in ("rise_time_s", "hold_s"):
            if getattr(ev, name) > time_max:
                raise ConfigError(f"{at}.{name}", f"{getattr(ev, name):g} s beyond what a "
                                  f"trigger frame carries ({time_max:g} s)")
