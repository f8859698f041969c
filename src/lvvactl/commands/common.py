"""Options the bus commands share, and the small helpers behind them."""

from __future__ import annotations

import argparse
import json
import sys

BUS_HELP = ("bus: virtual[:channel] (in-process), udp_multicast[:group] (processes on one "
            "host), socketcan[:vcan0] (Linux), or any python-can interface[:channel][,k=v...]")


def add_bus_args(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    p.add_argument("--bus", default="virtual", help=BUS_HELP + " (default: virtual)")
    if scenario:
        p.add_argument("--scenario", default="leg-10hz",
                       help="scenario naming the valves, plants and gains (default: leg-10hz)")
    p.add_argument("--realtime", action="store_true",
                   help="wall-clock pacing instead of lockstep (virtual time)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def emit(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=2, default=str))
        return
    for k, v in summary.items():
        print(f"{k}: {v}")
