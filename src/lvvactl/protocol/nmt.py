"""Who is on the bus: heartbeats produced and consumed, in one place.

The controller's devices run canopen's NMT slave (lvvactl.controller.device), whose heartbeat
and NMT state these peers read like any other; the plant's drives and the sequencer produce
theirs here. What it does:
- `parse`: a heartbeat is accepted only as a classic data frame on 0x701..0x77F (a plant's
  drive's, not a CANopen node: 0x781..0x78F, enums.drive_id) with one byte
  holding a defined NMT state; anything else on those ids is rejected with a reason.
- `Producer`: each node's heartbeat every `HEARTBEAT_PERIOD_S` of wall time: boot-up first,
  pre-operational while it gets ready, operational once it is; so a node that (re)starts
  finds its peers within a period, and no one starts a run with a peer not yet ready.
- `PeerWatch`: the consumer side: which expected peers were seen, in which state each is now
  (every peer's, not only the first to say STOPPED), which went silent for longer than
  `timeout_s`, which booted again. Heartbeats from ids that are not expected peers are
  ignored (a node decides only on its peers' states).

Silence is judged only over time the node itself has heard (`heard`, the receiver's: see
protocol/receive.py): a node the machine held (its start-up work, a collection, a stall)
wakes to a backlog in which its peers' heartbeats wait unread, and no peer is silent for
that (8 of 75 lockstep runs under load ended at tick 0 so, the plant blaming a controller
whose heartbeats sat in its socket).

What a STOPPED heartbeat can be trusted for (CAN has no sender authentication): a plant ends
a run with its drives' STOPPED after its last feedback, and sends nothing after it. So a
plant's STOPPED ends a node only once it has stood `STOP_CONFIRM_S` of heard time with
nothing from that plant after it (`ended`): feedback or a heartbeat of another state from
it withdraws the STOPPED (`alive`; counted, a forgery). Not told apart: a forged STOPPED
while the plant is held (or dead) for longer than that.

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
from lvvactl.protocol.enums import (
    BASE_ID,
    DRIVE_OFFSET,
    NODE_ID_MAX,
    VALVE_MAX,
    FrameKind,
    NmtState,
    heartbeat_node,
)
from lvvactl.protocol.receive import OwnFrames

HEARTBEAT_PERIOD_S = 0.1  # producer heartbeat time (CANopen object 0x1017), assumed
PEER_TIMEOUT_S = 1.0  # consumer heartbeat time: a peer silent this long is gone
# real time: how long a silent plant is waited for to rejoin (restarted) before a controller or
# sequencer ends: the sequencer's wait for its nodes at start-up (a new process takes 3-6 s to
# start here, more under load)
REJOIN_WAIT_S = 30.0
# how long a controller waits for its plant to be heard at all before it ends: a plant's first
# start compiles its kernels (63 s on a fresh clone on a busy machine), then waits for its peers
PLANT_WAIT_S = 120.0
# a plant's STOPPED counts once nothing has come from it for this long after it (two of its
# heartbeat periods; its feedback comes every control period)
STOP_CONFIRM_S = 2 * HEARTBEAT_PERIOD_S
# a plant sends its STOPPED while it runs, a heartbeat period at most after its last one: a
# STOPPED on its id after it has been silent this long (not excused) is not its end but
# someone else's word for a plant that died or froze (an outside attacker killed the plant and
# forged its STOPPED 1 s later: controller and sequencer ended with exit 0)
STOP_AFTER_SILENCE_S = 5 * HEARTBEAT_PERIOD_S
REFUTE_EVERY_S = 0.01  # a node answers a forgery of its own heartbeat at most this often
_STATES = frozenset(int(s) for s in NmtState)
_HB = BASE_ID[FrameKind.HEARTBEAT]
# the CANopen heartbeats 0x701..0x77F, and the plant's drives' liveness frames 0x781..0x78F
HEARTBEAT_IDS = (*range(_HB + 1, _HB + NODE_ID_MAX + 1),
                 *range(_HB + DRIVE_OFFSET + 1, _HB + DRIVE_OFFSET + VALVE_MAX + 1))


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

    def refute(self, now: float | None = None) -> bool:
        """Someone else sent a heartbeat on our id: say our true state at once (at most every
        REFUTE_EVERY_S), so that peers do not take a forged STOPPED for our end. True if
        sent."""
        now = time.perf_counter() if now is None else now
        if now < getattr(self, "_refuted_at", -1.0) + REFUTE_EVERY_S:
            return False
        self._refuted_at = now
        self._all(self.state)
        return True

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
    restarts: int = 0  # boot-ups of peers already seen
    stopped_at: dict[int, float] = field(default_factory=dict)  # peers whose word is STOPPED
    withdrawn: int = 0  # STOPPEDs a later sign of life from that peer withdrew
    ends: frozenset[int] = frozenset()  # the peers whose STOPPED ends this node (the plant's)
    # up to when the node has read what arrived (Receiver.heard); None: now
    heard: Callable[[], float] | None = None
    # cumulative seconds of silence the machine excuses (hil.cpu_pressure.excused_s: time the
    # run queue was full counts 1/STRETCH_MAX); None: none, the timeout is wall time
    excused: Callable[[], float] | None = None
    excused_at: dict[int, float] = field(default_factory=dict)  # its reading at `last`

    def on_heartbeat(self, node: int, state: NmtState, now: float | None = None) -> bool:
        """Note a well-formed heartbeat; False if `node` is not an expected peer."""
        if node not in self.peers:
            return False
        now = time.perf_counter() if now is None else now
        if state is NmtState.BOOT_UP:
            if node in self.last:
                self.restarts += 1
            self.booted.append(node)
        if state is NmtState.STOPPED:
            self.stopped_at.setdefault(node, now)
        else:
            self.alive(node)
        self.last[node] = now
        if self.excused is not None:
            self.excused_at[node] = self.excused()
        self.states[node] = state
        return True

    def stops_after_silence(self, node: int, state: NmtState, now: float | None = None
                            ) -> bool:
        """Whether a heartbeat is a STOPPED on a plant's id (`ends`) after the plant has been
        silent for STOP_AFTER_SILENCE_S: the plant cannot have sent it (it says STOPPED while
        it runs). Its silence goes on counting, so the node ends naming it, not with exit 0."""
        return state is NmtState.STOPPED and node in self.ends and node in self.last \
            and self.quiet(node, now) > STOP_AFTER_SILENCE_S

    def alive(self, node: int) -> bool:
        """A sign of life from `node` (its feedback, a heartbeat of another state): a STOPPED
        it said before is withdrawn. True if that was the STOPPED of a peer in `ends`: a
        plant never sends after its STOPPED, so that one was forged."""
        if self.stopped_at.pop(node, None) is None:
            return False
        self.withdrawn += 1
        return node in self.ends

    @property
    def stopped_by(self) -> int | None:
        """The first peer whose word now is STOPPED, or None."""
        return next(iter(self.stopped_at), None)

    def stopping(self, among: Iterable[int]) -> bool:
        """Whether a peer of `among` has said STOPPED (confirmed or not)."""
        return any(n in self.stopped_at for n in among)

    def ended(self, among: Iterable[int], now: float | None = None) -> int | None:
        """A peer of `among` (a plant's drives) whose STOPPED has stood STOP_CONFIRM_S of
        heard time with nothing from it since: the run's end. None while none has."""
        ref = self._heard(now)
        return next((n for n in among if n in self.stopped_at
                     and ref - self.stopped_at[n] >= STOP_CONFIRM_S), None)

    def missing(self, among: Iterable[int] | None = None) -> list[int]:
        """Peers (of `among`) never heard from."""
        return sorted(n for n in (self.peers if among is None else among) if n not in self.last)

    def not_ready(self, among: Iterable[int] | None = None) -> list[int]:
        """Peers (of `among`) not heard to be operational."""
        return sorted(n for n in (self.peers if among is None else among)
                      if self.states.get(n) is not NmtState.OPERATIONAL)

    def quiet(self, node: int, now: float | None = None) -> float:
        """How long `node` has been silent as far as this node has heard (0 if never heard)."""
        if node not in self.last:
            return 0.0
        return max(0.0, self._heard(now) - self.last[node] - self.excused_since(node))

    def excused_since(self, node: int) -> float:
        """The part of the time since `node`'s last heartbeat the machine excuses (its run
        queue full: the peer runnable, not run)."""
        if self.excused is None or node not in self.excused_at:
            return 0.0
        return max(0.0, self.excused() - self.excused_at[node])

    def silent(self, now: float | None = None, among: Iterable[int] | None = None,
               timeout_s: float | None = None) -> tuple[int, float] | None:
        """The peer (of `among`; None: any) silent longest beyond `timeout_s` (None: the
        watch's) as (node id, seconds), or None. Only peers heard from count: a peer that never
        came is `missing`; one that said STOPPED said goodbye. Silence counts only up to what
        this node has heard (`heard`)."""
        among = self.last if among is None else [n for n in among if n in self.last]
        worst = max(((self.quiet(n, now), n) for n in among
                     if self.states.get(n) is not NmtState.STOPPED), default=None)
        if worst is None or worst[0] <= (self.timeout_s if timeout_s is None else timeout_s):
            return None
        return worst[1], worst[0]

    def _heard(self, now: float | None) -> float:
        now = time.perf_counter() if now is None else now
        return now if self.heard is None else min(now, self.heard())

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
    node, state = hb
    if watch is not None and watch.stops_after_silence(node, state):
        counters.reject("conflict")
        return "rejected"
    forged = watch is not None and state is not NmtState.STOPPED and node in watch.ends \
        and node in watch.stopped_at  # a plant's STOPPED, and the plant goes on
    if watch is not None and watch.on_heartbeat(node, state):
        counters.accepted += 1
        counters.refuted += forged
        return "peer"
    counters.ignored += 1
    return "other"
