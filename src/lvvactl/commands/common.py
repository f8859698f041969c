"""Options the bus commands share, and the one skeleton the bus-node commands run on."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lvvactl.commands import ranges

BUS_HELP = ("bus: virtual[:channel] (in-process), udp_multicast[:group] (processes on one "
            "host), socketcan[:vcan0] (Linux), or any python-can interface[:channel][,k=v...]")


def bus_settings(text: str) -> Any:
    """argparse type: the bus string parsed and its interface and options checked."""
    from lvvactl.errors import ConfigError
    from lvvactl.hil.bus import BusSettings

    try:
        return BusSettings.parse(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(exc.reason) from None


def add_bus_choice(p: argparse.ArgumentParser) -> None:
    """The bus, chosen as python-can's own tools choose it: `-i/-c/-b`, or one `--bus` string;
    with neither, python-can's configuration (CAN_INTERFACE..., ~/.canrc), else `virtual`.
    `resolve_bus` makes `args.bus` of them once the flags are parsed."""
    g = p.add_argument_group("bus", "as python-can's tools take it: -i/-c/-b or --bus; with "
                             "neither, python-can's own configuration (CAN_INTERFACE, "
                             "CAN_CHANNEL, CAN_BITRATE, CAN_CONFIG, ~/.canrc, ~/can.conf), "
                             "else virtual")
    g.add_argument("--bus", default=None, type=bus_settings, help=BUS_HELP)
    g.add_argument("-i", "--interface", default=None, metavar="NAME",
                   help="python-can interface: udp_multicast, socketcan, virtual, pcan, "
                   "kvaser, ...")
    g.add_argument("-c", "--channel", default=None, metavar="CH",
                   help="its channel (udp_multicast: a multicast group; socketcan: vcan0)")
    g.add_argument("-b", "--bitrate", type=ranges.BITRATE.type(), default=None, metavar="BPS",
                   help=f"a hardware adapter's bitrate; none is forced ({ranges.BITRATE})")


VIRTUAL_NOTE = ("virtual is a bus inside this one process: no other process (plant, controller, "
                "sequencer, recorder) can reach it; give -i udp_multicast (processes on this "
                "host) or -i socketcan -c vcan0")


def resolve_bus(args: argparse.Namespace, command: str) -> Any:
    """`args.bus` from --bus or -i/-c/-b or python-can's configuration (see add_bus_choice);
    raises ConfigError for a contradiction."""
    from lvvactl.errors import ConfigError
    from lvvactl.hil.bus import BusSettings, from_python_can_config

    bus, interface = args.bus, args.interface
    channel, bitrate = args.channel, args.bitrate
    extra = {} if bitrate is None else {"bitrate": bitrate}
    if bus is not None and (interface or channel):
        raise ConfigError("--bus", "give --bus or -i/-c, not both")
    if bus is not None:
        if extra:
            bus = BusSettings.of(bus.interface, bus.channel, {**bus.options, **extra})
    elif interface:
        bus = BusSettings.of(interface, channel, extra)
    else:
        found = from_python_can_config()
        if found is None and (channel or extra):
            raise ConfigError("-c/-b", "no interface to go with them: give -i, or set "
                              "CAN_INTERFACE or a python-can config file")
        if found is None:
            bus = BusSettings.parse("virtual")
        else:
            bus, dropped = found
            if channel or extra:
                bus = BusSettings.of(bus.interface, channel or bus.channel,
                                     {**bus.options, **extra})
            said = f" ({', '.join(dropped)} left out: {bus.interface} takes none)" if dropped \
                else ""
            if not channel and not _config_names_channel():
                said += f" (its channel {bus.channel}: lvvactl's default, the configuration " \
                    "names none)"
            say(f"lvvactl {command}: bus {bus} from python-can's configuration{said}")
    args.bus = bus
    return bus


def _config_names_channel() -> bool:
    """Whether python-can's configuration gives a channel itself (not our default)."""
    import can

    try:
        return can.util.load_config().get("channel") is not None
    except Exception:  # noqa: BLE001 (from_python_can_config has said what is wrong)
        return False


