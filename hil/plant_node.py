"""The plant behind the bus: each hosted drive publishes feedback and takes current commands.

One node hosts the drives of a scenario (one per node number). Per control tick k:
publish feedback k (encoder counts, measured current, drive status, seq k) for every drive;
collect command k for each; advance every drive one control period with the shared compiled
tick (`lvvactl.hil.inprocess.advance_tick`), so a lockstep run reproduces the in-process trace.
The plant cannot know the controller's reference, mode or flags: its own trace has them as NaN
(a one-process lockstep run merges the controller's record in).
A missing command k is, in real time, replaced by the last one and counted (`missed`); when
commands stop for the drive's watchdog (hil/drive_guard.py: a few control periods; never for a
valve at rest on its seat) or the plant itself stalled that long, the drive takes the valve to
its seat itself and reports itself faulted, until a command with fault_reset once it has
landed.

A command is taken only for the tick it answers: its 16-bit `seq` must equal the plant's tick
modulo 65536 (the answer to the previous tick is still taken, late, if this tick's has not
come; anything older is stale). A lockstep sequencer in its own process paces the plant with
SYNC (hil/sequencer.py): once one came, `paced_until` is the last tick the plant may
publish before the next. In lockstep a second, different command for a tick, or a
frame on an id only this node sends, means another sender on the bus: the run cannot be
trusted, and it ends with `ConflictError` instead of diverging silently.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import can
import numpy as np
from numba import njit

from lvvactl.controller import cascade
from lvvactl.controller.deliberate_bug import PLANT_ENV, AnswerBug
from lvvactl.errors import FaultError
from lvvactl.hil.drive_guard import COMMAND_WATCHDOG_S, DriveGuard, runaway_at
from lvvactl.hil.inprocess import advance_tick
from lvvactl.hil.sequencer import PACE_SLACK_TICKS, SYNC_EVERY_TICKS
from lvvactl.hil.setup import ValveSetup, drive_limits
from lvvactl.hil.trace import CHANNELS, Trace, record_skews
from lvvactl.plant import model
from lvvactl.protocol import frames, nmt
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.fastcodec import layout
from lvvactl.protocol.receive import Gate, OwnFrames, Receiver, other_frame
from lvvactl.protocol.sequence import SequenceTracker

FK = frames.FrameKind
MOD = frames.TICK_MODULO
# An opening is counted when the valve rises above OPENED_M from below CLOSED_M (lifts are
# 5-6 mm; the gap keeps a valve hovering near one threshold from counting twice)
OPENED_M, CLOSED_M = 1e-3, 2e-4
MISSED_TICKS_KEPT = 10_000  # the report lists the ticks whose command was missed, up to this


AHEAD_TICKS = 16  # a command's seq this far ahead of the plant's tick answers no feedback sent


class ConflictError(FaultError):
    """Lockstep: two senders on one id (a forged, replayed or duplicated frame that differs)."""


@dataclass
class HostedDrive:
    """One emulated drive and valve, with what its node knows of the commands."""

    setup: ValveSetup
    trace_ticks: int  # ticks the trace has room for (0: no trace)
    record_every: int = 1
    command_watchdog_s: float = COMMAND_WATCHDOG_S
    state: tuple = field(init=False)
    out: np.ndarray = field(init=False)
    row: int = 0
    period: int = 0
    command: float = 0.0
    command_tick: int = -1  # tick of the last accepted command
    command_data: bytes = b""  # that command's payload (a repeat must be identical)
    command_before: float = 0.0  # the command in force before it (a conflict undoes it)
    command_conflicts: int = 0  # real time: second, different commands for a tick (tripped)
    command_repeats: int = 0  # the same command again for a tick it already answered
    last_fresh_tick: int = -1
    counts: int = 0
    counts_prev: int = 0  # the tick before's: the guard's first velocity
    counts_prev2: int = 0  # and the one before: its acceleration
    current: float = 0.0
    current_limited: bool = False  # the drive clipped the command during the last tick
    voltage_limited: bool = False  # the output sat at the supply rail during the last tick
    openings: int = 0  # times the valve rose through OPENED_M (a run's proof that it moved)
    lift_max_m: float = 0.0

    def __post_init__(self) -> None:
        self.state = model.plant_state()
        self._limit = 0.999 * self.setup.plant.drive.current_limit_A
        self._i_range = (frames.CURRENT_MIN_A, frames.CURRENT_MAX_A)
        n = self.trace_ticks * self.setup.periods_per_tick
        self.out = np.zeros(((n + self.record_every - 1) // self.record_every, len(CHANNELS)))
        self._ctrl = np.full(len(cascade.RECORD), np.nan)  # not the plant's to know
        self._scratch = model.branch_buffer()
        self._open = False
        self.guard = DriveGuard.for_setup(self.setup, self.command_watchdog_s)

    @property
    def node(self) -> int:
        return self.setup.valve.node

    def feedback(self, tick: int) -> can.Message:
        """Feedback frame for `tick`: seq, counts, current, status bits (enabled, current
        limited, voltage limited, fault, timeout-disabled)."""
        i = min(max(self.current, self._i_range[0]), self._i_range[1])
        # the drive's only latched fault here is the command timeout: fault and its cause
        return layout(FK.FEEDBACK, self.node).pack(
            tick % MOD, self.counts, i, not self.disabled, self.current_limited,
            self.voltage_limited, self.disabled, self.disabled)

    @property
    def disabled(self) -> bool:
        """The drive has taken over (its safe close, then holding): commands are not used."""
        return self.guard.tripped

    def at_rest_on_seat(self) -> bool:
        return self.guard.at_rest_on_seat(self.counts, self.counts_prev, self.command)

    def trip(self, tick: int, reason: str) -> None:
        # the load the valve carries is judged from the current it was getting (the drive's
        # own current sensor), not from the last command taken: a late command taken as the
        # stand-in after a rebound had accelerated the valve under another current primed the
        # close with −0.96 A of "load" and it fell on the seat at 0.16 m/s (helper-41's late
        # answers on the exhaust close's rebound); after a command conflict the command
        # before the stranger's (the current then was the stranger's doing)
        self.guard.trip(tick, reason, (self.counts, self.counts_prev, self.counts_prev2),
                        self.command if reason == "conflict" else self.current)

    def advance(self, tick: int = -1) -> None:
        """One control period (`tick`: its number, for the guard's record of a trip)."""
        ps, pe, pcnt = self.state
        clips = (pcnt[model.CURRENT_CLIPS], pcnt[model.VOLTAGE_CLIPS])
        self.counts_prev2, self.counts_prev = self.counts_prev, self.counts
        if self.guard.tripped:
            self._advance_guarded()
        else:
            self._advance_commanded(tick)
        self.current_limited = bool(pcnt[model.CURRENT_CLIPS] > clips[0])
        self.voltage_limited = bool(pcnt[model.VOLTAGE_CLIPS] > clips[1])
        x = ps[model.X]
        if x > OPENED_M and not self._open:
            self.openings += 1
            self._open = True
        elif x < CLOSED_M:
            self._open = False
        self.lift_max_m = max(self.lift_max_m, x)

    def _advance_commanded(self, tick: int = -1) -> None:
        """A tick under the loop's command, watched by the drive's stop guard at its own loop
        rate (`drive_guard.runaway_at`, after each of the guard's periods, lockstep or not: at the
        1 kHz CAN rate a valve driven open at 15 A covers 2 mm in a tick, and judged once a
        tick it reached the stop before the drive could brake); tripped, the rest of the tick
        is the safe close's. One compiled call a tick (`advance_watched`): stepped from
        Python, period by period, the guard cost ≈ 11 µs a tick and 30 % of a CSP master's
        SYNC-to-feedback latency."""
        ps, pe, pcnt = self.state
        g, pc = self.guard, self.setup.plant_consts
        step = g.periods or self.setup.periods_per_tick
        (self.row, self.period, self.counts, self.current, left, prev, prev2, ran
         ) = advance_watched(pc, ps, pe, pcnt, self._ctrl, self.command,
                             self.setup.periods_per_tick, step, self.out, self.row,
                             self.period, self.record_every, self._scratch, self.counts,
                             g.consts.enc_res, g.brake_m_per_s2, g.stop_m)
        if ran:  # periods of the chunk that ran away
            # the load the valve carries is what it was getting, not the command: a
            # runaway is voltage limited (back-EMF at 2 m/s is most of the supply), and
            # primed with the command's 15 A the close held 13.5 A of "gas" and let the
            # valve on into its stop
            g.trip(tick, "stop", (self.counts, prev, prev2), self.current, ran * pc.dt_current)
            if left > 0:
                self._advance_guarded(left)

    def _advance_guarded(self, left: int | None = None) -> None:
        """A tick (or its last `left` current periods) under the drive's own safe close, at
        its own loop rate."""
        ps, pe, pcnt = self.state
        step = self.guard.periods
        left = self.setup.periods_per_tick if left is None else left
        while left > 0:
            n = min(step, left)
            i_cmd = self.guard.current(self.counts)
            self.row, self.period, self.counts, self.current = advance_tick(
                self.setup.plant_consts, ps, pe, pcnt, self._ctrl, i_cmd, n, self.out,
                self.row, self.period, self.record_every, self._scratch)
            left -= n

    def trace(self) -> Trace:
        pc = self.setup.plant_consts
        meta = {"valve": self.setup.valve.name, "node": self.node, "over_bus": True,
                "step_s": pc.h, "dt_current": pc.dt_current,
                "seatings": int(self.state[2][model.SEATINGS]), **drive_limits(self.setup)}
        return Trace(record_skews(self.out[: self.row].copy(), self.setup.plant.sensors), meta)

    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.state[0])) and np.all(np.isfinite(self.state[1])))


