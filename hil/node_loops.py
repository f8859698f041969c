"""Each node as its own process: the loops behind `lvvactl plant|controller|sequence`.

Every node sends its heartbeat every 0.1 s of wall time from start to end (boot-up first:
peers that knew it forget its counters) and watches its peers' (`lvvactl.protocol.nmt`).
Start-up: the sequencer waits for the controllers it serves, sends what falls due within its
lead, then announces itself; the plant waits for all of them, then runs. The plant ends a run
with a STOPPED heartbeat, on which the others stop too (only the plant's drives' ids count,
and only once nothing more has come from the plant for nmt.STOP_CONFIRM_S: a forged STOPPED
the plant's feedback or heartbeat follows is counted `refuted` and the node goes on; the
plant answers a heartbeat forged on its own id with its true state at once). Any other
peer's STOPPED (a controller an NMT master stopped) is noted and ends nothing.

Lockstep: the plant keeps to the sequencer's SYNC pace (hil/sequencer.py: it waits when more
than PACE_SLACK_TICKS past the last SYNC's tick). A peer silent for longer than
`peer_timeout_s` (default 1 s) ends the node with
`PeerSilent`, naming the peer; silence counts only over time the node itself has heard
(its receiver's `heard`: a node back from its own stall or start-up work reads its backlog,
its peers' heartbeats in it, before any peer is silent) and not over time the machine's run
queue was full (hil/cpu_pressure.py: a peer runnable but not run is not dead; the timeout
stretches at most STRETCH_MAX times on a saturated machine); a node that ends on an error sends
no STOPPED, so every other node ends the same way, naming the first peer that went silent.
Real time: silence is met by the fault paths (feedback lost, command timeout) and a restarted
node rejoins; a plant silent past `--rejoin-wait` (nmt.REJOIN_WAIT_S: it is the run's clock, and
no restarted one came) ends the controller and the sequencer with `PeerSilent` (before, a node
that missed the plant's STOPPED, or outlived it, waited forever).
SIGINT/SIGTERM end any loop cleanly.
"""

from __future__ import annotations

import gc
import os
import signal
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from lvvactl import compiled
from lvvactl.controller.node import ControllerNode
from lvvactl.errors import FaultError
from lvvactl.hil import cpu_pressure
from lvvactl.hil.bus import bus_socket
from lvvactl.hil.plant_node import PlantNode
from lvvactl.hil.realtime import enter_realtime, is_realtime, leave_realtime
from lvvactl.hil.sequencer import SequencerNode
from lvvactl.hil.socket_drops import socket_drops
from lvvactl.hil.timing import SPIN_RT_S, SPIN_S, LatencyStats, wait_until
from lvvactl.own_time import WorkLog, stamp
from lvvactl.protocol import frames, nmt

FK = frames.FrameKind
WATCH_EVERY_S = 0.05  # how often a loop looks at its peers' silence
LINGER_S = 0.05  # real time: a sequencer handles frames this long after the plant's STOPPED
EVENTS_KEPT = 10_000  # the real-time report times this many missed deadlines, late commands
ANSWER_SPIN_RT_S = 0.0003  # SCHED_FIFO: spin this long for a command, then sleep in select()
# the plant's own work in a tick (feedback out; the step after the answer) is kept when it
# took this share of a period or more: ≈ 0.05-0.2 ms of a 1 ms period as a rule
PLANT_WORK_SLOW = 0.25