def say_if_virtual(args: argparse.Namespace, command: str) -> None:
    """A node command on `virtual` says, in one line, that nothing outside its process can
    reach it (once its flags have passed their checks: a refusal stays one line)."""
    if args.bus.interface == "virtual":
        say(f"lvvactl {command}: note: {VIRTUAL_NOTE}")


def add_bus_args(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    add_bus_choice(p)
    if scenario:
        p.add_argument("--scenario", default="leg-10hz",
                       help="scenario naming the valves, plants and gains (default: leg-10hz)")
    p.add_argument("--realtime", action="store_true",
                   help="wall-clock pacing instead of lockstep (virtual time)")
    p.add_argument("--peer-timeout", type=ranges.PEER_TIMEOUT.type(), default=1.0,
                   metavar="S", help="lockstep: end with an error when a peer is silent this "
                   f"long (default: 1 s; {ranges.PEER_TIMEOUT})")
    p.add_argument("--rt-priority", type=ranges.RT_PRIORITY.type(), default=None, metavar="N",
                   help="real time: run under SCHED_FIFO at priority N with memory locked "
                   "(root or CAP_SYS_NICE); the loops then sleep instead of spinning "
                   f"({ranges.RT_PRIORITY})")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_check_arg(p)


BUNDLE_HELP = ("a tune bundle: the folder `lvvactl tune --out DIR` wrote (its bundle.yaml): "
               "its valves' gains, drive overrides (current-loop Cp, Ci) and trigger (rise "
               "time and hold of every opening), as tune proved them; repeatable, one bundle a "
               "valve")


def gains_bundle(text: str) -> Path:
    """argparse type of --gains DIR: a folder holding a tune bundle (its contents are
    checked once the scenario is loaded, naming the file and key that is wrong)."""
    from lvvactl.hil.bundle import BUNDLE_FILE

    p = Path(text)
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such folder (a tune bundle: the folder "
                                         "`lvvactl tune --out DIR` wrote)")
    if not (p / BUNDLE_FILE).is_file():
        raise argparse.ArgumentTypeError(f"{text}: no {BUNDLE_FILE} in it (tune writes one "
                                         "once its gains are confirmed)")
    return p


def add_bundle_arg(p: argparse.ArgumentParser, what: str) -> None:
    """--gains DIR (repeatable) for a command that takes tune bundles whole."""
    p.add_argument("--gains", type=gains_bundle, action="append", default=[], metavar="DIR",
                   help=f"{BUNDLE_HELP}; {what}")


def bundle_dirs(args: argparse.Namespace) -> list[Path]:
    """The bundle folders among --gains (sequence's also takes VALVE=FILE pairs)."""
    return [g for g in getattr(args, "gains", None) or [] if isinstance(g, Path)]


def with_bundles(sc: Any, dirs: list[Path]) -> tuple[Any, list[Any], list[str]]:
    """The scenario with the bundles of `dirs` applied (hil/bundle.py), the bundles, and what
    to say of them (`say_lines`, once every check has passed: a refusal stays one line);
    ConfigError naming file and key for a bundle that does not fit."""
    if not dirs:
        return sc, [], []
    from lvvactl.hil.bundle import apply_bundles, load_bundle

    bundles = [load_bundle(d) for d in dirs]
    sc, notes = apply_bundles(sc, bundles)
    lines = [f"{name}: the gains, drive Cp/Ci and trigger (rise {vb.trigger.rise_time_s * 1e3:.2f}"
             f" ms, hold {vb.trigger.hold_s * 1e3:.2f} ms) of {b.path}"
             for b in bundles for name, vb in b.valves.items()]
    return sc, bundles, lines + [f"note: {n}" for n in notes]


def say_lines(lines: list[str], command: str) -> None:
    for line in lines:
        say(f"lvvactl {command}: {line}")


def add_rejoin_arg(p: argparse.ArgumentParser) -> None:
    """--rejoin-wait, for the nodes a plant's end ends (controller, sequencer)."""
    add_number(p, "--rejoin-wait", ranges.REJOIN_WAIT, "real time: end with an error when the "
               "plant is silent this long with no STOPPED (killed, or its STOPPED lost): "
               f"a restarted plant is waited for so long (default: {ranges.REJOIN_WAIT_S:g})",
               default=ranges.REJOIN_WAIT_S, metavar="S")


def add_check_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--check", action="store_true",
                   help="check every flag, file, output folder (writable, with room) and the "
                   "scenario, then exit (0) without opening the bus or running")


