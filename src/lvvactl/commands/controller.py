"""`lvvactl controller`: the ACJ-055-18-style controllers of a scenario as a bus node."""

from __future__ import annotations

import argparse

from lvvactl.commands import ranges
from lvvactl.commands.checks import path_arg
from lvvactl.commands.common import (
    add_bundle_arg,
    add_bus_args,
    add_number,
    add_rejoin_arg,
    run_node,
    say,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("controller", help="run the valve controllers of a scenario on a bus",
                       description="Answer each drive's feedback with a current command, play "
                       "LEG triggers, send status and heartbeats. Stops when the plant stops, "
                       "when it has been silent for --rejoin-wait, or when none is heard within "
                       "--wait.")
    add_bus_args(p)
    add_rejoin_arg(p)
    add_bundle_arg(p, "the controller takes the gains (give the plant and the sequencer the "
                   "same bundles)")
    add_number(p, "--wait", ranges.PLANT_WAIT, "end with an error (exit 1) when no plant has "
               "been heard this long after the start (default: 120; a plant's first start "
               "compiles its kernels, about a minute on a fresh clone)", default=None,
               metavar="S")
    p.add_argument("--eds", type=path_arg, default=None, metavar="FILE",
                   help="the object dictionary to serve (default: the shipped acj055.eds); "
                   "one that does not match the firmware's objects is refused at start")
    p.add_argument("--cia402-start", choices=("enabled", "disabled"), default="enabled",
                   help="CiA 402 state at start: 'enabled' (operation enabled, LEG-trigger "
                   "mode -1: what lvvactl's sequencer expects) or 'disabled' (switch-on "
                   "disabled, for a CANopen master to walk; default: enabled)")
    p.add_argument("--spin", action="store_true",
                   help="real time: poll the bus without sleeping (lower latency, one core)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lvvactl.controller import device, faults
    from lvvactl.hil import assemble
    from lvvactl.hil.node_loops import run_controller
    from lvvactl.protocol import frames, nmt

    def check(sc, setups) -> None:  # noqa: ANN001
        from lvvactl.controller import od_check

        for s in setups:  # the EDS against the firmware's objects: one line naming the object
            od_check.load(frames.controller_node_id(s.valve.node), args.eds)

    def build(bus, sc, setups):  # noqa: ANN001, ANN202
        say(f"lvvactl controller: {len(setups)} valve(s) on {args.bus}")
        node = assemble.controller_node(bus, setups, lockstep=not args.realtime,
                                        own_process=True)
        node.watch = assemble.peer_watch(setups, args.peer_timeout)
        device.attach(node, args.eds, enabled=args.cia402_start == "enabled")
        return node

    def loop(node, stop, setups):  # noqa: ANN001, ANN202
        nodes = [s.valve.node for s in setups]
        producer = node.co.producer()  # the devices' NMT slaves (controller/device.py)
        return run_controller(node, stop, producer, [frames.drive_id(n) for n in nodes],
                              spin=args.spin,
                              peer_timeout_s=args.peer_timeout, rt_priority=args.rt_priority,
                              rejoin_wait_s=args.rejoin_wait,
                              wait_s=nmt.PLANT_WAIT_S if args.wait is None else args.wait)

    def summary(node, _run) -> dict:  # noqa: ANN001
        return {"counters": node.counters.as_dict(),
                "faults": {n: v.flags for n, v in node.valves.items()},
                "fault_names": {n: faults.describe(v.flags) for n, v in node.valves.items()},
                "modes": {n: frames.ControllerState(v.mode).name for n, v in node.valves.items()},
                "faults_latched": {n: v.faults for n, v in node.valves.items()},
                "faults_latched_at_s": {n: v.fault_at for n, v in node.valves.items()},
                "resets": {n: v.resets for n, v in node.valves.items()},
                # its answers on its own clock (real time; lvvactl.own_time, hil/stalls.py)
                "own_time": {"answers": node.answers.as_dict() if node.answers else None,
                             "gaps": node.rx.gaps.as_dict() if node.rx.gaps else None,
                             # frames it sent that never came back from the bus, and its
                             # socket's own receive drops (which can explain them)
                             "unechoed": node.own.unechoed,
                             "socket_drops": node.socket_drops,
                             "unanswered": node.unanswered,
                             "unanswered_at": node.unanswered_at,
                             "commands_sent": node.commands_sent},
                "refused_triggers": {n: v.refused_triggers for n, v in node.valves.items()},
                "canopen": {n: {"cia402_state": d.machine.state.name,
                                "nmt_state": d.local.nmt.state, "emcy_sent": d.emcys,
                                "mode": d.mode} for n, d in node.co.devices.items()}
                | {"nmt_frames": node.co.nmt_frames, "nmt_ignored": node.co.nmt_ignored,
                   "sdo_refused": node.co.sdo_refused}}

    return run_node(args, "controller", build, loop, summary, check)

