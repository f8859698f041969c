"""`lvvactl plant`: the emulated drives and valves of a scenario as a bus node."""

from __future__ import annotations

import argparse

from lvvactl.commands import ranges
from lvvactl.commands.checks import TRACE_SUFFIXES, writable_file
from lvvactl.commands.common import add_bundle_arg, add_bus_args, add_number, run_node, say

# hil/drive_guard.py's COMMAND_WATCHDOG_S, written out so that building the parser loads no
# compiled code (tests/hil/test_drive_guard.py holds them equal)
COMMAND_WATCHDOG_S = 0.002


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plant", help="run the emulated drives of a scenario on a bus",
                       description="Host every drive of the scenario on one bus: publish "
                       "feedback, take current commands, advance the emulator. Lockstep by "
                       "default (waits for every command); --realtime keeps the wall clock.")
    add_bus_args(p)
    add_bundle_arg(p, "the plant takes each drive's Cp, Ci (give the controller and the "
                   "sequencer the same bundles)")
    add_number(p, "--duration", ranges.DURATION, "simulated seconds (default: the "
               "scenario's)", default=None, metavar="S")
    p.add_argument("--trace", type=writable_file(TRACE_SUFFIXES), default=None,
                   help="write the trace (.npz or .csv), also when the run ends on an error")
    add_number(p, "--record-every", ranges.RECORD_EVERY, "keep one current-loop period in N "
               "in the trace (default: 1)", default=1, metavar="N")
    p.add_argument("--no-sequencer", action="store_true",
                   help="do not wait for a sequencer's heartbeat before starting")
    add_number(p, "--wait", ranges.WAIT, "seconds to wait for the other nodes (default: 30)",
               default=30.0, metavar="S")
    add_number(p, "--command-watchdog", ranges.COMMAND_WATCHDOG, "real time: a drive whose "
               "commands stop this long takes its valve to the seat itself (its safe close), "
               "faulted until a fault reset once seated; never for a valve at rest on its seat, "
               "where holding the last command is safe (default: "
               f"{COMMAND_WATCHDOG_S:g}; at least two control ticks)",
               default=COMMAND_WATCHDOG_S, metavar="S")
    p.set_defaults(func=run)


MISSED_SAY = 0.01  # a share of missed commands worth a line on stderr


