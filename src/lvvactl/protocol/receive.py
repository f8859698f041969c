"""Receive from a `can.Bus` so that no datagram can kill a node.

An interface raises `can.CanOperationError` when it cannot turn what arrived into a frame
(udp_multicast: a datagram that is not a msgpack'd `can.Message`, an 11-bit id above 0x7FF,
9 data bytes on a classic frame, ...). The datagram is gone by then, so the right reaction is
to count it and read on. An error caused by the link itself (an `OSError` underneath: the
socket closed, the interface went down) is no bad frame: it ends the node as `BusFailure`,
with one line.

The receiver also knows how far the node has heard: `heard` is the latest moment (on
`time.perf_counter`) up to which everything that reached the interface has been read. A node
that was held (the scheduler, its own start-up work, a collection) wakes to a backlog, and a
peer's heartbeat in it is not yet read: silence is judged only up to `heard`
(protocol/nmt.py), never over time the node itself was deaf. Where the interface stamps
arrivals on the wall clock (virtual, udp_multicast, socketcan) a frame read says when it
arrived; an empty read says everything has been read.

`Gate` is the one place a node takes a frame: for each id it listens to, the length a frame
must have and the handler that takes it; every frame lands in exactly one counter.

>>> import can
>>> from lvvactl.protocol.counters import FrameCounters
>>> with can.Bus(interface="virtual", channel="doc-rx") as bus:
...     Receiver(bus, FrameCounters()).recv(0) is None
True
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Set
from dataclasses import dataclass

import can

from lvvactl.errors import FaultError
from lvvactl.own_time import CallRing, WorkLog, stamp
from lvvactl.protocol.counters import FrameCounters, kind_problem

# interfaces whose receive stamp is the arrival on the wall clock (time.time()): the virtual
# bus stamps at send (unless told to keep the sender's), udp_multicast and socketcan in the
# kernel as the datagram or frame arrives
WALL_STAMPED = frozenset({"VirtualBus", "UdpMulticastBus", "SocketcanBus"})
MAX_AGE_S = 60.0  # a stamp older than this is no arrival time this node can use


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
        self.stamped = _class_named(bus, WALL_STAMPED) and not getattr(
            bus, "preserve_timestamps", False)
        self.heard = time.perf_counter()  # everything that arrived before this has been read
        # a loop that times its own answers (the controller) keeps its calls here: where a
        # frame's own time starts (lvvactl.own_time)
        self.calls: CallRing | None = None
        # a loop that times all its work (real time: the controller and the plant) keeps
        # here every stretch between two waits: whatever it did outside a wait, anywhere in
        # its loop, is its own (a stall between answers, or while it waits for a command,
        # was invisible to the answer's and the tick's stretches: issue 23)
        self.gaps: WorkLog | None = None
        self._resumed: tuple[float, float, int] | None = None

    def recv(self, timeout: float | None = 0.0) -> can.Message | None:
        if self.calls is None and self.gaps is None:
            return self._recv(timeout)
        called = self.wait_begins()
        msg = self._recv(timeout)
        returned = self.wait_ends()
        read = getattr(self.bus, "read_at", None)
        if msg is not None and read is not None and read[0] >= called[0]:
            # the bus stamps the moment its datagram was read (hil/bus.py): the wait ended
            # there, the rest of the read is the loop's own
            returned = self._resumed = read
        if self.calls is not None:
            self.calls.add(called[0], returned, called[1])
        return msg

    def wait_begins(self) -> tuple[float, float, int]:
        """A wait of the loop's starts now (a read, or a sleep until a deadline): the stretch
        of work since the last wait ended is logged in `gaps`. Returns the stamp."""
        now = stamp()
        if self.gaps is not None and self._resumed is not None:
            self.gaps.add(self._resumed, now)
        self._resumed = None
        return now

    def wait_ends(self) -> tuple[float, float, int]:
        """The loop's wait is over: its work starts again now. Returns the stamp."""
        self._resumed = stamp()
        return self._resumed

    def time_gaps(self, slow_s: float) -> WorkLog:
        """Log every stretch between waits from the next wait on (those of `slow_s` or
        more, or that blocked, kept with their spans)."""
        self.gaps = WorkLog(slow_s)
        self._resumed = None
        return self.gaps

    def _recv(self, timeout: float | None) -> can.Message | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        left = timeout
        while True:
            try:
                msg = self.bus.recv(left)
            except can.CanOperationError as exc:
                if link_failure(exc):
                    raise BusFailure(f"bus {self.bus.channel_info}: {exc}") from exc
                self.counters.received += 1
                self.counters.undecodable += 1
            else:
                self.heard = max(self.heard, time.perf_counter() if msg is None
                                 else self.arrival(msg))
                return msg
            if deadline is not None:
                left = max(0.0, deadline - time.monotonic())

    def arrival(self, msg: can.Message) -> float:
        """When `msg` arrived, on time.perf_counter: its stamp where the interface stamps
        arrivals on the wall clock, else now (it was read now)."""
        now = time.perf_counter()
        if not self.stamped:
            return now
        age = time.time() - msg.timestamp
        return now - age if 0.0 <= age <= MAX_AGE_S else now


