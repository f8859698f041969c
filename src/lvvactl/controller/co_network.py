"""A canopen Network on a node's own bus and loop: no Notifier, no python-can threads.

canopen sends through `Network.send_message` (here: the node's `send`, so its own-id check
knows every frame) and asks for periodic frames through `send_periodic` (the heartbeat);
those are kept here and sent by `serve(now)` from the node's loop, never by a python-can
cyclic-send thread (whose frames the node's own-id check would not know). Reception is the
node's: it hands the CANopen frames to `notify`.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import canopen


class _Periodic:
    """A periodic frame canopen asked for (`send_periodic`), sent from the node's loop."""

    def __init__(self, msg: can.Message, period: float, now: float) -> None:
        self.msg = msg
        self.period = period
        self.due = now + period  # not at once: the boot-up must be seen first (pitfall b)
        self.stopped = False

    def modify_data(self, msg: can.Message) -> None:
        self.msg = msg

    def stop(self) -> None:
        self.stopped = True


class _PeriodicBus:
    """What PeriodicMessageTask needs of a bus: `send_periodic`, served by the network."""

    def __init__(self, network: NodeNetwork) -> None:
        self.network = network

    def send_periodic(self, msg: can.Message, period: float) -> _Periodic:
        task = _Periodic(msg, period, time.perf_counter())
        self.network.periodic.append(task)
        return task


class NodeNetwork(canopen.Network):
    """A canopen Network that sends through the node and is fed by the node's loop."""

    def __init__(self, send: Callable[[can.Message], None], bus: can.BusABC) -> None:
        super().__init__(bus)
        self._send = send
        self.periodic: list[_Periodic] = []

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._send(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False,
                               is_remote_frame=remote))

    def send_periodic(self, can_id: int, data: bytes, period: float,  # type: ignore[override]
                      remote: bool = False) -> canopen.network.PeriodicMessageTask:
        return canopen.network.PeriodicMessageTask(can_id, data, period, _PeriodicBus(self),
                                                   remote)

    def serve(self, now: float) -> None:
        for task in list(self.periodic):
            if task.stopped:
                self.periodic.remove(task)
            elif now >= task.due:
                task.due = max(task.due + task.period, now)
                self._send(task.msg)
