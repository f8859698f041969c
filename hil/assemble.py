"""Nodes built from a scenario: the one place that turns a scenario into plant, controller
and sequencer nodes on a bus, for the one-process run and for each node's own process."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from pathlib import Path

import can

from lvvactl.controller import stability
from lvvactl.controller.gains import load_gains
from lvvactl.controller.node import ControllerNode, ValveController
from lvvactl.errors import ConfigError
from lvvactl.hil import gains_judge
from lvvactl.hil.budget import LoadReport, bus_load, loop_schedule
from lvvactl.hil.bus import BusSettings, has_bit_time
from lvvactl.hil.drive_guard import COMMAND_WATCHDOG_S
from lvvactl.hil.plant_node import HostedDrive, PlantNode
from lvvactl.hil.replay import triggers_from_log
from lvvactl.hil.run import run_setup
from lvvactl.hil.scenario import Scenario
from lvvactl.hil.sequencer import SequencerNode, Trigger, triggers_from_scenario
from lvvactl.hil.setup import ValveSetup, check_events, setup_valve
from lvvactl.hil.trace import Trace
from lvvactl.protocol import frames, nmt

STATUS_EVERY = 30  # controller status frames: one a 30 control periods (100 Hz at 3 kHz)


def setups_for(sc: Scenario) -> list[ValveSetup]:
    setups = [judged(setup_valve(v, sc.path), f"{sc.path}: valves.{v.name}: gains {v.gains}")
              for v in sc.valves]
    for s in setups:
        check_events(sc.events_for(s.valve.name), s, sc.path)
    rates = {s.gains.control_rate_hz for s in setups}
    if len(rates) != 1:
        raise ConfigError(f"{sc.path}: valves", "all valves on one bus need one control rate "
                          f"(got {sorted(rates)} Hz)")
    return setups


def run_scenario(sc: Scenario, step_s: float | None = None) -> dict[str, Trace]:
    """Every valve of `sc` in the compiled loop (no bus), set up as a bus run's are: the
    same judged constants (so the same triggers are refused) and the same events checked;
    `step_s`: the plant's integration step instead of the files'."""
    traces = {}
    for valve in sc.valves:
        setup = judged(setup_valve(valve, sc.path, step_s),
                       f"{sc.path}: valves.{valve.name}: gains {valve.gains}")
        events = sc.events_for(valve.name)
        check_events(events, setup, sc.path)
        traces[valve.name] = run_setup(setup, events, sc.duration_s, sc.record_every)
    return traces


def judged(setup: ValveSetup, where: str) -> ValveSetup:
    """The setup, if the emulator takes its gains on the valve's standard opening
    (hil/gains_judge.py), with the shortest rise they are proven at in its constants (the
    firmware refuses an opening faster: `cascade.trigger`, on every path); ConfigError else."""
    why, rise_min = gains_judge.proven(setup)
    if why:
        raise ConfigError(where, why)
    return dataclasses.replace(setup, ctrl_consts=setup.ctrl_consts._replace(rise_min=rise_min))


def with_gains(sc: Scenario, setups: list[ValveSetup], gains: dict[str, str | Path],
               where: str) -> list[ValveSetup]:
    """The setups with other gains files for some valves ({valve name: file}), reconciled
    and checked as the scenario's are (the limits clamped to the drive's, the events within
    the position limit), at the scenario's control rate: the plant's clock does not change
    with a drive's gains."""
    names = {s.valve.name: k for k, s in enumerate(setups)}
    out = list(setups)
    for name, path in gains.items():
        if name not in names:
            raise ConfigError(f"{where} {name}={path}", f"no valve {name!r} in {sc.path} "
                              f"(its valves: {', '.join(names)})")
        old = setups[names[name]]
        new = setup_valve(old.valve, f"{where} {name}={path}", gains=load_gains(path))
        if new.gains.control_rate_hz != old.gains.control_rate_hz:
            raise ConfigError(f"{path}: control_rate_hz",
                              f"{new.gains.control_rate_hz:g} Hz, but the scenario's bus runs "
                              f"at {old.gains.control_rate_hz:g} Hz")
        new = judged(new, f"{where} {name}={path}")
        check_events(sc.events_for(name), new, f"{where} {name}={path}")
        out[names[name]] = new
    return out


def control_dt(setups: list[ValveSetup]) -> float:
    """The one control period of every valve on the bus (setups_for checks they agree)."""
    return setups[0].timebase.control_dt_s


def plant_node(bus: can.BusABC, setups: list[ValveSetup], n_ticks: int,
               record_every: int = 1, lockstep: bool = True,
               command_watchdog_s: float = COMMAND_WATCHDOG_S) -> PlantNode:
    """The drives of `setups` on one bus; `command_watchdog_s`: the drives' own watchdog
    (hil/drive_guard.py)."""
    drives = [HostedDrive(s, n_ticks if record_every else 0, max(record_every, 1),
                          command_watchdog_s) for s in setups]
    return PlantNode(bus, drives, n_ticks, lockstep)


