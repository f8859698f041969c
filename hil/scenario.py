"""Scenarios: which valves, their plant and gains, the gas load and the trigger sequence."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from lvvactl.controller.cascade import MIN_LIFT_M
from lvvactl.errors import ConfigError
from lvvactl.plant.gas import GasLoad
from lvvactl.protocol.enums import VALVE_NODES
from lvvactl.schema import bounded, load_record, named_file, read_yaml

PACKAGE_DIR = Path(__file__).resolve().parent / "scenarios"


@dataclass(frozen=True)
class Event:
    """One trigger: open (lift, rise, hold; hold > 0 closes by itself) or close (rise)."""

    time_s: float = bounded(ge=0.0, le=3600.0, source="within the sequence's period (checked "
                            "below), at most the longest run")
    valve: str = ""
    action: Literal["open", "close"] = "open"
    lift_m: float = bounded(0.0, ge=0.0, lt=0.05, source="below the longest stop a plant may "
                            "have (mechanics.stop_position_m < 50 mm); the valve's own position "
                            "limit is checked with its gains (hil/setup.py)")
    rise_time_s: float = bounded(0.01, ge=1e-4, le=10.0, source="0.1 ms (a third of a 3 kHz "
                                 "tick) to 10 s; what a trigger frame carries (327 ms) is "
                                 "checked with the valve (hil/setup.py)")
    hold_s: float = bounded(0.0, ge=0.0, le=10.0, source="0 (close by trigger) to 10 s; the "
                            "trigger frame's 327 ms is checked with the valve")


@dataclass(frozen=True)
class Valve:
    name: str
    node: int = bounded(ge=1, le=127, source="CANopen node-ids 1-127 (CiA 301); the DBC's "
                        "valve nodes are checked below")
    plant: str = ""
    gains: str = ""
    gas: GasLoad = field(default_factory=GasLoad)
    # merged into the plant file: a mapping, or a YAML file holding one (a path relative to
    # the scenario, e.g. the <valve>-drive.yaml `lvvactl tune` writes)
    plant_overrides: dict[str, Any] | str = field(default_factory=dict)


@dataclass(frozen=True)
class Sequence:
    """Events of one cycle, repeated `cycles` times every `period_s`."""

    period_s: float = bounded(ge=1e-3, le=10.0, source="an engine cycle: 1 ms (60 000 rpm) "
                              "to 10 s (a bench's single openings); the LEG's 100 ms at 10 Hz")
    cycles: int = bounded(1, ge=1, le=100000, source="at 10 Hz, 100 000 cycles are 2.8 h, "
                          "past the longest run")
    events: list[Event] = field(default_factory=list)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    valves: list[Valve]
    sequence: Sequence
    duration_s: float = bounded(ge=1e-3, le=3600.0, source="1 ms (one tick of a 1 kHz loop; "
                                "less runs none) to an hour (longer runs are split: the trace "
                                "is preallocated)")
    record_every: int = bounded(1, ge=1, le=10**6, doc="record one current period in N",
                                source="10^6 keeps a sample every 67 s at 15 kHz: beyond it "
                                "no trace is left")
    sources: dict[str, str] = field(default_factory=dict)
    path: str = ""

    @classmethod
    def load(cls, name_or_path: str | Path) -> Scenario:
        """A shipped scenario by name (``Scenario.shipped()``) or a YAML file, checked
        (``lvvactl run NAME`` loads it the same way).

        >>> from lvvactl import Scenario
        >>> Scenario.load("leg-10hz").valve("exhaust").node
        2
        """
        return load_scenario(name_or_path)

    @staticmethod
    def shipped() -> list[str]:
        """The names of the scenarios that come with lvvactl."""
        return shipped_scenarios()

    def valve(self, name: str) -> Valve:
        for v in self.valves:
            if v.name == name:
                return v
        raise KeyError(name)

    def events_for(self, valve: str) -> list[Event]:
        """All events of one valve over every cycle, in time order."""
        seq = self.sequence
        out = [dataclasses.replace(ev, time_s=ev.time_s + k * seq.period_s)
               for k in range(seq.cycles) for ev in seq.events if ev.valve == valve]
        return sorted(out, key=lambda ev: ev.time_s)


def scenario_file(name_or_path: str | Path) -> Path:
    """`leg-10hz` names a shipped scenario; anything else is a path."""
    return named_file(name_or_path, PACKAGE_DIR)


def shipped_scenarios() -> list[str]:
    """The names of the scenarios that come with lvvactl (`lvvactl run NAME`)."""
    return sorted(p.stem for p in PACKAGE_DIR.glob("*.yaml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    path = scenario_file(name_or_path)
    if not path.exists():  # a typo of a shipped name is the common case: say which there are
        raise ConfigError(str(path), "no such scenario: a shipped one ("
                          f"{', '.join(shipped_scenarios())}) or a path to your own .yaml")
    data = read_yaml(path)
    sc = load_record(Scenario, {**data, "path": str(path)}, str(path))
    sc = dataclasses.replace(sc, valves=[_resolved(v, path) for v in sc.valves])
    names = [v.name for v in sc.valves]
    if not names:
        raise ConfigError(f"{path}: valves", "at least one valve is needed")
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: valves", "valve names must be unique")
    for n, v in enumerate(sc.valves):
        if v.node not in VALVE_NODES:
            raise ConfigError(f"{path}: valves[{n}].node", f"{v.node} has no frames in the DBC "
                              f"(valve nodes {', '.join(map(str, VALVE_NODES))})")
    nodes = [v.node for v in sc.valves]
    if len(set(nodes)) != len(nodes):
        raise ConfigError(f"{path}: valves", "valve nodes must be unique (one drive each)")
    check_sequence(sc, str(path))
    return sc


def check_sequence(sc: Scenario, where: str) -> None:
    """Each event of one cycle: its valve the scenario's, an opening's lift, its time within
    the period and its move (rise, hold, close) done before the next cycle; `where` names the
    file the events came from (a scenario, or a tune bundle whose trigger replaced theirs)."""
    path, names = where, [v.name for v in sc.valves]
    for n, ev in enumerate(sc.sequence.events):
        if ev.valve not in names:
            raise ConfigError(f"{path}: sequence.events[{n}].valve",
                              f"'{ev.valve}' is not a valve of this scenario ({', '.join(names)})")
        if ev.action == "open" and ev.lift_m < MIN_LIFT_M:
            raise ConfigError(f"{path}: sequence.events[{n}].lift_m", f"an open needs a lift of "
                              f"at least {MIN_LIFT_M:g} m, got {ev.lift_m:g} (less opens no "
                              "valve: 100 encoder counts, five seat bands)")
        if ev.time_s >= sc.sequence.period_s:
            raise ConfigError(f"{path}: sequence.events[{n}].time_s",
                              "must lie within one sequence period")
        # an opening that closes by itself closes over its own rise time (cascade.py)
        move = ev.rise_time_s * (2 if ev.action == "open" and ev.hold_s > 0 else 1) + (
            ev.hold_s if ev.action == "open" else 0.0)
        if move > sc.sequence.period_s:
            raise ConfigError(f"{path}: sequence.events[{n}].rise_time_s",
                              f"the move takes {move:g} s (rise, hold, close), longer than the "
                              f"{sc.sequence.period_s:g} s period: the next cycle's trigger would "
                              "find the valve still moving")


def _resolved(v: Valve, scenario: Path) -> Valve:
    """The valve with its plant and gains files found beside the scenario when named by a
    relative path that exists there (what `lvvactl new-rig` writes: the three files side by
    side, run from anywhere), and a `plant_overrides` file read in (relative to the
    scenario)."""
    for key in ("plant", "gains"):
        name = Path(getattr(v, key))
        if name.suffix in (".yaml", ".yml") and not name.is_absolute() \
                and (scenario.parent / name).is_file():
            v = dataclasses.replace(v, **{key: str(scenario.parent / name)})
    if not isinstance(v.plant_overrides, str):
        return v
    path = Path(v.plant_overrides)
    if not path.is_absolute():
        path = scenario.parent / path
    data = read_yaml(path)
    return dataclasses.replace(v, plant_overrides=data)