def rss_mb() -> float:
    """Resident memory of this process now (Linux), for the memory-flat check."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


class PeerSilent(FaultError):
    """An expected peer (real time: the plant) has been silent longer than the peer timeout."""


def settle_heap() -> None:
    """Move everything allocated at start-up (numba, scipy, the DBC: ~150 MB) out of the
    collector's sight, so that a full collection during the run does not walk it and stall the
    loop for milliseconds; what the loop allocates is still collected. Under SCHED_FIFO the
    collector is off (hil/realtime.py) and this is skipped: the collection itself takes
    ≈ 100 ms, which a FIFO task spends holding its CPU from every other one."""
    if not gc.isenabled():
        return
    gc.collect()
    gc.freeze()


class Stop:
    """Set by SIGINT/SIGTERM."""

    def __init__(self) -> None:
        self.requested = False

    def install(self) -> Stop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: setattr(self, "requested", True))
        return self


@dataclass
class NodeRun:
    """How a node's loop ended: normally, stopped by the plant or a signal, or on an error."""

    report: RealtimeReport | None = None
    stopped_by: str | None = None
    error: FaultError | None = None
    peer_restarts: int = 0
    scheduling: list[str] = field(default_factory=list)  # what --rt-priority did
    # kernels compiled or loaded after the node said it was ready (lvvactl.compiled): none,
    # or its warm-up missed one and the loop paid for it
    compiled_after_ready: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        out: dict = {"stopped_by": self.stopped_by, "peer_restarts": self.peer_restarts,
                     "scheduling": self.scheduling or ["default scheduler"],
                     "compiled_after_ready": self.compiled_after_ready}
        if self.error is not None:
            out["error"] = str(self.error)
        if self.report is not None:
            out["realtime"] = self.report.as_dict()
        return out


def _check_peers(watch: nmt.PeerWatch, now: float) -> None:
    """Lockstep: PeerSilent if any peer is silent beyond the peer timeout."""
    quiet = watch.silent(now)
    if quiet is not None:
        node, seconds = quiet
        raise PeerSilent(f"{watch.name(node)} silent for {seconds:.1f} s (peer timeout "
                         f"{watch.timeout_s:g} s; time the machine's run queue was full "
                         "not counted): lockstep cannot go on")


def _check_never_heard(watch: nmt.PeerWatch, now: float, since: float, plants: Iterable[int],
                       wait_s: float) -> None:
    """PeerSilent if no plant has been heard `wait_s` after the node started: a controller
    started on a bus without a plant, or restarted after its plant had ended, waited for ever
    (outside fault injector: still running after 100 s)."""
    plants = list(plants)
    if now - since > wait_s and not any(p in watch.last for p in plants):
        names = ", ".join(watch.name(p) for p in plants)
        raise PeerSilent(f"{names} never heard in {now - since:.1f} s (--wait {wait_s:g} s): "
                         "no plant on this bus (or it ended before this node started)")


def _check_plants(watch: nmt.PeerWatch, now: float, plants: Iterable[int],
                  rejoin_wait_s: float) -> None:
    """Real time: PeerSilent if a plant is silent beyond `rejoin_wait_s`, the time a
    restarted plant is given to come back."""
    quiet = watch.silent(now, plants, rejoin_wait_s)
    if quiet is not None:
        node, seconds = quiet
        raise PeerSilent(f"{watch.name(node)} silent for {seconds:.1f} s (--rejoin-wait "
                         f"{rejoin_wait_s:g} s; time the machine's run queue was full not "
                         "counted): the plant is the run's clock, no STOPPED came and no "
                         "restarted plant rejoined")


def hear(node: PlantNode | SequencerNode | ControllerNode, producer: nmt.Producer | None,
         ends: Iterable[int] = ()) -> None:
    """Link a node's peer watch to what its receiver has heard (silence is judged up to it),
    and to the peers whose STOPPED ends it; the node to its heartbeat producer (a forgery of
    its heartbeat is answered with the true state)."""
    assert node.watch is not None
    node.watch.heard = lambda: node.rx.heard
    node.watch.excused = cpu_pressure.excused_s  # a full run queue is no peer's death
    node.watch.ends = node.watch.ends | frozenset(ends)
    if isinstance(producer, nmt.Producer):
        node.producer = producer


def wait_for_nodes(node: PlantNode | SequencerNode, producer: nmt.Producer,
                   among: Iterable[int], timeout_s: float, stop: Stop | None = None) -> None:
    """Handle frames until every node in `among` has said it is operational (announcing
    ourselves meanwhile)."""
    assert node.watch is not None
    hear(node, producer)
    among = list(among)
    t_end = time.perf_counter() + timeout_s
    while missing := node.watch.not_ready(among):
        now = time.perf_counter()
        if stop is not None and stop.requested:
            raise KeyboardInterrupt
        if now > t_end:
            names = ", ".join(node.watch.name(n) for n in missing)
            raise FaultError(f"no operational heartbeat from {names} within {timeout_s:g} s: "
                             "start them on the same bus (lvvactl controller / sequence)")
        producer.tick(now)
        msg = node.rx.recv(0.02)
        if msg is not None:
            node.handle(msg)