def add_number(p: argparse.ArgumentParser | argparse._ArgumentGroup, flag: str,
               r: ranges.Range, help: str = "", **kw: Any) -> None:  # noqa: A002
    """A numeric flag parsed to its physical range, the range said in its help."""
    text = f"{help} ({r})" if help else f"({r})"
    p.add_argument(flag, type=r.type(), help=text, **kw)


def say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def emit(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=2, default=str))
        return
    for k, v in summary.items():
        print(f"{k}: {_short(v)}")


def _short(v: Any) -> Any:
    """A summary value for reading: long lists (the ticks and times a run missed) cut to
    their first few and their length; --json gives them whole."""
    if isinstance(v, dict):
        return {k: _short(x) for k, x in v.items()}
    if isinstance(v, list | tuple) and len(v) > 6:
        return f"[{', '.join(str(_short(x)) for x in v[:3])}, ... {len(v)} in all]"
    return v


def run_node(args: argparse.Namespace, command: str,
             build: Callable[[Any, Any, list], Any],
             loop: Callable[[Any, Any, list], Any],
             summary: Callable[[Any, Any], dict],
             check: Callable[[Any, list], None] | None = None) -> int:
    """The life of one bus node: scenario and valve setups (their notes said), `check(sc,
    setups)` (what the flags ask of them), signals caught, the bus opened as a context
    manager, `build(bus, scenario, setups)` the node, `loop(node, stop, setups)` until done
    (a `NodeRun`), then `summary(node, run)` printed. With --check it stops before the bus.
    A run that ended on an error still prints its summary (and writes what it has), then
    says the error in one line and exits 1."""
    from lvvactl.hil import assemble
    from lvvactl.hil.bus import open_bus
    from lvvactl.hil.node_loops import Stop
    from lvvactl.hil.scenario import load_scenario

    resolve_bus(args, command)
    # every node given the same bundles runs the valve tune proved: the plant its drive's
    # Cp/Ci, the controller its gains, the sequencer its trigger (and the gains by SDO)
    sc, _, said = with_bundles(load_scenario(args.scenario), bundle_dirs(args))
    setups = assemble.setups_for(sc)
    if check is not None:
        check(sc, setups)
    say_lines(said, command)
    say_if_virtual(args, command)
    if args.check:
        say(f"lvvactl {command}: {sc.name} on {args.bus}: every flag checked; not run "
            "(--check)")
        return 0
    for s in setups:
        for note in s.notes:
            say(f"lvvactl {command}: note: {note}")
    if args.rt_priority is not None:  # refused now, not once the run is under way
        from lvvactl.hil.realtime import check_realtime

        check_realtime(args.rt_priority)
    stop = Stop().install()
    with open_bus(args.bus) as bus:
        node = build(bus, sc, setups)
        run = loop(node, stop, setups)
    out = summary(node, run)
    out.update(run.as_dict())
    emit(out, args.json)
    if run.error is not None:
        say(f"lvvactl {command}: {run.error}")
        return 1
    if run.stopped_by not in (None, "signal"):
        say(f"lvvactl {command}: stopped by the {run.stopped_by} (its STOPPED heartbeat)")
    return 0