def controller_node(bus: can.BusABC, setups: list[ValveSetup], lockstep: bool,
                    own_process: bool = False) -> ControllerNode:
    """`own_process`: heartbeats by the wall clock (hil.node_loops), not one a simulated
    second from the tick (which keeps a one-process recording reproducible)."""
    return ControllerNode(bus, [ValveController(s.valve.node, s.ctrl_consts,
                                                motor_gain=stability.motor_gain(s.plant),
                                                judge=gains_judge.judge_consts(s),
                                                move_speed_max=gains_judge.standard_speed(s),
                                                rise_judged=gains_judge.JUDGE_RISE_S)
                                for s in setups],
                          lockstep=lockstep, status_every=STATUS_EVERY,
                          heartbeat_every=0 if own_process else setups[0].timebase.ticks(1.0))


def scenario_triggers(sc: Scenario, setups: list[ValveSetup], log: Path | None = None,
                      repeat: bool = False) -> Callable[[], list[Trigger] | object]:
    """What the sequencer plays, made afresh on each call: the log's triggers, or the
    scenario's (`repeat`: its cycle without end); ConfigError for a node the scenario lacks."""
    dt = control_dt(setups)
    nodes = {s.valve.node for s in setups}
    if log is not None:
        replay = triggers_from_log(log, dt)
        stray = sorted({t.node for t in replay} - nodes)
        if stray:
            raise ConfigError(str(log), f"triggers for node(s) {stray}, which the scenario "
                              f"does not have (nodes {sorted(nodes)})")
        return lambda: replay
    return lambda: triggers_from_scenario(sc, dt, 0 if repeat else None)


def sequencer_node(bus: can.BusABC, sc: Scenario, setups: list[ValveSetup], lockstep: bool,
                   log: Path | None = None, clock: Callable[[], int] | None = None,
                   repeat: bool = False) -> SequencerNode:
    return SequencerNode(bus, scenario_triggers(sc, setups, log, repeat), control_dt(setups),
                         setups[0].valve.node, lockstep, clock=clock,
                         nodes=tuple(s.valve.node for s in setups))


def peer_names(plant_nodes: Iterable[int], controller_valves: Iterable[int],
               sequencer: bool = True) -> dict[int, str]:
    """Heartbeat node ids of the peers of a run, with the names a message gives them."""
    out = {frames.drive_id(n): f"plant (drive {n})" for n in plant_nodes}
    out |= {frames.controller_node_id(n): f"controller of valve {n}" for n in controller_valves}
    if sequencer:
        out[frames.SEQUENCER_NODE_ID] = "sequencer"
    return out


def peer_watch(setups: list[ValveSetup], timeout_s: float = nmt.PEER_TIMEOUT_S,
               sequencer: bool = True) -> nmt.PeerWatch:
    """The heartbeat consumer of any node of this scenario: every other node is a peer."""
    nodes = [s.valve.node for s in setups]
    return nmt.PeerWatch(peer_names(nodes, nodes, sequencer), timeout_s)


def _loop_load(nodes: list[int], rate: float, bitrate: float) -> LoadReport:
    return bus_load(loop_schedule(nodes, rate, status_hz=rate / STATUS_EVERY), bitrate)


def budget_warning(setups: list[ValveSetup], bitrate: float = 1e6, max_load: float = 0.7,
                   bus: BusSettings | None = None) -> tuple[str, str | None]:
    """What this loop would load a classic CAN bus with, and beyond `max_load` one line
    saying so with the loop rate that would fit. On a `bus` with no bit time (virtual,
    udp_multicast, a vcan) the line is a note about a real bus, not a warning about this run
    (the paper's two valves at 3 kHz, 146 %, warned on every default run).

    >>> from lvvactl.hil.scenario import load_scenario
    >>> _, line = budget_warning(setups_for(load_scenario("leg-10hz")))
    >>> line.startswith("warning: bus load 146%") and "fits up to 1420 Hz" in line
    True
    """
    nodes = [s.valve.node for s in setups]
    rate = setups[0].gains.control_rate_hz
    report = _loop_load(nodes, rate, bitrate)
    if report.load <= max_load:
        return report.format(), None
    lo, hi = 0.0, rate  # the load grows with the rate: the highest that fits, to 10 Hz
    while hi - lo > 10.0:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _loop_load(nodes, mid, bitrate).load <= max_load else (lo, mid)
    load = (f"{report.load:.0%} (worst-case stuffing; {report.load_unstuffed:.0%} unstuffed), "
            f"over the {max_load:.0%} a bus should carry at {bitrate / 1e3:g} kbit/s: this "
            f"loop ({len(nodes)} valve(s) at {rate:g} Hz) fits up to {10 * (lo // 10):.0f} Hz "
            "(or fewer frames a period, or CAN FD)")
    if bus is not None and not has_bit_time(bus):
        return report.format(), (f"note: {bus.interface}:{bus.channel} has no bit time; a "
                                 f"classic CAN bus would carry this loop at {load}")
    return report.format(), f"warning: bus load {load}"
