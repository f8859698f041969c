"""The controller's CANopen devices on a real virtual bus (or SocketCAN's vcan0, in the QEMU
VM), served by a thread as the node's receive loop serves them: what the CANopen tests
(test_canopen_device, test_canopen_limits, test_canopen_conformance) talk to, each through its
own second connection (`second_bus`)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import can

from lvvactl.controller import device
from lvvactl.controller.device import CanopenSide
from lvvactl.controller.node import ControllerNode
from lvvactl.hil import assemble
from lvvactl.hil.scenario import load_scenario


def controller_with_devices(channel: str, scenario: str = "exhaust-1khz",
                            interface: str = "virtual", enabled: bool = False
                            ) -> tuple[ControllerNode, CanopenSide, device.Heartbeats]:
    """A real-time controller node of `scenario` on `channel`, its devices attached (started
    in operation enabled if `enabled`, else switch-on disabled), booted and OPERATIONAL; not
    served (the caller hands it its frames)."""
    setups = assemble.setups_for(load_scenario(scenario))
    node = assemble.controller_node(can.Bus(interface=interface, channel=channel), setups,
                                    lockstep=False, own_process=True)
    node.watch = assemble.peer_watch(setups, 1.0)
    # every compiled path loaded first, as the controller's process does: on a cold numba
    # cache a fault the serving thread latched (a CSP jump, at a SYNC) compiled for seconds
    # there while the test's own ticks ran on, and its check failed (2 runs of 2 after an
    # edit of cascade.py)
    node.warm_up()
    co = device.attach(node, enabled=enabled)
    producer = co.producer()
    producer.boot()
    producer.operational()
    return node, co, producer


@contextmanager
def served_controller(channel: str, scenario: str = "exhaust-1khz", interface: str = "virtual"
                      ) -> Iterator[tuple[ControllerNode, CanopenSide]]:
    """A real-time controller node of `scenario` on `channel` of `interface` (a virtual
    channel of its own, or socketcan's vcan0), its devices started in switch-on disabled,
    booted and OPERATIONAL, served until the block ends."""
    node, co, producer = controller_with_devices(channel, scenario, interface, enabled=False)
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            msg = node.rx.recv(0.0005)
            if msg is not None:
                node.handle(msg)
            producer.tick(time.perf_counter())

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        yield node, co
    finally:
        stop.set()
        th.join(2)
        node.bus.shutdown()  # a kernel socket on vcan0 is closed, not left to the collector


def second_bus(interface: str, channel: str) -> can.BusABC:
    """A second connection to the served node's bus: a conformance tester's own socket."""
    return can.Bus(interface=interface, channel=channel)