@dataclass
class RealtimeReport:
    ticks: int = 0
    latency: LatencyStats = field(default_factory=LatencyStats)
    lateness: LatencyStats = field(default_factory=LatencyStats)
    missed_deadlines: int = 0
    late_commands: int = 0
    stalls: int = 0
    stalls_s: float = 0.0  # time lost in them
    # when (time.perf_counter, the clock every process on the machine shares) each missed
    # deadline fell and how late it was, and each tick whose command came late: a test holds
    # them against what an idle probe met at the same moment (tests/support.py StallMonitor)
    missed_at: list[tuple[float, float]] = field(default_factory=list)
    late_at: list[float] = field(default_factory=list)
    span_s: list[float] = field(default_factory=lambda: [0.0, 0.0])  # the clock's start, end
    # the plant loop's own time: its work in each tick, beside the wall time (own_time.py)
    work: WorkLog = field(default_factory=lambda: WorkLog(float("inf")))
    gaps: WorkLog = field(default_factory=lambda: WorkLog(float("inf")))  # between waits
    # commands no loop sends: a second one for a tick already answered (the same again, or
    # another), or one for a feedback not yet sent. With no stranger on the bus they are the
    # controller's (an outside tester's controller stamping every 600th command with the
    # tick before: 6 late commands that no one's time explained, under the bounds)
    wrong_commands: int = 0

    def as_dict(self) -> dict:
        return {"ticks": self.ticks, "command_latency": self.latency.summary(),
                "tick_lateness": self.lateness.summary(),
                "missed_deadlines": self.missed_deadlines,
                "missed_pct": 100.0 * self.missed_deadlines / max(self.ticks, 1),
                "late_commands": self.late_commands,
                "late_pct": 100.0 * self.late_commands / max(self.ticks, 1),
                "stalls": self.stalls, "stalls_s": self.stalls_s,
                "missed_at": self.missed_at, "late_at": self.late_at, "span_s": self.span_s,
                "own_time": self.work.as_dict(), "own_gaps": self.gaps.as_dict(),
                "wrong_commands": self.wrong_commands}


