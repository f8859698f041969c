"""The sequencer node (the LEG's master): plays triggers, and resets faults.

Time is the control tick, read off one drive's feedback frames (their 16-bit seq is the tick;
no SYNC per tick is needed, which saves a frame a tick). Each trigger carries its due tick
(mod 256) as `seq` and is sent ahead of it: `lead` (96) ticks in lockstep, where it takes
effect exactly there; two ticks in real time, where a controller acts on arrival but waits
for a tick named that close (see lvvactl.controller.node), so it lands on its tick unless the
bus is late. Lockstep in its own process, the sequencer paces the plant with SYNC (the
master's frame in CANopen): one every `SYNC_EVERY_TICKS` clock ticks, its counter the tick
over `SYNC_EVERY_TICKS` (mod 256), says every trigger due within the lead of that tick is
out; a lockstep plant publishes no tick more than `PACE_SLACK_TICKS` past it. So a sequencer
the scheduler holds holds the plant too, instead of falling behind its lead (its triggers
late) and behind the clock (its frames dropped), which had ended such runs under load.
Only a well-formed feedback frame of the
clock drive moves the clock; in lockstep it must move by one tick at a time (a jump means a
second sender, and the run ends with `ConflictError` rather than send triggers off their
ticks). In real time the clock is the plant's alone too (protocol/sequence.py TickTracker):
a replay never re-anchors it, a tick further ahead than the time allows or a second,
different frame for one tick is counted `conflict` and not taken. A trigger is never sent
late: one whose tick has passed by the time it would go out (the sequencer was held and reads
a backlog: its clock frames say how long ago they arrived) is skipped and counted
(`late_skipped`), and the sequence goes on at its phase (a burst after a 2 s stop held a
valve open 170 ms out of phase).
Every frame is taken through the node's `gate` (protocol/receive.py).

The sequencer watches the controllers' status frames: a controller in FAULT is reported with
its cause (the fault flags by name) and sent a fault reset (controlword bit 7) with its first
status frame in FAULT, then with the first status frame at least `reset_every` ticks (50 ms)
after the last reset, until it is out of FAULT (status frames come every
assemble.STATUS_EVERY control periods: a reset every 60 ms at 1 kHz, 50 ms at 3 kHz); the LEG
then resumes with the next trigger.
That reset is the stamped control frame (RPDO3), which names its tick. As a CANopen master
(`attach_master`, hil/canopen_master.py) the sequencer also configures the drives by SDO and
walks them to operation enabled before the run, and logs their EMCY.

Triggers come from a scenario (`repeat`: its cycle again and again, for a run of any length)
or from a recorded log (`triggers_from_log`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import can

from lvvactl.controller import faults
from lvvactl.controller.node import RT_LATE_TICKS
from lvvactl.errors import FaultError
from lvvactl.hil.scenario import Scenario
from lvvactl.protocol import frames, nmt
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.fastcodec import layout
from lvvactl.protocol.receive import Gate, OwnFrames, Receiver, other_frame
from lvvactl.protocol.sequence import SeqVerdict, TickTracker

if TYPE_CHECKING:
    from lvvactl.hil.canopen_master import DriveMaster
    from lvvactl.hil.master_identity import MasterIdentity
    from lvvactl.hil.setup import ValveSetup

FK = frames.FrameKind
MOD = frames.COUNTER_MODULO
LEAD_TICKS = 96  # < 128, so a due tick mod 256 is never ambiguous
RT_LEAD_TICKS = 2  # real time: as far ahead as a controller waits for a trigger's tick
SYNC_EVERY_TICKS = 16  # lockstep, own process: the pace the plant keeps to (module docstring)
# how far past the last SYNC's tick a lockstep plant may publish: a trigger then still goes
# out 32 ticks before its tick, and the plant rarely waits for a sequencer that keeps up
PACE_SLACK_TICKS = LEAD_TICKS - 2 * SYNC_EVERY_TICKS
FAULT_LOG_MAX = 1000  # faults kept for the report (all are counted)
NMT_NAMES = {s: s.name for s in frames.NmtState}
CONFLICTS_LOGGED = 10  # real time: the first clock conflicts are logged, all counted
log = logging.getLogger(__name__)


class ConflictError(FaultError):
    """Lockstep: the clock moved other than one tick at a time, or a frame on the sequencer's
    own ids came from someone else."""


@dataclass(frozen=True)
class Trigger:
    tick: int  # the control tick it takes effect at
    node: int
    action: frames.TriggerAction
    lift_m: float
    rise_time_s: float
    hold_s: float
    cycle: int

    def frame(self) -> can.Message:
        return frames.encode_trigger(self.node, self.tick % MOD, self.action, self.lift_m,
                                     self.rise_time_s, self.hold_s, self.cycle % MOD)


def triggers_from_scenario(sc: Scenario, control_dt: float, cycles: int | None = None
                           ) -> Iterator[Trigger]:
    """The scenario's triggers in tick order, for `cycles` cycles (the scenario's by default;
    0: without end)."""
    seq = sc.sequence
    n = seq.cycles if cycles is None else cycles
    one = sorted(((ev, v.node) for v in sc.valves for ev in seq.events if ev.valve == v.name),
                 key=lambda e: (e[0].time_s, e[1]))
    k = 0
    while n == 0 or k < n:
        for ev, node in one:
            t = ev.time_s + k * seq.period_s
            action = frames.TriggerAction.OPEN if ev.action == "open" else \
                frames.TriggerAction.CLOSE
            yield Trigger(round(t / control_dt), node, action, ev.lift_m, ev.rise_time_s,
                          ev.hold_s, k)
        k += 1


@dataclass
class FaultEvent:
    tick: int
    node: int
    flags: int

    def as_dict(self) -> dict:
        return {"tick": self.tick, "node": self.node, "flags": self.flags,
                "causes": faults.describe(self.flags)}


class SequencerNode:
    def __init__(self, bus: can.BusABC, triggers: Callable[[], Iterable[Trigger]],
                 control_dt: float, clock_node: int, lockstep: bool = True,
                 lead_ticks: int = LEAD_TICKS, clock: Callable[[], int] | None = None,
                 nodes: tuple[int, ...] = (), reset_every_s: float = 0.05) -> None:
        """`clock`: the control tick, when the sequencer shares a process and a bus connection
        with the plant (lockstep in one process); without it, time comes off the bus.
        `triggers` makes the sequence afresh (in tick order): a plant that restarts starts
        its ticks over, and the sequence with them. `nodes`: the valves it serves."""
        self.bus = bus
        self.clock = clock
        self.lockstep = lockstep
        self.lead = lead_ticks if lockstep else min(lead_ticks, RT_LEAD_TICKS)
        self.dt = control_dt
        self._make = triggers
        self._source: Iterator[Trigger] = iter(triggers())
        self._next: Trigger | None = next(self._source, None)
        self._rejoin = True  # align the sequence with the first clock tick seen
        self._restart = False
        self.sent = 0
        self.skipped = 0
        self.tick = -1
        self.counters = FrameCounters()
        self.rx = Receiver(bus, self.counters)
        self._clock_node = clock_node
        self._clock_id = frames.frame_id(FK.FEEDBACK, clock_node)
        self._clock = layout(FK.FEEDBACK, clock_node)
        self.clock_stream = TickTracker(modulo=frames.TICK_MODULO,
                                period_s=None if lockstep else control_dt)
        self._clock_data = b""  # the clock frame last taken (a repeat must be identical)
        self.late_skipped = 0  # triggers not sent: their tick had passed (a backlog)
        self.nodes = tuple(nodes)
        self._status = {frames.frame_id(FK.STATUS, n): n for n in self.nodes}
        self.reset_every = max(1, round(reset_every_s / control_dt))
        self.in_fault: dict[int, int] = {}  # node -> tick of its last reset sent
        self.fault_events: list[FaultEvent] = []
        self._fault_count: dict[int, int] = {}  # node -> its last fault counter seen
        self.faults_seen = 0
        self.resets_sent = 0
        self.recoveries = 0
        self.watch: nmt.PeerWatch | None = None  # the node's heartbeat consumer, if any
        own = [frames.frame_id(k, n) for n in self.nodes for k in (FK.TRIGGER, FK.CONTROL)]
        self.own = OwnFrames(bus, [*own, frames.frame_id(FK.HEARTBEAT,
                                                         frames.SEQUENCER_NODE_ID)])
        self.master: DriveMaster | None = None  # the CANopen master side, once attached
        self.identity: MasterIdentity | None = None  # its SDO server, once served
        self._master_ids: frozenset[int] = frozenset()
        self.sdo_other_client = 0  # requests of another SDO client on our drives' channels
        # lockstep with time off the bus (its own process): SYNC paces the plant
        self.paces = lockstep and clock is None
        self.syncs_sent = 0
        if self.paces:
            self.own = OwnFrames(bus, self.own.ids | {frames.frame_id(FK.SYNC)})
        self._known = frames.known_ids()
        self.gate = Gate(self.counters, self._other)
        self.gate.listen([self._clock_id], self._clock.length, self._on_clock)
        self.gate.listen(self._status, layout(FK.STATUS, self.nodes[0]).length if self.nodes
                         else None, self._take_status)
        self.gate.listen(nmt.HEARTBEAT_IDS, None, self._take_heartbeat)

    def attach_master(self, setups: list[ValveSetup]) -> DriveMaster:
        """Become the CANopen master of the controllers (hil/canopen_master.py)."""
        from lvvactl.hil.canopen_master import DriveMaster

        self.master = DriveMaster(self.send, self.bus, setups)
        self.own = OwnFrames(self.bus, self.own.ids | self.master.own_ids)
        self.master.listen(self.gate, self.counters)
        self.gate.listen(sorted(self.master.sdo_request_ids), None, self._take_sdo_request)
        return self.master

    def _take_sdo_request(self, msg: can.Message) -> int:
        """A request on one of the drives' SDO channels: ours handed back, or another
        client's (python canopen's `scanner.search()` asks every node-id, 0x601-0x67F). The
        channel is any client's to use (CiA 301), and what a drive answers another client
        moves no valve and no tick: counted (`sdo_other_client`), said once, and the run goes
        on. As a foreign frame on an id of ours it ended a lockstep run with ConflictError at
        the first scan. While the master configures, a request of another client may disturb
        its transfer: canopen's client then retries, or the configuration fails naming the
        object (ConfigFailed)."""
        if not self.own.foreign(msg):
            self.counters.ignored += 1  # our own, handed back
            return 0
        self.counters.ignored += 1
        self.sdo_other_client += 1
        if self.sdo_other_client == 1:
            log.warning("another SDO client on 0x%03X (a scanner?)%s: counted, the run goes on",
                        msg.arbitration_id, " while the drives are configured"
                        if self.master is not None and self.master.configuring else "")
        return 0

    def serve_identity(self, producer: nmt.Producer) -> MasterIdentity:
        """Answer SDO requests to the sequencer's node-id (hil/master_identity.py): the node
        its heartbeat (`producer`'s) makes a scanner list answers the reads a master makes of
        it. Its 0x1017 is the producer's period."""
        from lvvactl.hil.master_identity import MasterIdentity

        ident = MasterIdentity(frames.SEQUENCER_NODE_ID, self.send,
                               lambda: producer.period_s,
                               lambda s: setattr(producer, "period_s", s), self.paces)
        self.identity = ident
        self.own = OwnFrames(self.bus, self.own.ids | {ident.tx_id})
        self.gate.listen([ident.rx_id], 8, ident.take)  # CiA 301: an SDO frame is 8 bytes
        return ident

    @property
    def done(self) -> bool:
        return self._next is None

    def send(self, msg: can.Message) -> None:
        self.own.sent(msg)
        self.bus.send(msg)

    def start(self) -> None:
        """Lockstep: send what falls due within the lead of tick 0 (a plant in its own
        process starts only once the sequencer is operational, after this). In real time the
        plant may be running already: the first clock tick says where the sequence stands."""
        if self.lockstep:
            self._send_due(self.lead - 1)
            if self.paces:
                self._pace(0)

    def poll(self) -> int:
        """Handle every waiting frame, then send what is due; returns triggers sent."""
        if self.clock is not None:
            self.tick = self.clock()
            return self._send_due(self.tick + self.lead)
        sent = 0
        while (msg := self.rx.recv(0)) is not None:
            sent += self.handle(msg)
        return sent

    def handle(self, msg: can.Message) -> int:
        """A frame off the bus, through the gate: the clock drive's feedback moves time;
        status frames tell faults. Returns triggers sent."""
        return self.gate.take(msg)

    def _other(self, msg: can.Message) -> int:
        return other_frame(msg, self.counters, self.own, self._known, self._foreign)

    def _foreign(self, fid: int) -> None:
        if self.lockstep:
            raise ConflictError(f"tick {self.tick}: a frame on 0x{fid:03X}, which only the "
                                "sequencer sends: another sender on the bus")

    def _take_status(self, msg: can.Message) -> int:
        self.on_status(msg)
        return 0

    def _take_heartbeat(self, msg: can.Message) -> int:
        if nmt.take(msg, self.counters, self.own, self.watch) == "foreign":
            self._foreign(msg.arbitration_id)
        elif self.watch is not None and frames.drive_id(self._clock_node) in self.watch.booted:
            self.watch.booted.clear()
            if self.tick >= 0:  # before its first tick, a boot-up is the plant's start
                self.clock_restarted()
        return 0

    def clock_restarted(self) -> None:
        """The clock drive booted again (a restarted plant): its ticks start over, and the
        sequence is taken up again at the same phase of its cycle."""
        self.clock_stream.reset()
        self.tick = -1
        self._rejoin = self._restart = True
        for node in self.in_fault:  # reset at the next status: the old ticks mean nothing now
            self.in_fault[node] = -(10**9)

    def _on_clock(self, msg: can.Message) -> int:
        c = self.counters
        values = self._clock.unpack(msg.data)
        if values is None:  # a reserved bit or a range (the gate took only the right length)
            c.reject("out_of_range")
            return 0
        now, arrived = time.perf_counter(), self.rx.arrival(msg)
        verdict = self.clock_stream.classify(int(values[0]), (now, arrived), arrived)
        if verdict.verdict is SeqVerdict.EARLY:
            return self._conflict(f"tick {self.tick}: a clock frame (0x{self._clock_id:03X}) "
                                  "before the plant's deadline for it: another sender")
        if verdict.verdict is SeqVerdict.JUMP:
            return self._conflict(f"tick {self.tick}: the clock (0x{self._clock_id:03X}) jumped "
                                  f"{verdict.missing + 1} ticks: the plant never skips one "
                                  "(another sender on the bus?)")
        if not verdict.fresh:
            if verdict.verdict is SeqVerdict.REPEATED and bytes(msg.data) != self._clock_data:
                self.clock_stream.contest()
                return self._conflict(f"tick {self.tick}: two different clock frames "
                                      f"(0x{self._clock_id:03X}) for one tick: another sender")
            c.count_stale(verdict.verdict)
            return 0
        c.accepted += 1
        c.lost += verdict.missing
        self._clock_data = bytes(msg.data)
        if self.watch is not None and self.watch.alive(frames.drive_id(self._clock_node)):
            c.refuted += 1  # the plant's STOPPED, and its clock goes on
        self.tick = self.tick + 1 + verdict.missing if self.tick >= 0 else int(values[0])
        if self._rejoin:
            self._align()
        if not self.lockstep:  # a backlog: what is due by the plant's tick now is too late
            self._skip_late(self.tick + int(max(0.0, now - arrived) / self.dt))
        sent = self._send_due(self.tick + self.lead)
        if self.paces and self.tick > 0 and self.tick % SYNC_EVERY_TICKS == 0:
            self._pace(self.tick)  # (tick 0's went out with the start)
        return sent

    def _conflict(self, what: str) -> int:
        """A clock frame the plant cannot have sent: lockstep cannot go on; real time counts
        it and does not take it."""
        self.counters.reject("conflict")   # counted also where it ends the run
        if self.lockstep:
            raise ConflictError(what)
        if self.counters.conflict <= CONFLICTS_LOGGED:
            log.warning("%s (counted, not taken)", what)
        return 0

    def _skip_late(self, plant_tick: int) -> None:
        """Real time: triggers whose tick lies further before the plant's tick now than a
        controller takes a late one (controller/node.py RT_LATE_TICKS) would be refused there
        (never applied late): not sent."""
        while self._next is not None and self._next.tick < plant_tick - RT_LATE_TICKS:
            self._next = next(self._source, None)
            self.late_skipped += 1

    def _pace(self, tick: int) -> None:
        """SYNC: every trigger due by `tick` + lead is out."""
        self.send(frames.encode_sync(tick // SYNC_EVERY_TICKS))
        self.syncs_sent += 1

    def _align(self) -> None:
        """Joining a running clock (a restarted plant or sequencer): what fell due before now
        is skipped, so the sequence goes on at its phase instead of sending a late burst."""
        self._rejoin = False
        if self._restart:  # the clock started over: so does the sequence
            self._restart = False
            self._source = iter(self._make())
            self._next = next(self._source, None)
        while self._next is not None and self._next.tick <= self.tick:
            self._next = next(self._source, None)
            self.skipped += 1

    def on_status(self, msg: can.Message) -> None:
        """A controller's status: report each fault with its cause (its fault counter tells
        one that came and went between two status frames), reset it until it clears."""
        d = frames.decode(msg)
        if isinstance(d, frames.Rejected):
            self.counters.reject(d.reason)
            return
        self.counters.accepted += 1
        node, state, count = d.node, d.signals["state"], d.signals["fault_count"]
        fault = state == frames.ControllerState.FAULT
        last = self._fault_count.get(node)
        new = (count - last) % 16 if last is not None else int(fault)
        self._fault_count[node] = count
        self.faults_seen += new
        for _ in range(new):
            if len(self.fault_events) < FAULT_LOG_MAX:
                self.fault_events.append(FaultEvent(self.tick, node, d.signals["fault_flags"]))
        if not fault:
            if self.in_fault.pop(node, None) is not None:
                self.recoveries += 1
            return
        if node not in self.in_fault:
            self.in_fault[node] = self.tick - self.reset_every
        if self.tick >= 0 and self.tick - self.in_fault[node] >= self.reset_every:
            # like a trigger, the reset names its tick: it lands there in lockstep too
            self.send(frames.encode_control(node, (self.tick + self.lead) % MOD, True))
            self.in_fault[node] = self.tick
            self.resets_sent += 1

    def _send_due(self, upto_tick: int) -> int:
        sent = 0
        while self._next is not None and self._next.tick <= upto_tick:
            self.send(self._next.frame())
            self._next = next(self._source, None)
            sent += 1
        self.sent += sent
        return sent

    def report(self) -> dict:
        out = {"sent": self.sent, "skipped": self.skipped, "done": self.done, "tick": self.tick,
               "counters": self.counters.as_dict(), "faults_seen": self.faults_seen,
               "faults": [f.as_dict() for f in self.fault_events],
               "resets_sent": self.resets_sent, "recoveries": self.recoveries,
               "in_fault": sorted(self.in_fault), "late_skipped": self.late_skipped}
        if self.watch is not None:  # every peer's last word (a controller NMT-stopped, ...)
            out["peers"] = {self.watch.name(n): NMT_NAMES.get(st, str(st))
                            for n, st in sorted(self.watch.states.items())}
        if self.paces:
            out["syncs_sent"] = self.syncs_sent
        if self.master is not None:
            out["canopen"] = self.master.report()
            out["sdo_other_client"] = self.sdo_other_client
        if self.identity is not None:
            out["identity"] = self.identity.report()
        return out


def shifted(triggers: list[Trigger], ticks: int) -> list[Trigger]:
    """The triggers `ticks` later (a replay started elsewhere in the cycle)."""
    return [replace(t, tick=t.tick + ticks) for t in triggers]
