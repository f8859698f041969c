"""Receive from a `can.Bus` so that no datagram can kill a node.

An interface raises `can.CanOperationError` when it cannot turn what arrived into a frame
(udp_multicast: a datagram that is not a msgpack'd `can.Message`, an 11-bit id above 0x7FF,
9 data bytes on a classic frame, ...). The datagram is gone by then, so the right reaction is
to count it and read on. An error caused by the link itself (an `OSError` underneath: the
socket closed, the interface went down) is no bad frame: it ends the node as `BusFailure`,
with one line.

>>> import can
>>> from lvvactl.protocol.counters import FrameCounters
>>> with can.Bus(interface="virtual", channel="doc-rx") as bus:
...     Receiver(bus, FrameCounters()).recv(0) is None
True
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterable

import can

from lvvactl.errors import FaultError
from lvvactl.protocol.counters import FrameCounters


class BusFailure(FaultError):
    """The bus itself failed (not one bad frame): the node cannot go on."""


def link_failure(exc: can.CanOperationError) -> bool:
    """True if the error comes from the link (an OSError underneath), not from one datagram."""
    cause = exc.__cause__ or exc.__context__
    return isinstance(cause, OSError) or exc.error_code is not None


class Receiver:
    """`recv(timeout)` as `bus.recv`, except that an undecodable datagram is counted in
    `counters.undecodable` (and `received`) and the wait goes on for the next frame."""

    def __init__(self, bus: can.BusABC, counters: FrameCounters) -> None:
        self.bus = bus
        self.counters = counters

    def recv(self, timeout: float | None = 0.0) -> can.Message | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        left = timeout
        while True:
            try:
                return self.bus.recv(left)
            except can.CanOperationError as exc:
                if link_failure(exc):
                    raise BusFailure(f"bus {self.bus.channel_info}: {exc}") from exc
                self.counters.received += 1
                self.counters.undecodable += 1
            if deadline is not None:
                left = max(0.0, deadline - time.monotonic())


def echoes_own(bus: can.BusABC) -> bool:
    """True if `bus` hands back the frames it sent: udp_multicast does (multicast loop), the
    virtual bus only with receive_own_messages, socketcan not by default."""
    name = type(bus).__name__
    return name == "UdpMulticastBus" or bool(getattr(bus, "receive_own_messages", False))


class OwnFrames:
    """Frames on ids only this node may send: its own echo, or another sender's.

    On a real CAN bus two nodes sending one id is a configuration error (or a forgery) that a
    node can only see by listening on its own ids. Where the interface echoes what a node
    sent, the echo is matched against the frames it sent (in order, with a bounded memory);
    anything else on those ids is foreign.
    """

    MEMORY = 4096  # frames sent and not yet seen echoed

    def __init__(self, bus: can.BusABC, ids: Iterable[int]) -> None:
        self.ids = frozenset(ids)
        self.echo = echoes_own(bus)
        self._pending: deque[tuple[int, bytes]] = deque(maxlen=self.MEMORY)

    def sent(self, msg: can.Message) -> None:
        if self.echo:
            self._pending.append((msg.arbitration_id, bytes(msg.data)))

    def foreign(self, msg: can.Message) -> bool:
        """For a received frame on one of `ids`: False if it is our own echo."""
        if msg.arbitration_id not in self.ids:
            return False
        if not self.echo:
            return True
        key = (msg.arbitration_id, bytes(msg.data))
        if self._pending and self._pending[0] == key:
            self._pending.popleft()
            return False
        try:  # an echo out of order (or after a frame lost before it): still ours
            self._pending.remove(key)
        except ValueError:
            return True
        return False
