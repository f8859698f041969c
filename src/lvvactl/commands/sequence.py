"""`lvvactl sequence`: play LEG triggers from a scenario or a recorded log onto a bus."""

from __future__ import annotations

import argparse
from pathlib import Path

from lvvactl.commands import ranges
from lvvactl.commands.checks import path_arg, valve_file
from lvvactl.commands.common import (
    BUNDLE_HELP,
    add_bus_args,
    add_number,
    add_rejoin_arg,
    gains_bundle,
    run_node,
    say,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sequence", help="play a LEG trigger sequence onto a bus",
                       description="Send the scenario's triggers (or those of a recorded log, "
                       "at the ticks they took effect) to the controllers, each sent ahead and "
                       "stamped with its tick; reset a controller that reports a fault.")
    add_bus_args(p)
    add_rejoin_arg(p)
    p.add_argument("--log", type=path_arg, default=None,
                   help="replay the LEG_TRIGGER frames of this python-can log instead")
    p.add_argument("--repeat", action="store_true",
                   help="repeat the scenario's cycle until the plant stops")
    add_number(p, "--wait", ranges.WAIT, "seconds to wait for the controllers (default: 30)",
               default=30.0, metavar="S")
    p.add_argument("--gains", type=gains_source, action="append", default=[],
                   metavar="DIR|VALVE=FILE",
                   help=f"DIR: {BUNDLE_HELP}; the sequencer plays its trigger and loads its "
                   "gains into the drive by SDO (give the plant the same bundles, for the "
                   "drive's Cp, Ci). VALVE=FILE: load this gains file into the valve's drive "
                   "by SDO before the run, as CME2 does, instead of the scenario's; "
                   "repeatable, one per valve. Its control rate must be the scenario's")
    p.set_defaults(func=run)


def gains_source(text: str) -> Path | tuple[str, Path]:
    """argparse type of --gains: a tune bundle's folder, or VALVE=FILE."""
    if "=" not in text or Path(text).is_dir():
        return gains_bundle(text)
    return valve_file(text)


def run(args: argparse.Namespace) -> int:
    from lvvactl.errors import ConfigError
    from lvvactl.hil import assemble
    from lvvactl.hil.node_loops import run_sequencer
    from lvvactl.protocol import frames, nmt

    if args.log is not None and args.repeat:
        raise ConfigError("--repeat", "goes with a scenario's sequence, not with --log")

    # VALVE=FILE pairs; the bundles (Paths) are applied to the scenario by run_node
    files = dict(g for g in args.gains if isinstance(g, tuple))

    def check(sc, setups) -> None:  # noqa: ANN001
        if args.log is not None:  # the log readable, its triggers the scenario's valves'
            assemble.scenario_triggers(sc, setups, args.log)
        for name, path in files.items():  # one source of a valve's gains, not two
            bundle = sc.sources.get(f"gains bundle {name}")
            if bundle:
                raise ConfigError(f"--gains {name}={path}", f"{name}'s gains come from the "
                                  f"bundle {bundle} too: give one")
        assemble.with_gains(sc, setups, files, "--gains")

    def build(bus, sc, setups):  # noqa: ANN001, ANN202
        node = assemble.sequencer_node(bus, sc, setups, not args.realtime, args.log,
                                       repeat=args.repeat)
        node.watch = assemble.peer_watch(setups, args.peer_timeout)
        # the controllers' CANopen master (hil/canopen_master.py) writes each drive's gains
        node.attach_master(assemble.with_gains(sc, setups, files, "--gains"))
        for name, path in files.items():
            say(f"lvvactl sequence: {name}'s drive gets the gains of {path} by SDO")
        say(f"lvvactl sequence: {'repeating ' if args.repeat else ''}triggers on {args.bus}")
        return node

    def loop(node, stop, setups):  # noqa: ANN001, ANN202
        nodes = [s.valve.node for s in setups]
        producer = nmt.Producer(node.send, [frames.SEQUENCER_NODE_ID])
        node.serve_identity(producer)  # its heartbeat lists it in a scan: it answers SDO
        return run_sequencer(node, stop, producer,
                             [frames.controller_node_id(n) for n in nodes],
                             [frames.drive_id(n) for n in nodes],
                             wait_s=args.wait, peer_timeout_s=args.peer_timeout,
                             rt_priority=args.rt_priority, rejoin_wait_s=args.rejoin_wait)

    def summary(node, _run) -> dict:  # noqa: ANN001
        return node.report()

    return run_node(args, "sequence", build, loop, summary, check)