class PlantNode:
    """Drives of one or more valves on one bus."""

    def __init__(self, bus: can.BusABC, drives: list[HostedDrive], n_ticks: int = 0,
                 lockstep: bool = True, also_own: Iterable[int] = ()) -> None:
        """`also_own`: ids of a node sharing this connection (the one-process sequencer), which
        no one else may send either."""
        self.bus = bus
        self.n_ticks = n_ticks  # the run's length, for the loop that drives this node
        self.lockstep = lockstep
        self.drives = {d.node: d for d in drives}
        self.counters = FrameCounters()
        self.rx = Receiver(bus, self.counters)
        self._cmd = {frames.frame_id(FK.COMMAND, n): n for n in self.drives}
        self._known = frames.known_ids()
        own = [frames.frame_id(FK.FEEDBACK, n) for n in self.drives]
        own += [frames.frame_id(FK.HEARTBEAT, frames.drive_id(n)) for n in self.drives]
        self.own = OwnFrames(bus, [*own, *also_own])
        self.watch: nmt.PeerWatch | None = None  # the node's heartbeat consumer, if any
        # id -> the handler of a node sharing this connection (the one-process sequencer)
        self.forward: dict[int, Callable[[can.Message], int]] = {}
        self.rss_start = math.nan  # resident memory at the run's start (a process node)
        self.missed_ticks: list[int] = []  # ticks a command did not come for (the first ones)
        self.late_ticks: list[int] = []  # ticks a late command stood in for (the first ones)
        self.tick = 0
        self.published = -1  # the last tick whose feedback went out (none yet)
        self._sync_id = frames.frame_id(FK.SYNC)
        self._sync = layout(FK.SYNC)
        self._sync_seq = SequenceTracker(modulo=frames.COUNTER_MODULO)
        self.sync_block: int | None = None  # the sequencer's last SYNC, unwrapped (lockstep)
        self.paced_waits = 0  # ticks the plant waited for the sequencer's SYNC
        self.paced_wait_s = 0.0
        # TEST ONLY (controller/deliberate_bug.py): a stall while it waits for a command
        self.bug = AnswerBug.from_env(PLANT_ENV)
        if self.bug is not None and self.bug.where == "receive":
            if hasattr(bus, "read_at"):
                bus.bug = self.bug  # type: ignore[attr-defined]  (inside the bus's read)
            self.bug = None

    def paced_until(self) -> int | None:
        """The last tick the sequencer's pace lets the plant publish, or None (no SYNC has
        come: a sequencer that does not pace, or none)."""
        if self.sync_block is None:
            return None
        return self.sync_block * SYNC_EVERY_TICKS + PACE_SLACK_TICKS

    def send(self, msg: can.Message) -> None:
        self.own.sent(msg)
        self.bus.send(msg)

    def warm_up(self) -> None:
        """Load the compiled tick before the clock starts (a first call costs ~0.3 s), and
        bring the trace's pages in: with memory locked as it is touched (hil/realtime.py),
        the first write to each fresh page of it in the loop held a tick for 4.5-4.8 ms of
        the plant's own CPU (transparent huge pages zeroed on first touch, measured)."""
        for d in self.drives.values():
            d.out.fill(0.0)
            scratch = model.plant_state()
            advance_tick(d.setup.plant_consts, *scratch, d._ctrl, 0.0, 1, d.out[:0], 0, 0, 1,
                         d._scratch)
            scratch = model.plant_state()
            g = d.guard
            advance_watched(d.setup.plant_consts, *scratch, d._ctrl, 0.0, 1, 1, d.out[:0], 0,
                            0, 1, d._scratch, 0, g.consts.enc_res, g.brake_m_per_s2, g.stop_m)
            # the drive's own close (hil/drive_guard.py) runs the cascade: loading it at the
            # first trip held the plant's loop 12-17 ms of its own CPU (measured, issue 23)
            c = d.guard.loop or d.guard.consts
            s, si = cascade.ctrl_state()
            cascade.latch_fault(s, si, c, 0)
            cascade.step(s, si, c, 0, True)

    def publish(self) -> None:
        for d in self.drives.values():
            self.send(d.feedback(self.tick))
        self.published = self.tick

    def poll(self, timeout: float = 0.0) -> int:
        """Handle waiting frames (the first may be waited for); returns commands accepted."""
        got = 0
        msg = self.rx.recv(timeout)
        while msg is not None:
            got += self.handle(msg)
            msg = self.rx.recv(0)
        return got

    def handle(self, msg: can.Message) -> int:
        """Take one received frame through the node's gate (protocol/receive.py: kind, id and
        length checked before a handler sees it, each frame counted once); returns commands
        accepted."""
        gate = getattr(self, "_gate", None)
        if gate is None:
            gate = self._gate = self._make_gate()
        return gate.take(msg)

    def _make_gate(self) -> Gate:
        gate = Gate(self.counters, self._other)
        for fid, node in self._cmd.items():
            gate.listen([fid], layout(FK.COMMAND, node).length, self._on_command)
        gate.listen([self._sync_id], self._sync.length, self._on_sync)
        gate.listen(nmt.HEARTBEAT_IDS, None, self._on_heartbeat)
        return gate

    def _other(self, msg: can.Message) -> int:
        fid = msg.arbitration_id
        if fid in self.forward and fid not in self.own.ids:
            self.counters.ignored += 1  # the one-process sequencer's: handed on
            self.forward[fid](msg)
            return 0
        return other_frame(msg, self.counters, self.own, self._known, self._foreign)

    def _foreign(self, fid: int) -> None:
        if self.lockstep:
            raise ConflictError(f"tick {self.tick}: a frame on 0x{fid:03X}, which only "
                                "this plant sends: another sender on the bus")

    def _on_heartbeat(self, msg: can.Message) -> int:
        if nmt.take(msg, self.counters, self.own, self.watch) == "foreign":
            # someone else on a drive's heartbeat id (a forged STOPPED would end the peers as
            # if the run were over): say the true state at once, then, in lockstep, end
            producer = getattr(self, "producer", None)
            if producer is not None and nmt.heartbeat_node(msg.arbitration_id) in {
                    frames.drive_id(n) for n in self.drives}:
                producer.refute()
            self._foreign(msg.arbitration_id)
        return 0

    def _on_command(self, msg: can.Message) -> int:
        c = self.counters
        fid = msg.arbitration_id
        node = self._cmd[fid]
        d = self.drives[node]
        cmd = layout(FK.COMMAND, node)
        values = cmd.unpack(msg.data)
        if values is None:
            c.reject("wrong_length" if len(msg.data) != cmd.length else "out_of_range")
            return 0
        seq, current, enable, fault_reset = values
        if 1 <= (int(seq) - self.published) % MOD <= AHEAD_TICKS:
            # an answer to a feedback not yet sent: no loop sent it (issue 18's attacker held
            # the valve at its stop so, +15 A stamped a tick ahead, taken as the next tick's
            # answer before that feedback went out). Counted and dropped
            c.reject("conflict")
            d.command_conflicts += 1
            d.guard.saw_conflict(self.tick)
            return 0
        back = (self.tick - int(seq)) % MOD  # 0: answers the feedback just published
        if back == 0 and d.command_tick != self.tick:
            self._take(d, msg, current, enable, fault_reset, self.tick)
            return 1
        if back == (self.tick - d.command_tick) % MOD and d.command_tick >= 0:
            if bytes(msg.data) == d.command_data:  # the same command again: a duplicate
                c.repeated += 1
                d.command_repeats += 1
                return 0
            # a second, different command for the tick: another sender on the bus (a
            # controller without feedback sends none, so its own cannot differ). Which one is
            # the loop's cannot be told, so neither is used: in lockstep the run ends; in
            # real time the drive undoes the command the first one set and takes the valve to
            # its seat itself (before, the first stood: a stranger racing the controller
            # after each feedback drove the coil's current)
            c.reject("conflict")
            if self.lockstep:
                raise ConflictError(f"tick {d.command_tick}: two different commands for "
                                    f"node {node}: another sender on 0x{fid:03X}")
            d.command_conflicts += 1
            d.guard.saw_conflict(self.tick)   # no hand-back while a stranger is about
            if not d.guard.tripped:
                d.command = d.command_before
                d.trip(self.tick, "conflict")
            return 0
        if back == 1 and d.command_tick < self.tick - 1:
            # the answer to the previous feedback, late: a drive keeps the newest command it
            # received, so it stands in if this tick's command does not come
            c.late += 1
            if len(self.late_ticks) < MISSED_TICKS_KEPT:
                self.late_ticks.append(self.tick - 1)
            self._take(d, msg, current, enable, fault_reset, self.tick - 1)
            return 0
        c.stale += 1  # an answer to an older feedback (or none): too late to use
        return 0

    def _on_sync(self, msg: can.Message) -> int:
        """The sequencer's pace: its counter counts blocks of SYNC_EVERY_TICKS, mod 256 (the
        plant is never more than one block and the slack ahead, so it unwraps)."""
        c = self.counters
        values = self._sync.unpack(msg.data)
        if values is None:
            c.reject("wrong_length" if len(msg.data) != self._sync.length else "out_of_range")
            return 0
        block = int(values[0])
        verdict = self._sync_seq.classify(block)
        if not verdict.fresh:
            c.count_stale(verdict.verdict)
            return 0
        c.accepted += 1
        # the first is sent as the run starts (block 0); each later one moves on by its gap
        self.sync_block = block if self.sync_block is None else \
            self.sync_block + 1 + verdict.missing
        return 0

    def _take(self, d: HostedDrive, msg: can.Message, current: float, enable: float,
              fault_reset: float, tick: int) -> None:
        self.counters.accepted += 1
        d.command_before = d.command
        d.command = current if enable else 0.0
        d.command_tick = tick
        d.command_data = bytes(msg.data)
        if tick == self.tick:
            # the controller is alive: it answered this tick in time. A late answer stands in
            # (the newest command the drive has) but the watchdog counts on: answers a tick
            # late, every one, kept it from tripping while the loop, a period slower, lifted
            # the exhaust to 7.11 mm (+0.87) each cycle, and three late in a row on its
            # close landed it at 0.11 m/s (helper-41)
            d.last_fresh_tick = self.tick
        if fault_reset:
            # hands the valve back only once the safe close has landed, to a seat-ward command
            d.guard.reset(d.command, self.tick)

    def waiting_for(self) -> list[int]:
        """Drives whose command for the current tick has not arrived."""
        return [n for n, d in self.drives.items() if d.command_tick != self.tick]

    def advance(self) -> None:
        """End the tick: a drive without its command reuses the last (counted) until its
        watchdog trips (hil/drive_guard.py)."""
        for d in self.drives.values():
            if d.command_tick != self.tick:
                self.counters.missed += 1
                if len(self.missed_ticks) < MISSED_TICKS_KEPT:
                    self.missed_ticks.append(self.tick)
                # the watchdog arms with the first command, as a heartbeat consumer's does
                if d.last_fresh_tick >= 0 and not d.guard.tripped:
                    why = d.guard.due(self.tick - d.last_fresh_tick, d.at_rest_on_seat(),
                                      d.counts, d.counts_prev)
                    if why is not None:
                        d.trip(self.tick, why)
            d.advance(self.tick)
        self.tick += 1

    def stalled(self, seconds: float) -> None:
        """Real time: this process was held `seconds` (the clock moved on, the valves did not):
        the commands in force are stale, so a drive whose watchdog that exceeds takes over,
        unless its valve is at rest on the seat."""
        for d in self.drives.values():
            if d.last_fresh_tick < 0 or d.guard.tripped:
                continue
            if seconds >= d.guard.watchdog_ticks * d.setup.ctrl_consts.dt and \
                    not d.at_rest_on_seat():
                d.trip(self.tick, "stall")