def run(args: argparse.Namespace) -> int:
    from lvvactl.commands.checks import MAX_TRACE_BYTES, check_output_file, trace_bytes, writing
    from lvvactl.errors import ConfigError
    from lvvactl.hil import assemble
    from lvvactl.hil.node_loops import rss_mb, run_plant, wait_for_nodes
    from lvvactl.hil.sequencer import SYNC_EVERY_TICKS
    from lvvactl.hil.trace import CHANNELS, save_traces
    from lvvactl.plant import model
    from lvvactl.protocol import frames, nmt

    def check(sc, setups) -> None:  # noqa: ANN001
        tb = setups[0].timebase
        n_ticks = tb.ticks(args.duration or sc.duration_s)
        if n_ticks < 1:
            raise ConfigError("--duration", f"{args.duration:g} s is less than one control "
                              f"period ({tb.control_dt_s:g} s)")
        if args.command_watchdog < 2 * tb.control_dt_s:
            raise ConfigError("--command-watchdog", f"{args.command_watchdog:g} s is less than "
                              f"two control ticks ({2 * tb.control_dt_s:g} s): the drive would "
                              "close its valve at every late command")
        if args.trace:
            size = trace_bytes(n_ticks, tb.periods_per_tick, args.record_every, len(CHANNELS),
                               len(setups))
            if size > MAX_TRACE_BYTES:
                need = -(-args.record_every * size // MAX_TRACE_BYTES)
                raise ConfigError("--trace", f"the trace would take {size / 2**30:.1f} GiB "
                                  f"(limit {MAX_TRACE_BYTES / 2**30:g}); give "
                                  f"--record-every {need} or more, or a shorter --duration")
            if n_ticks * tb.periods_per_tick < 2 * args.record_every:
                raise ConfigError("--record-every", f"{args.record_every} keeps fewer than two "
                                  f"of the run's {n_ticks * tb.periods_per_tick} current-loop "
                                  "periods: no trace")
            # a .csv takes about three times the memory's 8 bytes a value
            factor = 3 if args.trace.suffix.lower() == ".csv" else 1
            check_output_file(args.trace, "--trace", factor * size)

    def build(bus, sc, setups):  # noqa: ANN001, ANN202
        _, warning = assemble.budget_warning(setups, bus=args.bus)
        if warning:
            say(f"lvvactl plant: {warning}")
        n_ticks = setups[0].timebase.ticks(args.duration or sc.duration_s)
        node = assemble.plant_node(bus, setups, n_ticks, args.record_every if args.trace else 0,
                                   lockstep=not args.realtime,
                                   command_watchdog_s=args.command_watchdog)
        node.watch = assemble.peer_watch(setups, args.peer_timeout, not args.no_sequencer)
        node.warm_up()
        return node

    def loop(node, stop, setups):  # noqa: ANN001, ANN202
        tb = setups[0].timebase
        wait = [frames.controller_node_id(s.valve.node) for s in setups]
        if not args.no_sequencer:
            wait.append(frames.SEQUENCER_NODE_ID)
        say(f"lvvactl plant: {len(setups)} drive(s) on {args.bus}; waiting for node(s) "
            + ", ".join(f"0x{n:02X}" for n in wait))
        producer = nmt.Producer(node.send, [frames.drive_id(n) for n in node.drives])
        producer.boot()
        wait_for_nodes(node, producer, wait, args.wait, stop=stop)
        mode = "real time" if args.realtime else "lockstep"
        return run_plant(node, node.n_ticks, tb.control_dt_s, not args.realtime, stop,
                         producer, args.peer_timeout,
                         progress=lambda k: say(f"  t = {k * tb.control_dt_s:.2f} s"),
                         rt_priority=args.rt_priority,
                         started=lambda: say(f"lvvactl plant: running "
                                             f"{node.n_ticks * tb.control_dt_s:g} s ({mode})"))

    def summary(node, run) -> dict:  # noqa: ANN001
        dt = next(iter(node.drives.values())).setup.timebase.control_dt_s
        out = {"ticks": node.tick, "simulated_s": node.tick * dt,
               "counters": node.counters.as_dict(),
               "missed_command_ticks": node.missed_ticks,
               "late_command_ticks": node.late_ticks,
               "finite": all(d.finite() for d in node.drives.values()),
               "openings": {d.setup.valve.name: d.openings for d in node.drives.values()},
               "lift_max_m": {d.setup.valve.name: d.lift_max_m for d in node.drives.values()},
               "seatings": {d.setup.valve.name: int(d.state[2][model.SEATINGS])
                            for d in node.drives.values()},
               "drive_guard": {d.setup.valve.name: d.guard.report()
                               for d in node.drives.values()},
               "rss_start_MB": node.rss_start, "rss_end_MB": rss_mb()}
        missed = node.counters.as_dict().get("missed", 0)
        trips = sum(d.guard.trip_count for d in node.drives.values())
        if node.tick and (missed > MISSED_SAY * node.tick * len(node.drives) or trips):
            # a run whose loop was gone for much of it is not a clean run: said, not only
            # counted (the outside attack: 2117 of 2500 commands missed, exit 0, nothing said)
            say(f"lvvactl plant: note: {missed} of {node.tick * len(node.drives)} commands "
                f"missed, the drive took the valve {trips} time(s) (drive_guard in the report)")
        if node.sync_block is not None:  # a lockstep sequencer paced the run
            out["paced"] = {"waits": node.paced_waits, "wait_s": node.paced_wait_s,
                            "last_sync_tick": node.sync_block * SYNC_EVERY_TICKS}
        if args.trace:
            traces = {d.setup.valve.name: d.trace() for d in node.drives.values()}
            with writing(args.trace):
                out["trace"] = str(save_traces(traces, args.trace))
        return out

    return run_node(args, "plant", build, loop, summary, check)