def run_plant(node: PlantNode, n_ticks: int, dt: float, lockstep: bool, stop: Stop,
              producer: nmt.Producer, peer_timeout_s: float = nmt.PEER_TIMEOUT_S,
              progress: Callable[[int], None] | None = None,
              rt_priority: int | None = None,
              started: Callable[[], None] | None = None) -> NodeRun:
    """The plant's loop; lockstep waits for every command, real time keeps the clock.
    `rt_priority`: SCHED_FIFO for the loop (hil/realtime.py), entered as it starts;
    `started()` is called as the clock starts (tick 0 follows within 10 ms)."""
    run = NodeRun(report=None if lockstep else RealtimeReport())
    if run.report is not None:
        run.report.work = WorkLog(PLANT_WORK_SLOW * dt)
        # and every stretch between its waits, the wait for a command included: a stall while
        # it waits for the controller made the command late and the plant's own ticks clean
        run.report.gaps = node.rx.time_gaps(PLANT_WORK_SLOW * dt)
    assert node.watch is not None
    node.watch.timeout_s = peer_timeout_s
    ready = compiled.signatures()  # warmed up (the command's build): what is loaded now
    settle_heap()
    if rt_priority is not None:
        run.scheduling = enter_realtime(rt_priority)
    node.rss_start = rss_mb()  # memory locked by now: the figure a flat run keeps
    if is_realtime():
        # under SCHED_FIFO a task that spins near 100 % is throttled by the kernel (50 ms of
        # every second: "sched: RT throttling activated", seen at 3 kHz): spin less than half
        # of each period, sleep the rest
        spin, answer_spin = min(SPIN_RT_S, 0.15 * dt), min(ANSWER_SPIN_RT_S, 0.3 * dt)
    else:  # the default scheduler wakes a sleeper milliseconds late: spin
        spin, answer_spin = SPIN_S, dt
    producer.operational()
    if started is not None:
        started()
    if run.report is not None:
        # what the peers sent while this node started (their boot-up, heartbeats, a
        # sequencer's first triggers) is read now, not at the first tick: read there, it
        # held tick 0 for 0.7-1.9 ms of the plant's own CPU (measured, two helpers running),
        # and the loop's own timing rightly called its late command the plant's
        node.poll(0.0)
    t0 = time.perf_counter() + 0.01
    if run.report is not None:
        run.report.span_s = [t0, t0]
    try:
        for k in range(n_ticks):
            if stop.requested:
                run.stopped_by = "signal"
                break
            if progress is not None and k % 3000 == 0:
                progress(k)
            if run.report is None:
                if k % 256 == 0:  # ≤ 50 ms at lockstep's pace: the peers' silence
                    _check_peers(node.watch, time.perf_counter())
                _lockstep_tick(node, producer, peer_timeout_s)
            else:
                late = _realtime_tick(node, t0 + k * dt, dt, run.report, producer, spin,
                                      answer_spin)
                if late > 2 * dt:  # a stall: time moves on, as on a real drive (no burst)
                    t0 += late
                    run.report.stalls += 1
                    run.report.stalls_s += late
    except FaultError as exc:
        run.error = exc  # no STOPPED: the peers' watches name the silent one
    else:
        producer.stop()
    finally:
        leave_realtime()
        if run.report is not None:
            run.report.span_s[1] = time.perf_counter()
            run.report.wrong_commands = sum(d.command_conflicts + d.command_repeats
                                            for d in node.drives.values())
    run.peer_restarts = node.watch.restarts
    run.compiled_after_ready = compiled.compiled_since(ready)
    return run


def _lockstep_tick(node: PlantNode, producer: nmt.Producer, peer_timeout_s: float) -> None:
    limit = node.paced_until()
    if limit is not None and node.tick > limit:  # the sequencer was held: wait for its SYNC
        start = time.perf_counter()
        node.paced_waits += 1
        assert node.watch is not None
        try:
            _wait_while(node, producer, peer_timeout_s,
                        lambda: node.tick > (node.paced_until() or 0),
                        lambda: node.watch.name(frames.SEQUENCER_NODE_ID),
                        f"SYNC past tick {limit}")
        finally:  # also when it gave up: the report says how long it waited
            node.paced_wait_s += time.perf_counter() - start
    node.publish()
    _wait_while(node, producer, peer_timeout_s, node.waiting_for,
                lambda: ", ".join(node.watch.name(frames.controller_node_id(n))
                                  for n in node.waiting_for()), "command")
    producer.tick(time.perf_counter())
    node.advance()


def _wait_while(node: PlantNode, producer: nmt.Producer, peer_timeout_s: float,
                waiting: Callable[[], object], who: Callable[[], str], what: str) -> None:
    """Handle frames while `waiting()`, heartbeats out and the peers watched; after the peer
    timeout, `PeerSilent` naming `who()` and the `what` that did not come."""
    start = time.perf_counter()
    excused = node.watch.excused if node.watch is not None else None
    excused_start = excused() if excused is not None else 0.0
    next_watch = start + WATCH_EVERY_S
    while waiting():
        now = time.perf_counter()
        producer.tick(now)
        if now - start > peer_timeout_s:  # judged, like PeerWatch, on the time not excused
            held = excused() - excused_start if excused is not None else 0.0
            if now - start - held > peer_timeout_s:
                raise PeerSilent(f"tick {node.tick}: {who()} silent for {now - start:.1f} s "
                                 f"({held:.1f} s of it with the machine's run queue full), "
                                 f"no {what} (peer timeout {peer_timeout_s:g} s, stretched "
                                 f"by CPU pressure to at most {cpu_pressure.STRETCH_MAX:g}×):"
                                 " lockstep cannot go on")
        if now >= next_watch:
            _check_peers(node.watch, now)
            next_watch = now + WATCH_EVERY_S
        node.poll(WATCH_EVERY_S)


