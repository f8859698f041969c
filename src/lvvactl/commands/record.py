"""`lvvactl record`: write everything on a bus to a python-can log (.blf .asc .log .csv)."""

from __future__ import annotations

import argparse
from pathlib import Path

from lvvactl.commands.checks import seconds
from lvvactl.commands.common import BUS_HELP, add_check_arg, bus_settings, emit, say


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record a bus to a log file",
                       description="Record every frame to a python-can log chosen by suffix; "
                       "Ctrl-C or SIGTERM closes the file readable with every frame received "
                       "and prints the summary (exit 0).")
    p.add_argument("log", type=Path, help="output file: .blf, .asc, .log, .csv or .trc "
                   "(optionally .gz)")
    p.add_argument("--bus", default="virtual", type=bus_settings,
                   help=BUS_HELP + " (default: virtual)")
    p.add_argument("--duration", type=seconds(), default=None, metavar="S",
                   help="stop after this many seconds")
    p.add_argument("--json", action="store_true")
    add_check_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lvvactl.hil.bus import open_bus
    from lvvactl.hil.recorder import Recorder, check_log_path

    check_log_path(args.log, write=True)  # before the bus: nothing opened for a bad path
    if args.check:
        say(f"lvvactl record: {args.bus} -> {args.log}: every flag checked; not run (--check)")
        return 0
    with open_bus(args.bus) as bus, Recorder(bus, args.log) as rec:
        rec.install_signal_handlers()
        say(f"lvvactl record: {args.bus} -> {args.log} (Ctrl-C to stop)")
        rec.run(args.duration)
    emit(rec.summary(), args.json)
    return 0
