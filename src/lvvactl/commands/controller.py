"""`lvvactl controller`: the ACJ-055-18-style controllers of a scenario as a bus node."""

from __future__ import annotations

import argparse

from lvvactl.commands.common import add_bus_args, run_node, say


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("controller", help="run the valve controllers of a scenario on a bus",
                       description="Answer each drive's feedback with a current command, play "
                       "LEG triggers, send status and heartbeats. Stops when the plant stops.")
    add_bus_args(p)
    p.add_argument("--spin", action="store_true",
                   help="real time: poll the bus without sleeping (lower latency, one core)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lvvactl.controller import faults
    from lvvactl.hil import assemble
    from lvvactl.hil.node_loops import run_controller
    from lvvactl.protocol import frames, nmt

    def build(bus, sc, setups):  # noqa: ANN001, ANN202
        say(f"lvvactl controller: {len(setups)} valve(s) on {args.bus}")
        node = assemble.controller_node(bus, setups, lockstep=not args.realtime,
                                        own_process=True)
        node.watch = assemble.peer_watch(setups, args.peer_timeout)
        return node

    def loop(node, stop, setups):  # noqa: ANN001, ANN202
        nodes = [s.valve.node for s in setups]
        producer = nmt.Producer(node.send, [frames.controller_node_id(n) for n in nodes])
        return run_controller(node, stop, producer, nodes, spin=args.spin,
                              peer_timeout_s=args.peer_timeout, rt_priority=args.rt_priority)

    def summary(node, _run) -> dict:  # noqa: ANN001
        return {"counters": node.counters.as_dict(),
                "faults": {n: v.flags for n, v in node.valves.items()},
                "fault_names": {n: faults.describe(v.flags) for n, v in node.valves.items()},
                "modes": {n: frames.ControllerState(v.mode).name for n, v in node.valves.items()},
                "faults_latched": {n: v.faults for n, v in node.valves.items()},
                "resets": {n: v.resets for n, v in node.valves.items()},
                "refused_triggers": {n: v.refused_triggers for n, v in node.valves.items()}}

    return run_node(args, "controller", build, loop, summary)