def echoes_own(bus: can.BusABC) -> bool:
    """True if `bus` hands back the frames it sent: udp_multicast does (multicast loop), the
    virtual bus only with receive_own_messages, socketcan not by default."""
    return _class_named(bus, {"UdpMulticastBus"}) or bool(
        getattr(bus, "receive_own_messages", False))


def _class_named(bus: can.BusABC, names: Set[str]) -> bool:
    """Whether the bus is (a subclass of) one of python-can's classes named `names`."""
    return any(cls.__name__ in names for cls in type(bus).__mro__)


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
        # frames sent whose echo never came while a later one's did: the interface delivers
        # a sender's datagrams in order, so they were not on the bus, unless this socket's
        # own receive queue dropped their echo (its kernel drop count says which)
        self.unechoed = 0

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
        try:  # an echo after frames whose echo did not come: still ours
            k = self._pending.index(key)
        except ValueError:
            return True
        for _ in range(k):  # sent before it and never seen: not on the bus (or its echo lost)
            self._pending.popleft()
            self.unechoed += 1
        self._pending.popleft()
        return False


@dataclass(frozen=True)
class Listen:
    """An id a node listens to: the data length its frames must have (None: the handler
    checks, e.g. a heartbeat's), and the handler, which counts the frame exactly once
    (accepted, ignored or a rejection) and returns what the node counts (commands, triggers
    sent)."""

    length: int | None
    take: Callable[[can.Message], int]


class Gate:
    """The one place a node takes each frame: received counted, then the kind (a classic data
    frame, standard id), the id (one listened to, else `other`: the node's own ids, ids for
    someone else, unknown ones) and the length are checked before the handler sees it; the
    handler checks the content (range, reserved bits, sender, state) and counts the outcome.
    So `received == accepted + ignored + rejected` holds whatever arrives, and no handler
    sees a frame it does not expect (a 0-byte SDO request, a 3-byte EMCY)."""

    def __init__(self, counters: FrameCounters, other: Callable[[can.Message], int]) -> None:
        self.counters = counters
        self.other = other
        self.table: dict[int, Listen] = {}

    def listen(self, ids: Iterable[int], length: int | None,
               take: Callable[[can.Message], int]) -> None:
        for fid in ids:
            self.table[fid] = Listen(length, take)

    def take(self, msg: can.Message) -> int:
        c = self.counters
        c.received += 1
        reason = kind_problem(msg)
        if reason is not None:
            c.reject(reason)
            return 0
        entry = self.table.get(msg.arbitration_id)
        if entry is None:
            return self.other(msg)
        if entry.length is not None and len(msg.data) != entry.length:
            c.reject("wrong_length")
            return 0
        return entry.take(msg)


def other_frame(msg: can.Message, counters: FrameCounters, own: OwnFrames, known: Set[int],
                foreign: Callable[[int], None]) -> int:
    """A frame on an id a node does not listen to: on one of its own ids from another sender
    (`wrong_sender`, and `foreign(id)`: lockstep ends there), its own echo or a frame for
    someone else (`ignored`), or an id no one on this bus uses (`unknown_id`)."""
    fid = msg.arbitration_id
    if own.foreign(msg):
        counters.wrong_sender += 1
        foreign(fid)
    elif fid in own.ids or fid in known:
        counters.ignored += 1
    else:
        counters.reject("unknown_id")
    return 0