def _realtime_tick(node: PlantNode, deadline: float, dt: float, report: RealtimeReport,
                   producer: nmt.Producer, spin_s: float, answer_spin_s: float) -> float:
    node.rx.wait_begins()  # the wait for the deadline is no work of the loop's
    late = wait_until(deadline, spin_s)
    woke = node.rx.wait_ends()
    report.lateness.add(late)
    if late > 0.5 * dt:
        report.missed_deadlines += 1
        if len(report.missed_at) < EVENTS_KEPT:
            report.missed_at.append((deadline, late))
        node.stalled(late)  # held past a drive's watchdog: its commands are stale, it takes over
    # what came after this tick's command is read before the next feedback goes out: a
    # command for a tick not yet published is then seen for what it is (no loop can answer a
    # feedback not sent: a stranger's, dropped), not taken as the next tick's answer
    node.poll(0.0)
    node.publish()
    report.work.add(woke)  # its own work from its wake-up to the feedback out
    if node.bug is not None:  # TEST ONLY (controller/deliberate_bug.py): while it waits
        node.bug.strike()
    t_pub = time.perf_counter()
    end = deadline + 0.9 * dt
    while node.waiting_for():
        now = time.perf_counter()
        left = end - now
        if left <= 0:
            report.late_commands += len(node.waiting_for())
            if len(report.late_at) < EVENTS_KEPT:
                report.late_at.append(deadline)
            break
        # spin first: a select() that sleeps costs ~100-200 µs of wake-up on this VM's idle
        # cores; under SCHED_FIFO only a short while, then sleep (the core is not ours alone)
        wait = 0.0 if now - t_pub < answer_spin_s else left
        if node.poll(wait) and not node.waiting_for():
            report.latency.add(time.perf_counter() - t_pub)
    answered = stamp()
    node.advance()
    producer.tick(answered[0])
    report.work.add(answered)  # and from the answer (or its due time) to the tick's end
    report.ticks += 1
    return late


def run_controller(node: ControllerNode, stop: Stop, producer: nmt.Producer,
                   plant_ids: Iterable[int], spin: bool = False,
                   peer_timeout_s: float = nmt.PEER_TIMEOUT_S,
                   rt_priority: int | None = None,
                   rejoin_wait_s: float = nmt.REJOIN_WAIT_S,
                   wait_s: float = nmt.PLANT_WAIT_S) -> NodeRun:
    """Answer feedback until the plant stops (its STOPPED heartbeat), a signal, (real
    time) the plant silent for `rejoin_wait_s`, or no plant heard within `wait_s`.

    `spin` (real time): poll without sleeping, yielding the core between polls; a select()
    that sleeps costs ≈ 150-200 µs of wake-up per frame on this machine's idle cores."""
    run = NodeRun()
    plants = set(plant_ids)
    watch = node.watch
    assert watch is not None
    watch.timeout_s = peer_timeout_s
    hear(node, producer, plants)
    if not node.lockstep and node.rx.stamped:  # the plant's deadlines, seen in the arrivals
        for v in node.valves.values():
            v.feedback_seq.cadence = True
    # booted once it can serve: its boot-up went out 1.4 s before it answered (the kernels'
    # warm-up), and a master that reads the identity on boot-up (canopen's default) timed out
    node.warm_up()
    ready = compiled.signatures()
    if not node.lockstep:
        node.time_answers()
    settle_heap()
    if rt_priority is not None:
        run.scheduling = enter_realtime(rt_priority)
    producer.boot()
    producer.operational()
    if is_realtime():  # a FIFO task that spins starves its core: sleep in select() instead
        spin = False
        timeout = 0.001
    else:
        timeout = 0.0 if spin else 0.001 if node.lockstep else 0.0002
    run = _serve(node, run, stop, producer, plants, timeout, spin,
                 None if node.lockstep else node.watchdog, rejoin_wait_s=rejoin_wait_s,
                 wait_s=wait_s)
    sock = bus_socket(node.bus)  # while the bus is open: what its receive queue dropped
    node.socket_drops = None if sock is None else socket_drops(sock)
    run.compiled_after_ready = compiled.compiled_since(ready)
    return run