@njit(cache=True)
def advance_watched(pc: model.PlantConsts, ps: np.ndarray, pe: np.ndarray, pcnt: np.ndarray,
                    ctrl: np.ndarray, i_cmd: float, periods: int, step: int, out: np.ndarray,
                    row: int, period: int, record_every: int, scratch: np.ndarray,
                    counts: int, enc_res: float, brake: float, stop: float
                    ) -> tuple[int, int, int, float, int, int, int, int]:
    """`advance_tick` of `periods` current periods in chunks of `step` (the guard's period),
    the stop guard's rule (`runaway_at`) after each; `counts`: the encoder at the tick's start.
    Returns (row, period, counts, current) as advance_tick does, then the periods left, the
    two samples before the last (the trip's velocity and acceleration) and the length of the
    chunk that ran away (0: none; else the rest of the tick is not run, the guard's close
    takes it)."""
    prev = prev2 = counts  # the first chunk's acceleration: no older sample at this spacing
    current = 0.0
    left = periods
    while left > 0:
        n = min(step, left)
        row, period, new, current = advance_tick(pc, ps, pe, pcnt, ctrl, i_cmd, n, out, row,
                                                 period, record_every, scratch)
        left -= n
        if runaway_at(new, prev, enc_res, n * pc.dt_current, brake, stop):
            return row, period, new, current, left, prev, prev2, n
        prev2, prev = prev, new
    return row, period, prev, current, 0, prev, prev2, 0
