"""The controller as a bus node: feedback in, current command out, triggers and status.

The firmware side of the harness; it takes any `can.BusABC` and never imports the plant.
One node can host the controllers of several valves (one per drive node number).

Timing rules (see hil/lockstep.py):
- a command answers a feedback frame and carries its 16-bit sequence number (the tick);
- lockstep: a trigger's (or a fault reset's) `seq` is the control tick (mod 256) at which it
  takes effect, sent ahead by the sequencer, so it lands on the same tick as in the
  in-process loop; one that comes after its tick ends the run (`ConflictError`: it cannot
  land where the in-process loop puts it);
- real time: a trigger takes effect on arrival, at the next tick, unless its seq names a
  tick at most two ahead (the sequencer sends that little ahead): then at that tick; one
  naming one of the `RT_LATE_TICKS` just past at the next tick, counted late; one older than
  that window is refused and counted (`stale`) once its master is seen stamping, never applied
  late (a seq naming no tick near this one is otherwise another master's that does not stamp
  its triggers: on arrival).
Every frame is taken in one place, the node's `gate` (protocol/receive.py): length, kind and
id checked before any handler sees it, each frame counted once.
A repeated or stale feedback frame is dropped (the loop never steps twice on one sample, nor
on an old one). The plant alone sends feedback, one frame a tick: a repeat that differs from
the frame stepped on, or a tick further ahead than the time since the last allows
(protocol/sequence.py TickTracker), is a second sender: `ConflictError` in lockstep, in real
time counted `conflict` and the valve faulted (FEEDBACK_LOST: the encoder's frames cannot be
trusted; the valve closed along the fault's profile); a replay never re-anchors the tick. A
frame on an id only this node sends is a second sender too. With no feedback for the
gains' feedback timeout the watchdog (real time only) latches FEEDBACK_LOST; the node sends no
command for a tick it has no feedback of (the drive's own watchdog then takes the valve to its
seat, hil/drive_guard.py), and its tick stays the plant's (the feedback's seq), so triggers
still land on their ticks once feedback returns. A drive reporting itself disabled latches
DRIVE_FAULT. Every fault
closes the valve and holds it seated; a controlword with fault reset (from the sequencer)
clears it once seated, and resets the drive with the next commands.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import can
import numpy as np

from lvvactl.controller import cascade, faults
from lvvactl.controller.cascade import CLOSE_ACTION, OPEN_ACTION, CtrlConsts
from lvvactl.controller.deliberate_bug import AnswerBug
from lvvactl.errors import FaultError
from lvvactl.own_time import CallRing, WorkLog, stamp
from lvvactl.protocol import frames, nmt
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.fastcodec import layout
from lvvactl.protocol.receive import Gate, OwnFrames, Receiver, other_frame
from lvvactl.protocol.sequence import SeqVerdict, TickTracker


class CanopenSide(Protocol):
    """What the node asks of its CANopen devices (controller/device.py builds them and
    attaches them with `device.attach`): the node's loop hands them their frames and its
    ticks; it never needs to know how they are made."""

    rx_ids: set[int]
    own_ids: set[int]

    def listen(self, gate: Gate) -> None: ...

    def pdo_allowed(self, valve: int) -> bool: ...

    def pdo_ignored(self) -> None: ...

    def leg_enabled(self, valve: int) -> bool: ...

    def reset_taken(self, valve: int) -> None: ...

    def after_step(self, v: ValveController) -> None: ...

    def after_command(self, v: ValveController) -> None: ...

    def holds(self, v: ValveController) -> bool: ...

FK = frames.FrameKind
MOD = frames.COUNTER_MODULO  # triggers' and status frames' 8-bit seq
TICK_MOD = frames.TICK_MODULO  # feedback and command seq
# plain ints: an IntFlag's & costs a Python call in the per-tick path
DRIVE_OFF = int(frames.DriveStatus.FAULT | frames.DriveStatus.TIMEOUT_DISABLED)
TIMEOUT_OFF = int(frames.DriveStatus.TIMEOUT_DISABLED)
RESET_TICKS = 20  # a reset request stays in force this long: the drive's answer takes a tick
RESET_ACTION = -1  # a queued fault reset, beside the triggers' OPEN and CLOSE
CSP_ACTION = -2  # a queued cyclic synchronous set-point (lift, period, cascade.csp's bounds)
TRIGGER_RECORD, CONTROL_RECORD = 0x2400, 0x2401  # the objects RPDO2 and RPDO3 map
RT_HOLD_TICKS = 2  # real time: a trigger naming a tick this close ahead waits for it
# real time: a trigger naming a tick this recent takes effect at the next tick, counted late;
# one older than this window is refused once its master is seen stamping (see _due)
RT_LATE_TICKS = 16
STAMPED_AFTER = 3  # triggers in a row on their tick: the master stamps ((3/256)^3 by chance)
CONFLICTS_LOGGED = 10  # real time: the first conflicts a valve meets are logged, all counted
log = logging.getLogger(__name__)
FAULT_TIMES_KEPT = 64  # the report gives when each fault latched, the first this many
DRAIN_MAX = 256  # the watchdog handles at most this many waiting frames before it judges


class ConflictError(FaultError):
    """Lockstep: a frame that cannot be from the peer the run expects (a forged, replayed or
    late one), so the run cannot go on reproducibly."""


def _feedback_tracker() -> TickTracker:
    return TickTracker(modulo=TICK_MOD)


@dataclass
class ValveController:
    node: int
    consts: CtrlConsts
    state: tuple[np.ndarray, np.ndarray] = field(default_factory=cascade.ctrl_state)
    tick: int = -1  # control tick of the last feedback stepped on
    # (due tick, action, lift, rise, hold); hold None: a move the firmware plans itself
    # (queue_now: profile position, a halt, a close), which cascade.move takes in any mode
    pending: list = field(default_factory=list)
    feedback_seq: TickTracker = field(default_factory=_feedback_tracker)
    feedback_data: bytes = b""  # the frame last stepped on (a repeat must be identical)
    command_data: bytes = b""  # the command last sent (its TPDO3; 0x2411 reads it)
    # the last LEG trigger (RPDO2) and stamped control (RPDO3) taken in OPERATIONAL: the
    # objects they map (0x2400, 0x2401) read them, until an SDO write of the object
    pdo_data: dict[int, bytes] = field(default_factory=dict)
    last_counts: int = 0
    last_feedback_wall: float = 0.0
    drive_status: int = 0
    reset_ticks: int = 0  # ticks a fault-reset request stays in force
    resets: int = 0  # fault resets that returned the valve to SEATED
    faults: int = 0  # times the controller went into FAULT
    fault_at: list[float] = field(default_factory=list)  # the node's clock then (first ones)
    in_fault: bool = False
    refused_triggers: int = 0  # triggers the cascade refused (in FAULT, or out of range)
    conflicts: int = 0  # feedback frames the plant cannot have sent (real time: faulted)
    stamped: bool = False  # real time: its master stamps triggers with their tick (see _due)
    on_time_run: int = 0  # triggers in a row that came within the hold window
    unstamped_run: int = 0  # triggers in a row whose seq named no tick near this one
    record: np.ndarray | None = None  # per tick after its step: cascade.RECORD channels
    # the motor's kf/m [m/s² per A], as a drive is configured with its motor and load: new
    # gains must make a stable loop on it (controller/stability.py); 0: not checked
    motor_gain: float = 0.0
    # the emulator's look at new gains before they are taken (one opening on the valve's
    # model: hil.gains_judge; the flag: a fault is no reason), linked by the node's
    # assembler: why not, or None
    judge: Callable[[CtrlConsts, bool], str | None] | None = None
    # the fastest mean speed a profile-position move is planned at [m/s] (hil.gains_judge's
    # standard opening, which the gains and limits in force are proven on); inf: none
    move_speed_max: float = float("inf")
    # the rise [s] the judge proves a master's new gains at (hil.gains_judge.JUDGE_RISE_S):
    # gains taken by SDO raise the constants' rise_min to it; 0: none
    rise_judged: float = 0.0
    held: can.Message | None = None  # lockstep, CSP: a feedback waiting for the master's SYNC

    def keep(self) -> None:
        """Note this tick's reference, mode and faults, if a record was asked for."""
        if self.record is not None and 0 <= self.tick < self.record.shape[0]:
            cascade.record(*self.state, self.record[self.tick])

    @property
    def mode(self) -> int:
        return int(self.state[1][cascade.MODE])

    @property
    def flags(self) -> int:
        return int(self.state[1][cascade.FLAGS])

    @property
    def fault_closed(self) -> bool:
        """The fault's close has run its course, the valve is on its seat and the drive is
        on: a fault reset can be taken now (cascade.reset's own conditions)."""
        return not self.drive_status & DRIVE_OFF and cascade.fault_closed(*self.state,
                                                                          self.consts)