def run_sequencer(node: SequencerNode, stop: Stop, producer: nmt.Producer,
                  controller_ids: Iterable[int], plant_ids: Iterable[int],
                  wait_s: float = 30.0, peer_timeout_s: float = nmt.PEER_TIMEOUT_S,
                  rt_priority: int | None = None,
                  rejoin_wait_s: float = nmt.REJOIN_WAIT_S) -> NodeRun:
    run = NodeRun()
    watch = node.watch
    assert watch is not None
    watch.timeout_s = peer_timeout_s
    plants = set(plant_ids)
    hear(node, producer, plants)
    if not node.lockstep and node.rx.stamped:  # the plant's deadlines, seen in the arrivals
        node.clock_stream.cadence = True
    producer.boot()
    wait_for_nodes(node, producer, controller_ids, wait_s, stop=stop)
    if node.master is not None:  # CANopen: configure the drives by SDO, to operation enabled
        def pump() -> None:
            msg = node.rx.recv(0.002)
            if msg is not None:
                node.handle(msg)
            producer.tick(time.perf_counter())

        node.master.configure_while(pump)
    settle_heap()
    if rt_priority is not None:
        run.scheduling = enter_realtime(rt_priority)
    node.start()  # lockstep: the first triggers are out; now the plant may start
    producer.operational()
    return _serve(node, run, stop, producer, plants, 0.001,
                  linger_s=0.0 if node.lockstep else LINGER_S, rejoin_wait_s=rejoin_wait_s)


def _serve(node: ControllerNode | SequencerNode, run: NodeRun, stop: Stop,
           producer: nmt.Producer, plants: set[int], timeout: float, spin: bool = False,
           realtime_watchdog: Callable[[float], None] | None = None,
           linger_s: float = 0.0, rejoin_wait_s: float = nmt.REJOIN_WAIT_S,
           wait_s: float | None = None) -> NodeRun:
    """The receive loop a controller and a sequencer share: handle frames until a plant's
    STOPPED has stood (nmt.PeerWatch.ended: nothing from the plant after it), a signal, or a
    fault; heartbeats out; in lockstep the peers watched every WATCH_EVERY_S, in real time
    `realtime_watchdog` (if any) each pass and the plant's silence against `rejoin_wait_s`
    every WATCH_EVERY_S. `linger_s`: after the plant's end, go on handling
    frames this long (real time: the frames others sent before they saw it, such as a last
    fault's status, are still on their way). `wait_s`: no plant heard this long after the
    start ends the node (None: no limit)."""
    watch = node.watch
    assert watch is not None
    started = time.perf_counter()
    next_watch = started + WATCH_EVERY_S
    try:
        while not stop.requested:
            msg = node.rx.recv(timeout)
            if spin and msg is None:
                os.sched_yield()
            now = time.perf_counter()
            if msg is not None:
                node.handle(msg)
            producer.tick(now)
            if wait_s is not None and now >= next_watch:
                _check_never_heard(watch, now, started, plants, wait_s)
            if not node.lockstep:
                if realtime_watchdog is not None:
                    realtime_watchdog(now)
                if now >= next_watch:
                    # only the plant's long silence ends a node here (a restarted controller,
                    # sequencer or plant rejoins): one that missed the plant's STOPPED, or
                    # outlived its plant, waited forever
                    _check_plants(watch, now, plants, rejoin_wait_s)
                    next_watch = now + WATCH_EVERY_S
            elif now >= next_watch:
                _check_peers(watch, now)
                next_watch = now + WATCH_EVERY_S
            ended = watch.ended(plants)
            if ended is not None:
                run.stopped_by = watch.name(ended)
                break
        else:
            run.stopped_by = "signal"
        t_end = time.perf_counter() + linger_s
        while run.stopped_by != "signal" and (left := t_end - time.perf_counter()) > 0:
            msg = node.rx.recv(left)
            if msg is not None:
                node.handle(msg)
    except FaultError as exc:
        run.error = exc
    finally:
        leave_realtime()
    run.peer_restarts = watch.restarts
    return run
