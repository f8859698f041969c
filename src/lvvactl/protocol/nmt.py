"""Who is on the bus: heartbeats produced and consumed, in one place.

The controller's devices run canopen's NMT slave (lvvactl.controller.device), whose heartbeat
and NMT state these peers read like any other; the plant's drives and the sequencer produce
theirs here. What it does:
- `parse`: a heartbeat is accepted only as a classic data frame on 0x701..0x77F with one byte
  holding a defined NMT state; anything else on those ids is rejected with a reason.
- `Producer`: each node's heartbeat every `HEARTBEAT_PERIOD_S` of wall time: boot-up first,
  pre-operational while it gets ready, operational once it is; so a node that (re)starts
  finds its peers within a period, and no one starts a run with a peer not yet ready.
- `PeerWatch`: the consumer side: which expected peers were seen, which went silent for
  longer than `timeout_s`, which said STOPPED or booted again. Heartbeats from ids that are
  not expected peers are ignored (a node decides only on its peers' states).

>>> from lvvactl.protocol import frames
>>> parse(frames.encode_heartbeat(0x12, frames.NmtState.STOPPED))
(18, <NmtState.STOPPED: 4>)
>>> parse(can.Message(arbitration_id=0x712, data=b"\\x04\\x00", is_extended_id=False))
'wrong_length'
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import can

from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.enums import BASE_ID, FrameKind, NmtState, heartbeat_node
from lvvactl.protocol.receive import OwnFrames

HEARTBEAT_PERIOD_S = 0.1  # producer heartbeat time (CANopen object 0x1017), assumed
PEER_TIMEOUT_S = 1.0  # consumer heartbeat time: a peer silent this long is gone
_STATES = frozenset(int(s) for s in NmtState)


def is_heartbeat_id(frame_id: int) -> bool:
    return heartbeat_node(frame_id) is not None


def parse(msg: can.Message) -> tuple[int, NmtState] | str:
    """(node id, state) of a well-formed heartbeat, or why it is not one (a rejection reason
    of `lvvactl.protocol.counters`)."""
    node = heartbeat_node(msg.arbitration_id)
    if msg.is_error_frame:
        return "error_frame"
    if msg.is_remote_frame:
        return "remote_frame"
    if msg.is_extended_id:
        return "extended_id"
    if msg.is_fd:
        return "fd_frame"
    if node is None:
        return "unknown_id"
    if len(msg.data) != 1:
        return "wrong_length"
    if msg.data[0] not in _STATES:
        return "out_of_range"
    return node, NmtState(msg.data[0])


def heartbeat(node_id: int, state: NmtState) -> can.Message:
    """A heartbeat frame (the DBC's HEARTBEAT_* layout: one byte, the NMT state)."""
    return can.Message(arbitration_id=BASE_ID[FrameKind.HEARTBEAT] + node_id,
                       data=bytes([int(state)]), is_extended_id=False)


class Producer:
    """Send the heartbeats of `node_ids` every `period_s` (wall time), through `send`."""

    def __init__(self, send: Callable[[can.Message], None], node_ids: Iterable[int],
                 period_s: float = HEARTBEAT_PERIOD_S) -> None:
        self.send = send
        self.node_ids = tuple(node_ids)
        self.period_s = period_s
        self.state = NmtState.BOOT_UP
        self._next = 0.0

    def boot(self) -> None:
        """The boot-up heartbeat: peers forget what they knew of our counters. Then
        pre-operational until `operational()`."""
        self._all(NmtState.BOOT_UP)
        self.state = NmtState.PRE_OPERATIONAL
        self._next = time.perf_counter() + self.period_s

    def operational(self) -> None:
        """Ready: say so at once (a peer waiting for us starts on it)."""
        self.state = NmtState.OPERATIONAL
        self._all(self.state)
        self._next = time.perf_counter() + self.period_s

    def tick(self, now: float) -> None:
        if now >= self._next:
            self._all(self.state)
            self._next = now + self.period_s

    def stop(self) -> None:
        """STOPPED: a plant ends the run with it, and its peers stop too."""
        self.state = NmtState.STOPPED
        self._all(NmtState.STOPPED)

    def _all(self, state: NmtState) -> None:
        for n in self.node_ids:
            self.send(heartbeat(n, state))


@dataclass
class PeerWatch:
    """Heartbeat consumer for the expected peers {node id: name}."""

    peers: Mapping[int, str]
    timeout_s: float = PEER_TIMEOUT_S
    last: dict[int, float] = field(default_factory=dict)  # wall time of the last heartbeat
    states: dict[int, NmtState] = field(default_factory=dict)
    booted: list[int] = field(default_factory=list)  # boot-ups not yet acted on
    stopped_by: int | None = None  # the first peer that said STOPPED
    restarts: int = 0  # boot-ups of peers already seen

    def on_heartbeat(self, node: int, state: NmtState, now: float | None = None) -> bool:
        """Note a well-formed heartbeat; False if `node` is not an expected peer."""
        if node not in self.peers:
            return False
        now = time.perf_counter() if now is None else now
        if state is NmtState.BOOT_UP:
            if node in self.last:
                self.restarts += 1
            self.booted.append(node)
        if state is NmtState.STOPPED and self.stopped_by is None:
            self.stopped_by = node
        self.last[node] = now
        self.states[node] = state
        return True

    def missing(self, among: Iterable[int] | None = None) -> list[int]:
        """Peers (of `among`) never heard from."""
        return sorted(n for n in (self.peers if among is None else among) if n not in self.last)

    def not_ready(self, among: Iterable[int] | None = None) -> list[int]:
        """Peers (of `among`) not heard to be operational."""
        return sorted(n for n in (self.peers if among is None else among)
                      if self.states.get(n) is not NmtState.OPERATIONAL)

    def silent(self, now: float | None = None) -> tuple[int, float] | None:
        """The peer silent longest beyond the timeout (node id, seconds), or None. Only peers
        heard from count: a peer that never came is `missing`."""
        now = time.perf_counter() if now is None else now
        worst = max(((now - t, n) for n, t in self.last.items()
                     if self.states.get(n) is not NmtState.STOPPED), default=None)
        if worst is None or worst[0] <= self.timeout_s:
            return None
        return worst[1], worst[0]

    def name(self, node: int) -> str:
        return f"{self.peers.get(node, 'node')} 0x{node:02X}"


def take(msg: can.Message, counters: FrameCounters, own: OwnFrames,
         watch: PeerWatch | None) -> str:
    """Count a screened frame on a heartbeat id for a node: 'foreign' (on one of the node's
    own ids, sent by someone else: `wrong_sender`), 'echo' (its own), 'rejected', 'peer' (an
    expected peer's, noted in `watch`: accepted) or 'other' (ignored)."""
    if own.foreign(msg):
        counters.wrong_sender += 1
        return "foreign"
    if msg.arbitration_id in own.ids:
        counters.ignored += 1
        return "echo"
    hb = parse(msg)
    if isinstance(hb, str):
        counters.reject(hb)
        return "rejected"
    if watch is not None and watch.on_heartbeat(*hb):
        counters.accepted += 1
        return "peer"
    counters.ignored += 1
    return "other"