class ControllerNode:
    """Controllers of one or more valves on one bus."""

    def __init__(self, bus: can.BusABC, valves: list[ValveController], lockstep: bool = True,
                 status_every: int = 30, heartbeat_every: int = 3000,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        """`heartbeat_every`: ticks between heartbeats sent from the tick (0: none; a node in
        its own process sends them by the wall clock instead, see protocol/nmt.py). `clock`:
        the wall clock the feedback watchdog reads (a test may drive it)."""
        self.bus = bus
        self.clock = clock
        self.valves = {v.node: v for v in valves}
        self.lockstep = lockstep
        self.status_every = status_every
        self.heartbeat_every = heartbeat_every
        self.counters = FrameCounters()
        self.rx = Receiver(bus, self.counters)
        self._fb = {frames.frame_id(FK.FEEDBACK, n): n for n in self.valves}
        self._trig = {frames.frame_id(FK.TRIGGER, n): n for n in self.valves}
        self._ctl = {frames.frame_id(FK.CONTROL, n): n for n in self.valves}
        self._known = frames.known_ids()
        self.own = OwnFrames(bus, [frames.frame_id(kind, n) for n in self.valves
                                   for kind in (FK.COMMAND, FK.STATUS)] +
                             [frames.frame_id(FK.HEARTBEAT, frames.controller_node_id(n))
                              for n in self.valves])
        self.watch: nmt.PeerWatch | None = None  # the node's heartbeat consumer, if any
        self.co: CanopenSide | None = None  # the CANopen devices, once attached
        for v in self.valves.values():  # lockstep: every tick comes; real time: one a period
            v.feedback_seq.period_s = None if lockstep else v.consts.dt
        self.gate = Gate(self.counters, self._other)
        for kind, take in ((FK.FEEDBACK, self._take_feedback), (FK.TRIGGER, self._take_trigger),
                           (FK.CONTROL, self._take_control)):
            for n in self.valves:
                self.gate.listen([frames.frame_id(kind, n)], layout(kind, n).length, take)
        self.gate.listen(nmt.HEARTBEAT_IDS, None, self._take_heartbeat)
        # The frames' own ranges: what a command or status field can carry. The valve setup
        # clamps the controller's current limit inside the first, so it never bites there.
        self._i_range = (frames.CURRENT_MIN_A, frames.CURRENT_MAX_A)
        self._follow_range = (frames.FOLLOWING_ERROR_MIN_M, frames.FOLLOWING_ERROR_MAX_M)
        self.commands_sent = 0
        self.socket_drops: int | None = None  # its socket's receive drops, at the run's end
        # real time, once `time_answers()`: each answer's own time, from its feedback's
        # arrival to its command's send (lvvactl.own_time); feedback stepped on and not
        # answered (arrival times, the first FAULT_TIMES_KEPT * 16)
        self.answers: WorkLog | None = None
        self.unanswered_at: list[float] = []
        self.unanswered = 0
        self.bug = AnswerBug.from_env()  # TEST ONLY (controller/deliberate_bug.py)
        if self.bug is not None and self.bug.where == "receive" and hasattr(bus, "read_at"):
            bus.bug = self.bug  # type: ignore[attr-defined]  (inside the bus's read)
        if self.bug is not None and self.bug.where == "thread":
            self.bug.start_thread()

    def time_answers(self) -> None:
        """Time every answer on its own clock from now (real time: the judgement of its late
        answers rests on it, hil/stalls.py). An answer whose feedback-to-command stretch took
        half a period or more is kept: an answer is due 0.9 periods after the plant's
        deadline, so every late one is among them. So is every stretch of the loop's work
        between two reads (`Receiver.gaps`): a stall there, between answers, makes the next
        answer late without being in its stretch."""
        self.rx.calls = CallRing()
        dt = min(v.consts.dt for v in self.valves.values())
        self.answers = WorkLog(0.5 * dt)
        self.rx.time_gaps(0.5 * dt)  # and all the loop's work between its reads

    def attach_canopen(self, side: CanopenSide) -> CanopenSide:
        """Serve `side`'s CANopen frames from this node's loop (`device.attach` builds it)."""
        self.co = side
        self.own = OwnFrames(self.bus, self.own.ids | side.own_ids)
        side.listen(self.gate)
        return side

    def send(self, msg: can.Message) -> None:
        self.own.sent(msg)
        self.bus.send(msg)

    def _send_command(self, msg: can.Message) -> None:
        """A command out, counted: whether a feedback was answered is read off this count,
        not off what the answer path says of itself."""
        if self.bug is not None and not self.bug.before_answer():  # TEST ONLY
            return
        if self.bug is not None and self.bug.loses():  # TEST ONLY: counted, never on the bus
            self.own.sent(msg)
        else:
            self.send(msg)
        self.commands_sent += 1

    def queue_now(self, v: ValveController, action: int, lift: float, rise: float) -> None:
        """A move the firmware starts itself (profile position, a close): at the next tick."""
        v.pending.append((v.tick + 1, action, lift, rise, None))
        v.pending.sort(key=lambda p: p[0])

    def request_reset(self, v: ValveController) -> None:
        """A fault reset (CiA 402 controlword bit 7): the cascade's, from the next tick."""
        v.reset_ticks = RESET_TICKS

    def latch(self, v: ValveController, flag: int) -> None:
        cascade.latch_fault(*v.state, v.consts, flag)

    def warm_up(self) -> None:
        """Load every compiled path (step, trigger, faults, the moving loops) before the first
        feedback arrives: loading one at the first trigger stalls the loop for milliseconds."""
        for v in self.valves.values():
            s = cascade.ctrl_state()
            cascade.step(*s, v.consts, 0, True)
            cascade.trigger(*s, v.consts, OPEN_ACTION, 0.5 * v.consts.pos_limit, 0.01, 0.0)
            cascade.step(*s, v.consts, 0, True)
            cascade.trigger(*s, v.consts, CLOSE_ACTION, 0.0, 0.01, 0.0)
            cascade.move(*s, v.consts, CLOSE_ACTION, 0.0, 0.01, 0.0)
            cascade.csp(*s, v.consts, 0.5 * v.consts.pos_limit, v.consts.dt, 1.0, 0.1, 0.0,
                        0.0, 1.0)
            cascade.step(*s, v.consts, 0, True)
            cascade.csp(*s, v.consts, 0.5 * v.consts.pos_limit, v.consts.dt, 1.0, 0.1, 0.0,
                        0.0, 1.0)
            cascade.step(*s, v.consts, 0, True)
            cascade.step(*s, v.consts, 0, True)  # the extrapolation's path
            cascade.step(*s, v.consts, 0, False)
            cascade.latch_fault(*s, v.consts, faults.DRIVE_FAULT)
            cascade.follow_drive(*s, v.consts, 0)
            cascade.fault_closed(*s, v.consts)
            cascade.reset(*s, v.consts)
            cascade.record(*s, np.zeros(len(cascade.RECORD)))
        layout(FK.FEEDBACK, next(iter(self.valves))).unpack(bytes(8))

    def poll(self) -> int:
        """Handle every frame waiting; returns how many commands were sent."""
        sent = 0
        while (msg := self.rx.recv(0)) is not None:
            sent += self.handle(msg)
        return sent

    def handle(self, msg: can.Message) -> int:
        """Take one received frame (through the gate); returns commands sent."""
        return self.gate.take(msg)

    def _other(self, msg: can.Message) -> int:
        return other_frame(msg, self.counters, self.own, self._known, self._foreign)

    def _take_feedback(self, msg: can.Message) -> int:
        return self._on_feedback(self.valves[self._fb[msg.arbitration_id]], msg)

    def _take_trigger(self, msg: can.Message) -> int:
        self._on_trigger(self.valves[self._trig[msg.arbitration_id]], msg)
        return 0

    def _take_control(self, msg: can.Message) -> int:
        self._on_control(self.valves[self._ctl[msg.arbitration_id]], msg)
        return 0

    def _take_heartbeat(self, msg: can.Message) -> int:
        fid = msg.arbitration_id
        if nmt.take(msg, self.counters, self.own, self.watch) == "foreign":
            self._foreign(fid)
        elif self.watch is not None and self.watch.booted:
            for node in self.watch.booted:
                self.peer_restarted(node)
            self.watch.booted.clear()
        return 0

    def foreign(self, fid: int) -> None:
        """A frame on one of our own ids from another sender: lockstep cannot go on."""
        self._foreign(fid)

    def _foreign(self, fid: int) -> None:
        if self.lockstep:
            raise ConflictError(f"a frame on 0x{fid:03X}, which only this controller sends: "
                                "another sender on the bus")

    def _decoded(self, msg: can.Message) -> frames.Decoded | None:
        d = frames.decode(msg)
        if isinstance(d, frames.Rejected):
            self.counters.reject(d.reason)
            return None
        return d

    def _due(self, v: ValveController, seq: int, what: str, fid: int) -> int | None:
        """The tick a trigger or controlword takes effect at, or None if it came too late
        (real time: refused, counted `stale`). Lockstep: the one its seq names, within the
        next 128; one that comes after it cannot land where the in-process loop puts it:
        `ConflictError`. Real time: on arrival (the next tick), but not before the tick its
        seq names if that is at most `RT_HOLD_TICKS` ahead (the sequencer sends that little
        ahead, so its triggers land on their tick, not one early); one whose seq names one of
        the `RT_LATE_TICKS` just past is late: applied at the next tick (counted `late`); one
        older than that window is refused: never applied later.
        A seq is a tick's only if the master stamps its triggers so; a master that does not
        (examples/canopen_sequencer.py) is served on arrival, and a seq mod 256 cannot tell
        which it is. So: once `STAMPED_AFTER` triggers in a row came within the hold window
        (by chance (3/256)^3), the valve's master stamps, and a trigger whose seq names no
        tick near this one is older than its window (a burst after a stall, a replay):
        refused; until then it is taken on arrival. `STAMPED_AFTER` triggers in a row naming
        no tick near end it (another master took over). lvvactl's sequencer never
        sends one late besides: it skips what its backlog made late (hil/sequencer.py).
        A stamp names the plant's tick: the node's tick is the plant's (the watchdog does not
        count the ticks feedback does not come for)."""
        nxt = v.tick + 1
        ahead = (seq - nxt) % MOD
        due, late = (nxt + ahead, False) if ahead < MOD // 2 else (nxt, True)
        if self.lockstep:
            if late:
                raise ConflictError(f"valve {v.node}: a {what} on 0x{fid:03X} for tick ≡ {seq} "
                                    f"(mod 256) arrived at tick {v.tick}, after it: sent "
                                    "late, or by another sender")
            return due
        if due - nxt <= RT_HOLD_TICKS and not late:
            v.on_time_run += 1
            v.unstamped_run = 0
            v.stamped = v.stamped or v.on_time_run >= STAMPED_AFTER
            return due
        v.on_time_run = 0
        behind = MOD - (seq - nxt) % MOD  # ticks the named one lies before the next
        readable = behind <= RT_LATE_TICKS
        v.unstamped_run = 0 if readable else v.unstamped_run + 1
        if v.unstamped_run >= STAMPED_AFTER:
            v.stamped = False
        if readable:
            self.counters.late += 1  # within its window: at the next tick
            return v.tick + 1
        if v.stamped:
            self.counters.stale += 1  # older than its window: refused, never applied late
            return None
        return v.tick + 1  # a master that does not stamp: on arrival

    def _pdo_refused(self, v: ValveController) -> bool:
        """CiA 301: no PDO is processed outside OPERATIONAL (an NMT stop, pre-operational):
        counted `ignored` (and by the devices)."""
        if self.co is None or self.co.pdo_allowed(v.node):
            return False
        self.co.pdo_ignored()
        self.counters.ignored += 1
        return True

    def _on_trigger(self, v: ValveController, msg: can.Message) -> None:
        d = self._decoded(msg)
        if d is None or self._pdo_refused(v):
            return
        v.pdo_data[TRIGGER_RECORD] = bytes(msg.data)
        s = d.signals
        due = self._due(v, s["seq"], "trigger", msg.arbitration_id)
        if due is None:
            return
        if self.co is not None and not self.co.leg_enabled(v.node):
            v.refused_triggers += 1  # the valve moves only in operation enabled, mode -1
            self.counters.accepted += 1
            return
        action = int(s["action"])  # the protocol's numbers are the cascade's
        self._queue(v, (due, action, s["lift"], s["rise_time"], s["hold"]))

    def _on_control(self, v: ValveController, msg: can.Message) -> None:
        d = self._decoded(msg)
        if d is None or self._pdo_refused(v):
            return
        v.pdo_data[CONTROL_RECORD] = bytes(msg.data)
        if d.signals["fault_reset"]:
            due = self._due(v, d.signals["seq"], "fault reset", msg.arbitration_id)
            if due is not None:
                self._queue(v, (due, RESET_ACTION, 0.0, 0.0, 0.0))
        else:
            self.counters.accepted += 1

    def _queue(self, v: ValveController, item: tuple) -> None:
        v.pending.append(item)
        v.pending.sort(key=lambda p: p[0])  # stable: one tick's items keep their order
        self.counters.accepted += 1

    def release(self, v: ValveController) -> int:
        """Step on the feedback `holds` kept waiting (if any); returns commands sent."""
        msg, v.held = v.held, None
        if msg is None:
            return 0
        self.counters.accepted -= 1   # held as accepted; now judged for what it is
        return self._on_feedback(v, msg)

    def _on_feedback(self, v: ValveController, msg: can.Message) -> int:
        if self.co is not None and (v.held is not None or self.co.holds(v)):
            if v.held is None:
                v.held = msg  # lockstep, CSP: its tick waits for the master's SYNC
                # counted meanwhile (received == accepted + ignored + rejected at every
                # frame: the exhaustive sweep caught one held and in no count)
                self.counters.accepted += 1
            else:
                self.counters.ignored += 1  # one tick waits; the plant sends no other
            return 0
        fb = layout(FK.FEEDBACK, v.node)
        values = fb.unpack(msg.data)
        if values is None:
            self.counters.reject("wrong_length" if len(msg.data) != fb.length
                                 else "out_of_range")
            return 0
        seq, counts = int(values[0]), int(values[1])
        arrival = self.rx.arrival(msg)
        verdict = v.feedback_seq.classify(seq, (self.clock(), arrival), arrival)
        fid = msg.arbitration_id
        if verdict.verdict is SeqVerdict.JUMP:
            return self._conflict(v, f"valve {v.node}: feedback on 0x{fid:03X} "
                                  f"{verdict.missing + 1} ticks ahead of tick {v.tick}, more "
                                  "than the time since allows: another sender")
        if verdict.verdict is SeqVerdict.EARLY:
            return self._conflict(v, f"valve {v.node}: feedback on 0x{fid:03X} for tick "
                                  f"{v.tick + verdict.missing + 1} before the plant's deadline "
                                  "for it: another sender")
        if not verdict.fresh:
            if verdict.verdict is SeqVerdict.REPEATED and bytes(msg.data) != v.feedback_data:
                v.feedback_seq.contest()
                return self._conflict(v, f"valve {v.node}: two different feedback frames for "
                                      f"tick {v.tick}: another sender on 0x{fid:03X}")
            self.counters.count_stale(verdict.verdict)
            return 0
        self.counters.lost += verdict.missing
        self.counters.accepted += 1
        if self.watch is not None and self.watch.alive(frames.drive_id(v.node)):
            self.counters.refuted += 1  # the plant's STOPPED, and its feedback goes on
        v.tick = v.tick + 1 + verdict.missing if v.tick >= 0 or seq == 0 else seq
        v.feedback_data = bytes(msg.data)
        v.last_counts = counts
        v.last_feedback_wall = self.clock()
        status = sum(int(f) << k for k, f in enumerate(values[3:]))
        # a drive that is off while the loop is not in FAULT does not take its commands:
        # a fault, whatever reset is in force (a reset only ends FAULT once the drive is on
        # again, so no stale status follows one). Latched on the transition only, a trip
        # while the sequencer's last reset still stood went unseen: the loop ran on with its
        # opening, the drive handed the valve back to it once its safe close had landed, and
        # the opening's +1.5 A lifted it and dropped it at 0.10-0.11 m/s (outside attack)
        if status & DRIVE_OFF and (v.mode != cascade.FAULT
                                   or not v.drive_status & DRIVE_OFF and not v.reset_ticks):
            cascade.latch_fault(*v.state, v.consts, faults.DRIVE_FAULT)
        if status & DRIVE_OFF:
            cascade.follow_drive(*v.state, v.consts, counts)
        v.drive_status = status
        if self.answers is None or self.rx.calls is None:
            return self._step(v, counts, True, seq)
        # the answer's stretch: wall from the feedback's arrival, own CPU from its wake-up (the
        # read that returned it: the cycle's own work, not the backlog's before it), voluntary
        # switches from the last wait it could have ended (any block since is the loop's)
        # (and, where it came during a wait, own CPU from that wait's start: the node's
        # other threads' CPU while the loop waited is its own doing too)
        woke, since = self.rx.calls.last(), self.rx.calls.since(arrival)
        waited = self.rx.calls.wait_cpu(arrival)
        cpu_from = woke[1] if waited is None else min(waited, woke[1])
        sent_before = self.commands_sent
        n = self._step(v, counts, True, seq)
        if self.commands_sent == sent_before:  # stepped on, and no command went out
            self.unanswered += 1
            if len(self.unanswered_at) < 16 * FAULT_TIMES_KEPT:
                self.unanswered_at.append(arrival)
        else:
            self.answers.add((arrival, cpu_from, since[2]), stamp())
            if self.bug is not None:  # TEST ONLY: a bug outside the answer's stretch
                self.bug.after_answer()
        return n

    def _conflict(self, v: ValveController, what: str) -> int:
        """A feedback frame the plant cannot have sent: lockstep cannot go on; real time
        counts it and faults the valve (the feedback cannot be trusted: closed along the
        fault's profile and held seated until a reset)."""
        self.counters.reject("conflict")   # counted also where it ends the run
        if self.lockstep:
            raise ConflictError(what)
        v.conflicts += 1
        if v.conflicts <= CONFLICTS_LOGGED:
            log.warning("%s (counted; the valve faulted)", what)
        self.latch(v, faults.FEEDBACK_LOST)
        return 0

    def _step(self, v: ValveController, counts: int, fresh: bool, seq: int) -> int:
        """One control period on feedback `seq`: the cascade, then the command answering it
        (returns 1, the command counted sent, even if a deliberate test bug dropped it: the
        node's own account of its answers is `commands_sent`)."""
        while v.pending and v.pending[0][0] <= v.tick:
            _, action, lift, rise, hold = v.pending.pop(0)
            if action == RESET_ACTION:
                v.reset_ticks = RESET_TICKS
            elif action == CSP_ACTION:
                if not cascade.csp(*v.state, v.consts, lift, rise, *hold):
                    v.refused_triggers += 1
            elif hold is None:  # the firmware's own move (queue_now)
                if not cascade.move(*v.state, v.consts, action, lift, rise, 0.0):
                    v.refused_triggers += 1
            elif not cascade.trigger(*v.state, v.consts, action, lift, rise, hold):
                v.refused_triggers += 1
        i_cmd, drive_reset, latched = self._cascade_period(v, counts, fresh)
        v.keep()
        i_cmd = min(max(i_cmd, self._i_range[0]), self._i_range[1])
        out_seq = seq if self.bug is None else seq + self.bug.seq_shift()  # TEST ONLY
        command = layout(FK.COMMAND, v.node).pack(out_seq % TICK_MOD, i_cmd, 1, drive_reset)
        v.command_data = command.data
        self._send_command(command)
        if self.co is not None:
            self.co.after_command(v)  # its TPDOs after the command, not before it
        # real time: a fault is told at once, not up to status_every ticks later (a fault
        # latched in a run's last ticks went unreported); lockstep keeps the in-process
        # loop's timing, where the status comes on its ticks
        if self.status_every and (v.tick % self.status_every == 0
                                  or latched and not self.lockstep):
            self.send(self.status(v, seq))
        if self.heartbeat_every and v.tick % self.heartbeat_every == 0:
            self.send(frames.encode_heartbeat(frames.controller_node_id(v.node),
                                              frames.NmtState.OPERATIONAL))
        return 1

    def _cascade_period(self, v: ValveController, counts: int, fresh: bool
                        ) -> tuple[float, bool, bool]:
        """The cascade's period with its fault reset and fault bookkeeping: (current
        command, fault reset for the drive, a fault latched now)."""
        reset = v.reset_ticks > 0
        # a drive that disabled itself because commands stopped is re-enabled as soon as they
        # come again (its cause is gone), so the fault's close can run: no valve left open
        drive_reset = reset or bool(v.drive_status & TIMEOUT_OFF)
        if reset:
            v.reset_ticks -= 1
            was_fault = v.mode == cascade.FAULT
            # the drive's answer to the reset shows in the next feedback: wait for it
            if not v.drive_status & DRIVE_OFF and cascade.reset(*v.state, v.consts):
                v.reset_ticks = 0
                v.resets += was_fault
                if self.co is not None and was_fault:
                    self.co.reset_taken(v.node)
        i_cmd = cascade.step(*v.state, v.consts, counts, fresh)
        in_fault = v.mode == cascade.FAULT
        latched = in_fault and not v.in_fault
        if latched:
            v.faults += 1
            if len(v.fault_at) < FAULT_TIMES_KEPT:
                v.fault_at.append(self.clock())
        v.in_fault = in_fault
        if self.co is not None:
            self.co.after_step(v)
        return i_cmd, drive_reset, latched

    def status(self, v: ValveController, seq: int) -> can.Message:
        s, si = v.state
        err = max(min(s[cascade.FOLLOW], self._follow_range[1]), self._follow_range[0])
        return frames.encode_status(v.node, seq % MOD, frames.ControllerState(si[cascade.MODE]),
                                    int(si[cascade.FLAGS]) & 0xFFFF, err, v.faults)

    def watchdog(self, now: float) -> int:
        """Real time: latch FEEDBACK_LOST for valves without feedback for the gains' feedback
        timeout; returns commands sent (to the feedback handled first). Only then: stepping on
        mere jitter would run the trajectory's clock ahead of the valve. The frames already
        waiting are handled first: a loop the scheduler starved wakes to a backlog, and the
        feedback in it came (the plant's STOPPED too: then nothing is latched).

        The missing periods run the cascade blind (its clock and fault logic), but no command
        goes out: a command names the feedback it answers, and there is none. The node's tick
        stays the last feedback's (the plant's clock). Zero-current commands stamped with the
        controller's own ticks used to be taken by a plant that resumed after a stall as its
        answers (a stale close, up to 13.7 A, ran the valve 6.6 mm in 6 ms); and a drive left
        on zero current lets the gas slam the valve on its seat, or carries it open."""
        sent = 0
        if not any(self._feedback_late(v, now) for v in self.valves.values()):
            return 0
        for _ in range(DRAIN_MAX):  # bounded: a flood of other frames cannot hold it off
            msg = self.rx.recv(0)
            if msg is None:
                break
            sent += self.handle(msg)
        if self.watch is not None and self.watch.stopping(map(frames.drive_id, self.valves)):
            return sent  # the plant hosting our drives said STOPPED: no feedback is due
        now = self.clock()
        for v in self.valves.values():
            c = v.consts
            if not self._feedback_late(v, now):
                continue
            v.last_feedback_wall = now
            for _ in range(c.fb_timeout_ticks):  # the cascade counts the missing periods
                _, _, latched = self._cascade_period(v, v.last_counts, False)
                if latched and self.status_every:  # told at once, as in _step
                    self.send(self.status(v, v.tick))
            if self.co is not None:
                self.co.after_command(v)  # no command here: its TPDOs all the same
        return sent

    @staticmethod
    def _feedback_late(v: ValveController, now: float) -> bool:
        c = v.consts
        return v.tick >= 0 and now - v.last_feedback_wall >= c.fb_timeout_ticks * c.dt

    def peer_restarted(self, node_id: int) -> None:
        """A drive sent its boot-up heartbeat: its counter starts again, so does our view of
        it (the valve's state is what the feedback will say; a fault stays latched). Before
        the drive's first feedback its boot-up is its start, not a restart: the triggers
        queued for the run stay (a plant process that started after the sequencer's first
        triggers had its first openings dropped, and a lockstep run diverged silently)."""
        for n, v in self.valves.items():
            if frames.drive_id(n) == node_id and v.tick >= 0:
                v.feedback_seq.reset()
                v.tick = -1
                v.pending.clear()
