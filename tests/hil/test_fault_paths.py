"""One test per fault path of the controller and the plant, each failing if its check goes.

Feedback (controller): stale, repeated (same or different), lost (a gap), late (back after the
timeout), missing (the watchdog). Commands (plant): stale, repeated (same or different),
late, missing (reuse, then the timeout), replayed from 256 ticks back. New paths: a frame on
an id only the node sends, a lockstep trigger after its tick, a drive reporting itself
disabled, fault reset refused off the seat and accepted on it, and the valve held open by the
old FEEDBACK_LOST path (issue 9) now closing and coming back after a reset.

The nodes run over real virtual `can.Bus` connections; time is driven by the test.
"""

from __future__ import annotations

import functools
import uuid

import can
import numpy as np
import pytest

from lvvactl.controller import cascade, faults
from lvvactl.controller.node import ConflictError
from lvvactl.hil import assemble
from lvvactl.hil.bus import open_bus
from lvvactl.hil.plant_node import ConflictError as PlantConflict
from lvvactl.protocol import frames
from lvvactl.protocol.fastcodec import layout

FK = frames.FrameKind
OPEN = frames.TriggerAction.OPEN


@pytest.fixture
def exhaust(leg):
    return assemble.setups_for(leg)[1:]  # the exhaust drive, node 2, 3 kHz


@pytest.fixture
def buses():
    channel = f"virtual:faults-{uuid.uuid4().hex[:8]}"
    opened = [open_bus(channel) for _ in range(3)]
    yield opened
    for b in opened:
        b.shutdown()


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _fb(tick: int, counts: int = 0, status: int = 1) -> can.Message:
    bits = [(status >> k) & 1 for k in range(5)]
    return layout(FK.FEEDBACK, 2).pack(tick % 65536, counts, 0.0, *bits)


def _cmd(seq: int, current: float = 0.5, reset: int = 0) -> can.Message:
    return layout(FK.COMMAND, 2).pack(seq % 65536, current, 1, reset)


def _commands(bus: can.BusABC) -> list[tuple]:
    out = []
    while (m := bus.recv(0)) is not None:
        if m.arbitration_id == 0x392:
            out.append(layout(FK.COMMAND, 2).unpack(m.data))
    return out


def _controller(bus, setups, lockstep=False, clock=None):
    ctrl = assemble.controller_node(bus, setups, lockstep=lockstep)
    if clock is not None:
        ctrl.clock = clock
    return ctrl


# --- feedback, at the controller ---------------------------------------------------------

def test_stale_feedback_is_not_stepped_on(exhaust, buses):
    a, b, _ = buses
    ctrl = _controller(a, exhaust)
    v = ctrl.valves[2]
    for k in range(6):
        b.send(_fb(k, counts=10 * k))
        ctrl.poll()
    state = [x.copy() for x in v.state]
    _commands(b)
    b.send(_fb(3, counts=999))  # an older sample, out of order
    assert ctrl.poll() == 0 and _commands(b) == []
    assert ctrl.counters.stale == 1 and v.tick == 5
    assert all(np.array_equal(x, y) for x, y in zip(state, v.state, strict=True))


def test_repeated_feedback_is_not_stepped_on_twice(exhaust, buses):
    a, b, _ = buses
    ctrl = _controller(a, exhaust)
    v = ctrl.valves[2]
    for k in range(4):
        b.send(_fb(k))
        ctrl.poll()
    ticks = int(v.state[1][cascade.TICK])
    _commands(b)
    b.send(_fb(3))  # the same frame again
    # same seq, other content: real time cannot tell which is real, but one of the two came
    # from a second sender (issue 18: a spoof one tick ahead won the race 560 times in 735,
    # only `repeated` counted): a conflict, and the feedback can no longer be trusted
    b.send(_fb(3, counts=500))
    assert ctrl.poll() == 0 and _commands(b) == []
    assert ctrl.counters.repeated == 1 and int(v.state[1][cascade.TICK]) == ticks
    assert ctrl.counters.conflict == 1 and v.flags & faults.FEEDBACK_LOST


def test_lockstep_feedback_repeated_with_other_content_ends_the_run(exhaust, buses):
    a, b, _ = buses
    ctrl = _controller(a, exhaust, lockstep=True)
    b.send(_fb(0))
    ctrl.poll()
    b.send(_fb(0))  # an identical repeat is harmless
    ctrl.poll()
    b.send(_fb(0, counts=7))
    with pytest.raises(ConflictError, match="two different feedback frames"):
        ctrl.poll()


def test_a_gap_in_feedback_is_counted_lost_and_the_tick_follows(exhaust, buses):
    a, b, _ = buses
    clock = Clock()
    ctrl = _controller(a, exhaust, clock=clock)
    v = ctrl.valves[2]
    b.send(_fb(0))
    ctrl.poll()
    clock.t += 4 * v.consts.dt  # the plant sends one a period: three were lost meanwhile
    b.send(_fb(4))
    assert ctrl.poll() == 1
    assert ctrl.counters.lost == 3 and v.tick == 4
    cmds = _commands(b)
    assert [c[0] for c in cmds] == [0, 4]  # each command answers its feedback's tick


def test_feedback_further_ahead_than_the_time_allows_is_a_conflict(exhaust, buses):
    """Issue 18: the plant alone sends feedback, one a period; a frame 500 ticks ahead one
    period after the last cannot be its, and taking it re-anchored the tick (the real
    frames then stale). Real time: counted, not stepped on, the valve faulted; lockstep:
    the run ends."""
    a, b, _ = buses
    clock = Clock()
    ctrl = _controller(a, exhaust, clock=clock)
    v = ctrl.valves[2]
    for k in range(3):
        b.send(_fb(k))
        ctrl.poll()
        clock.t += v.consts.dt
    _commands(b)
    b.send(_fb(502))
    assert ctrl.poll() == 0 and _commands(b) == []
    assert ctrl.counters.conflict == 1 and v.tick == 2 and v.flags & faults.FEEDBACK_LOST
    b.send(_fb(3))  # the plant's own next one is still taken: the tick was not re-anchored
    assert ctrl.poll() == 1 and v.tick == 3
    lock = _controller(a, exhaust, lockstep=True)
    for k in range(3):
        b.send(_fb(k))
    lock.poll()
    b.send(_fb(4))  # lockstep: every tick comes, so even one skipped is another sender
    with pytest.raises(ConflictError, match="ticks ahead"):
        lock.poll()


def test_replayed_feedback_never_re_anchors_the_tick(exhaust, buses):
    """Issue 18: 100 recorded feedback frames replayed in a burst resynced the tracker (a
    run of stale frames that follow each other looked like a restarted plant): every later
    opening 38 ms late. While the plant's own stream goes on, a replay stays stale."""
    a, b, _ = buses
    clock = Clock()
    ctrl = _controller(a, exhaust, clock=clock)
    v = ctrl.valves[2]
    for k in range(200):
        b.send(_fb(k, counts=k))
        ctrl.poll()
        clock.t += v.consts.dt
    for k in range(100):  # the replay, all at once
        b.send(_fb(50 + k, counts=50 + k))
    ctrl.poll()
    assert v.tick == 199 and ctrl.counters.stale == 100 and v.feedback_seq.resyncs == 0
    b.send(_fb(200, counts=200))
    assert ctrl.poll() == 1 and v.tick == 200 and ctrl.counters.lost == 0


def _running(bus, exhaust, peer: can.BusABC):
    """A real-time controller on a test-driven clock that has stepped on feedback 0."""
    clock = Clock()
    ctrl = _controller(bus, exhaust, clock=clock)
    peer.send(_fb(0))
    ctrl.poll()
    return clock, ctrl, ctrl.valves[2]


def test_missing_feedback_latches_feedback_lost_and_sends_no_command_for_it(exhaust, buses):
    """No feedback for the timeout: FEEDBACK_LOST latched and told at once, but no command, and
    the node's tick stays the last feedback's (the plant's clock). The zero-current commands
    the watchdog used to send, stamped with ticks of its own, were taken by a plant that came
    back from a stall as its answers; the drive's own watchdog closes the valve instead
    (tests/hil/test_drive_guard.py)."""
    a, b, _ = buses
    clock, ctrl, v = _running(a, exhaust, b)
    cascade.trigger(*v.state, v.consts, cascade.OPEN_ACTION, 0.005, 0.016, 0.02)
    b.send(_fb(1))
    ctrl.poll()
    assert _commands(b)[-1][0] == 1
    timeout = v.consts.fb_timeout_ticks * v.consts.dt
    clock.t += 0.9 * timeout
    assert ctrl.watchdog(clock()) == 0  # jitter below the timeout: nothing latched
    assert not v.flags & faults.FEEDBACK_LOST
    clock.t += 0.2 * timeout
    assert ctrl.watchdog(clock()) == 0
    assert v.flags & faults.FEEDBACK_LOST and v.mode == cascade.FAULT
    sent = list(iter(functools.partial(b.recv, 0), None))
    assert v.tick == 1 and not [m for m in sent if m.arbitration_id == 0x392]
    status = [frames.decode(m) for m in sent if m.arbitration_id == frames.frame_id(FK.STATUS, 2)]
    assert status and status[-1].signals["state"] == frames.ControllerState.FAULT
    b.send(_fb(2))  # feedback back: answered, for its own tick
    ctrl.poll()
    assert v.tick == 2 and [c[0] for c in _commands(b)] == [2]


def test_a_starved_controller_steps_on_the_feedback_waiting_rather_than_latching_it_lost(
        exhaust, buses):
    """A loop the scheduler held for longer than the timeout wakes to a backlog of feedback:
    that feedback came, so it is stepped on, not taken for lost (a CI run under three CPU
    hogs latched FEEDBACK_LOST so, with the frames waiting)."""
    a, b, _ = buses
    clock, ctrl, v = _running(a, exhaust, b)
    for k in range(1, 6):  # sent while the controller was held
        b.send(_fb(k))
    clock.t += 3 * v.consts.fb_timeout_ticks * v.consts.dt
    assert ctrl.watchdog(clock()) == 5  # one command for each feedback waiting
    assert v.tick == 5 and not v.flags & faults.FEEDBACK_LOST and v.mode != cascade.FAULT
    clock.t += 1.1 * v.consts.fb_timeout_ticks * v.consts.dt  # and now none is waiting
    assert ctrl.watchdog(clock()) == 0
    assert v.flags & faults.FEEDBACK_LOST and v.tick == 5


def test_the_plants_stopped_waiting_ends_the_wait_for_feedback_without_a_fault(exhaust, buses):
    a, b, _ = buses
    clock, ctrl, v = _running(a, exhaust, b)
    ctrl.watch = assemble.peer_watch(exhaust, 1.0)
    # the plant (drive 2) ended
    b.send(frames.encode_heartbeat(frames.drive_id(2), frames.NmtState.STOPPED))
    clock.t += 3 * v.consts.fb_timeout_ticks * v.consts.dt
    assert ctrl.watchdog(clock()) == 0
    assert ctrl.watch.stopped_by == frames.drive_id(2) and v.faults == 0 and v.mode != cascade.FAULT


def test_real_time_tells_a_fault_at_once_lockstep_on_the_status_ticks(exhaust, buses):
    """Real time: the status frame goes out as the fault latches (a fault in a run's last
    ticks went unreported, up to 30 ticks to the next status); lockstep keeps its ticks."""
    for lockstep, told in ((False, True), (True, False)):
        a, b, _ = buses
        ctrl = _controller(a, exhaust, lockstep=lockstep)
        v = ctrl.valves[2]
        for k in range(3):
            b.send(_fb(k))
        ctrl.poll()
        while b.recv(0) is not None:
            pass
        ctrl.latch(v, faults.DRIVE_FAULT)
        b.send(_fb(3))  # tick 3: not a status tick (every 30)
        ctrl.poll()
        status = [frames.decode(m) for m in iter(functools.partial(b.recv, 0), None)
                  if m.arbitration_id == frames.frame_id(FK.STATUS, 2)]
        assert bool(status) is told, lockstep
        if told:
            assert status[0].signals["state"] == frames.ControllerState.FAULT
            assert status[0].signals["fault_count"] == 1


def _loop(plant, ctrl, pbus, clock, ticks, deliver=lambda k: True):
    """Real-time-like closed loop, time driven by the test: feedback k reaches the controller
    only if deliver(k) (else the bus loses it)."""
    dt = ctrl.valves[2].consts.dt
    x = []
    for _ in range(ticks):
        k = plant.tick
        plant.publish()
        clock.t += dt
        if deliver(k):
            ctrl.poll()
        else:
            while ctrl.bus.recv(0) is not None:
                pass
        ctrl.watchdog(clock())
        plant.poll()
        plant.advance()
        x.append(plant.drives[2].state[0][0])
    return np.array(x)


def test_feedback_back_after_a_loss_closes_the_valve_and_a_reset_brings_the_leg_back(
        exhaust, buses):
    """Issue 9: feedback lost mid-opening for longer than the timeout, then back: the
    controller used to keep tracking the opening (valve at 6.24 mm, never closed)."""
    pbus, cbus, _ = buses
    clock = Clock()
    plant = assemble.plant_node(pbus, exhaust, 5000, lockstep=False)
    ctrl = _controller(cbus, exhaust, clock=clock)
    v = ctrl.valves[2]
    seat = v.consts.seat_band
    _loop(plant, ctrl, pbus, clock, 3)
    cascade.trigger(*v.state, v.consts, cascade.OPEN_ACTION, 0.00624, 0.016, 0.2)  # long hold
    lost = range(plant.tick + 30, plant.tick + 30 + 2 * v.consts.fb_timeout_ticks)
    x = _loop(plant, ctrl, pbus, clock, 600, deliver=lambda k: k not in lost)
    assert v.flags & faults.FEEDBACK_LOST and v.mode == cascade.FAULT
    assert x.max() > 1e-3  # it was opening
    assert x[-1] <= seat and np.all(x[-100:] <= seat)  # closed and held on the seat
    # the way back: a reset (as the sequencer sends it) clears it, and the valve opens again
    cbus_tx = buses[2]
    cbus_tx.send(frames.encode_control(2, (v.tick + 1) % 256, True))
    _loop(plant, ctrl, pbus, clock, 3)
    assert v.mode == cascade.SEATED and v.flags == 0 and v.resets == 1
    cbus_tx.send(frames.encode_trigger(2, (v.tick + 1) % 256, OPEN, 0.00624, 0.016, 0.024))
    x = _loop(plant, ctrl, pbus, clock, 150)
    assert x.max() == pytest.approx(0.00624, rel=0.05)


def test_feedback_back_after_a_long_loss_finds_the_valve_closed_and_comes_back(exhaust, buses):
    """100 ms without feedback mid-opening: longer than the fault's close and than the drive's
    watchdog. The drive closed the valve itself meanwhile (its commands stopped); when feedback
    returns the controller has latched FEEDBACK_LOST and sees the drive faulted (DRIVE_FAULT),
    its close starts from where the valve is (no step of the reference: issue 9's 6 mm
    following error asking for 13 A), and a reset brings the LEG back."""
    pbus, cbus, tx = buses
    clock = Clock()
    plant = assemble.plant_node(pbus, exhaust, 5000, lockstep=False)
    ctrl = _controller(cbus, exhaust, clock=clock)
    v, d = ctrl.valves[2], plant.drives[2]
    _loop(plant, ctrl, pbus, clock, 3)
    cascade.trigger(*v.state, v.consts, cascade.OPEN_ACTION, 0.00624, 0.016, 0.2)
    lost = plant.tick + 30
    back = lost + round(0.1 / v.consts.dt)
    x = _loop(plant, ctrl, pbus, clock, back - plant.tick, deliver=lambda k: k < lost)
    assert x.max() > 3e-3  # it was opening
    assert d.disabled and d.guard.trips[0][1] == "watchdog"  # the drive took over
    assert d.state[0][0] <= v.consts.seat_band  # and closed the valve
    follow, current = [], []
    for _ in range(round(2 * v.consts.fault_close_time / v.consts.dt)):
        _loop(plant, ctrl, pbus, clock, 1)
        follow.append(abs(v.state[0][cascade.FOLLOW]))
        current.append(abs(v.state[0][cascade.I_CMD]))
    assert v.flags & faults.FEEDBACK_LOST and v.flags & faults.DRIVE_FAULT
    assert v.mode == cascade.FAULT
    assert not d.disabled and d.guard.handbacks == 1  # seated: the valve is the loop's again
    assert d.state[0][0] <= v.consts.seat_band
    assert max(follow) < 0.05 * v.consts.follow_limit  # tracking the close from where it was
    assert max(current) < v.consts.i_cont  # the fault's slow profile, not a slam
    tx.send(frames.encode_control(2, (v.tick + 1) % 256, True))
    _loop(plant, ctrl, pbus, clock, 3)
    assert v.mode == cascade.SEATED and v.flags == 0
    tx.send(frames.encode_trigger(2, (v.tick + 1) % 256, OPEN, 0.00624, 0.016, 0.024))
    x = _loop(plant, ctrl, pbus, clock, 150)
    assert x.max() == pytest.approx(0.00624, rel=0.05)


def test_reset_is_refused_until_the_fault_close_has_landed(exhaust, buses):
    a, b, _ = buses
    ctrl = _controller(a, exhaust)
    v = ctrl.valves[2]
    s, si = v.state
    si[cascade.TICK] = 100
    s[cascade.X_EST] = 0.004  # open
    cascade.latch_fault(s, si, v.consts, faults.FOLLOWING_ERROR)
    assert not cascade.reset(s, si, v.consts)  # the close has not run: refused
    assert v.mode == cascade.FAULT and v.flags & faults.FOLLOWING_ERROR
    close_ticks = round(v.consts.fault_close_time / v.consts.dt) + 1
    si[cascade.TICK] += close_ticks
    # over, but still off the seat (a drive that was off while it ran): refused, and the
    # close starts again from where the valve is, so it lands gently
    assert not cascade.reset(s, si, v.consts)
    assert s[cascade.TJ_X0] == 0.004 and s[cascade.TJ_T0] == si[cascade.TICK] * v.consts.dt
    s[cascade.X_EST] = 0.5 * v.consts.seat_band
    assert not cascade.reset(s, si, v.consts)  # seated, but its close is still running
    si[cascade.TICK] += close_ticks
    assert cascade.reset(s, si, v.consts)
    assert v.mode == cascade.SEATED and v.flags == 0


def test_a_trigger_in_fault_is_refused_and_counted(exhaust, buses):
    a, b, _ = buses
    ctrl = _controller(a, exhaust)
    v = ctrl.valves[2]
    b.send(_fb(0))
    ctrl.poll()
    cascade.latch_fault(*v.state, v.consts, faults.FOLLOWING_ERROR)
    b.send(frames.encode_trigger(2, 2, OPEN, 0.005, 0.016, 0.02))
    b.send(_fb(1))
    b.send(_fb(2))
    ctrl.poll()
    assert v.refused_triggers == 1 and v.mode == cascade.FAULT


def test_a_drive_reporting_itself_disabled_latches_drive_fault_until_reset(exhaust, buses):
    a, b, _ = buses
    ctrl = _controller(a, exhaust)
    v = ctrl.valves[2]
    b.send(_fb(0))
    ctrl.poll()
    off = int(frames.DriveStatus.FAULT | frames.DriveStatus.TIMEOUT_DISABLED)
    b.send(_fb(1, status=off))
    ctrl.poll()
    assert v.flags & faults.DRIVE_FAULT and v.mode == cascade.FAULT
    b.send(frames.encode_control(2, 2, True))
    for k in range(2, 2 + 3 * v.consts.fb_timeout_ticks):
        b.send(_fb(k, status=off))
        ctrl.poll()
    cmds = _commands(b)
    assert cmds[-1][3] == 1  # the drive is told to reset ...
    assert v.mode == cascade.FAULT  # ... but the controller waits for it to be enabled
    b.send(_fb(v.tick + 1))  # the drive is back: the valve was seated, nothing to close
    ctrl.poll()
    assert v.mode == cascade.SEATED and v.flags == 0 and v.resets == 1
    b.send(_fb(v.tick + 1, status=off))  # off again, and no reset asked for: FAULT stays
    for k in range(v.tick + 1, v.tick + 200):
        b.send(_fb(k))
        ctrl.poll()
    assert v.mode == cascade.FAULT and v.faults == 2
    b.send(frames.encode_control(2, (v.tick + 1) % 256, True))  # the sequencer's next reset
    for k in range(v.tick + 1, v.tick + 4):
        b.send(_fb(k))
        ctrl.poll()
    assert v.mode == cascade.SEATED and v.flags == 0 and v.resets == 2


def test_a_drive_that_trips_while_a_reset_still_stands_latches_drive_fault(exhaust, buses):
    """A reset request (the CANopen controlword's fault reset, or the sequencer's, which
    resets until it sees the status) stands until the next period; a drive that trips while
    it stands must still fault the loop: before, the trip went unseen, the loop ran on with
    its opening, and the drive handed the valve back to it once its safe close had landed
    (outside attack: +1.48 A for a period, then a landing at 0.10-0.11 m/s, each hand-back)."""
    a, b, _ = buses
    ctrl = _controller(a, exhaust)
    v = ctrl.valves[2]
    b.send(_fb(0))
    ctrl.poll()
    assert v.mode != cascade.FAULT
    off = int(frames.DriveStatus.FAULT | frames.DriveStatus.TIMEOUT_DISABLED)
    ctrl.request_reset(v)  # a reset standing (the controlword's, or a late one)
    b.send(_fb(1, status=off))  # and the drive's trip arriving while it stands
    ctrl.poll()
    assert v.mode == cascade.FAULT and v.flags & faults.DRIVE_FAULT


# --- commands, at the plant --------------------------------------------------------------

def _plant(bus, setups, lockstep=False):
    """A plant that has published tick 0, as its loop does before any command can answer."""
    plant = assemble.plant_node(bus, setups, 400, lockstep=lockstep)
    plant.publish()
    return plant


def _advance(plant) -> None:
    """One tick of the plant's loop: advance, then the next feedback out (a command answers
    a feedback sent; one for a tick not yet published is a stranger's)."""
    plant.advance()
    plant.publish()


def test_a_command_for_this_tick_is_taken(exhaust, buses):
    a, b, _ = buses
    plant = _plant(a, exhaust)
    b.send(_cmd(0, 0.5))
    assert plant.poll() == 1 and plant.drives[2].command == 0.5
    assert plant.counters.accepted == 1


def test_a_stale_command_is_dropped_and_not_counted_late(exhaust, buses):
    a, b, _ = buses
    plant = _plant(a, exhaust)
    for _ in range(5):
        _advance(plant)
    b.send(_cmd(2, 3.0))  # answers tick 2 at tick 5
    assert plant.poll() == 0
    assert plant.drives[2].command == 0.0
    assert (plant.counters.stale, plant.counters.late) == (1, 0)


def test_a_command_replayed_256_ticks_later_is_stale(exhaust, buses):
    """An 8-bit counter matched a replayed command 256 ticks on (issue 9: 8.4 A applied
    against 2.31 A); the 16-bit tick does not."""
    a, b, _ = buses
    plant = _plant(a, exhaust)
    for _ in range(300):
        _advance(plant)
    b.send(_cmd(300 - 256, 8.4))
    assert plant.poll() == 0 and plant.drives[2].command == 0.0
    assert plant.counters.stale == 1


def test_a_repeated_command_is_dropped_a_different_one_trips_the_drive(exhaust, buses):
    """The same command twice is a duplicate; a different one for the same tick is a second
    sender (a controller without feedback sends none): in real time neither is used, the
    command before them is restored and the drive takes the valve to its seat itself."""
    a, b, _ = buses
    plant = _plant(a, exhaust)
    b.send(_cmd(0, 0.5))
    b.send(_cmd(0, 0.5))
    b.send(_cmd(0, 2.0))  # real time: same seq, other content
    plant.poll()
    d = plant.drives[2]
    assert plant.counters.repeated == 1 and plant.counters.conflict == 1
    assert d.command == 0.0 and d.disabled and d.guard.by_reason["conflict"] == 1


def test_lockstep_command_repeated_with_other_content_ends_the_run(exhaust, buses):
    a, b, _ = buses
    plant = _plant(a, exhaust, lockstep=True)
    b.send(_cmd(0, 0.5))
    plant.poll()
    _advance(plant)
    b.send(_cmd(0, 0.7))  # a second, different answer to tick 0
    with pytest.raises(PlantConflict, match="two different commands"):
        plant.poll()


def test_a_late_command_stands_in_and_keeps_the_drive_enabled(exhaust, buses):
    """Every command a tick late: each stands in as the newest, and the drive stays on."""
    a, b, _ = buses
    plant = _plant(a, exhaust)
    for k in range(60):  # 20 ms, longer than the 10 ms command timeout
        plant.poll()
        _advance(plant)
        b.send(_cmd(k, 0.3))  # answers tick k, arrives during tick k+1
    d = plant.drives[2]
    assert not d.disabled and d.command == 0.3
    assert plant.counters.late == 59 and plant.counters.stale == 0


def test_missing_commands_reuse_the_last_then_the_drive_takes_over_until_reset(exhaust, buses):
    """A push (not seat-ward) and then no commands: the last one stands in for the drive's
    watchdog periods, then the drive takes over and says so; a command without reset changes
    nothing, a reset before its safe close has landed is refused, one after is taken."""
    a, b, _ = buses
    plant = _plant(a, exhaust)
    d = plant.drives[2]
    b.send(_cmd(0, 0.5))
    plant.poll()
    _advance(plant)
    watchdog = d.guard.watchdog_ticks
    for _ in range(watchdog - 1):
        _advance(plant)
    assert not d.disabled and d.command == 0.5  # the last command stands in
    _advance(plant)
    assert d.disabled and plant.counters.missed == watchdog
    fb = frames.decode(d.feedback(plant.tick)).signals["drive_status"]
    assert fb & frames.DriveStatus.TIMEOUT_DISABLED and fb & frames.DriveStatus.FAULT
    assert not fb & frames.DriveStatus.ENABLED
    b.send(_cmd(plant.tick, 0.2))  # a command without reset: still the drive's
    plant.poll()
    assert d.disabled
    _advance(plant)
    # the valve stayed on its seat (0.5 A is below the cracking force) but was driven open:
    # the drive closes it from there (held at once, a valve leaving its seat with the
    # opening's current in the coil cracked open and fell back at 0.055 m/s, outside attack),
    # and a reset before that close has landed is refused
    c = d.setup.ctrl_consts
    assert d.state[0][0] <= c.seat_band
    b.send(_cmd(plant.tick, -0.1, reset=1))
    plant.poll()
    assert d.disabled and d.guard.refused_resets == 1
    for _ in range(round(c.fault_close_time / c.dt) + 5):
        _advance(plant)
    assert d.state[0][0] <= c.seat_band  # the reference never rose
    # landed: a reset with an opening current is not handed the valve, a seat-ward one is
    b.send(_cmd(plant.tick, 0.2, reset=1))
    plant.poll()
    assert d.disabled and d.guard.refused_opening == 1
    _advance(plant)
    b.send(_cmd(plant.tick, -0.1, reset=1))
    plant.poll()
    assert not d.disabled and d.command == -0.1 and d.guard.handbacks == 1


def test_the_drives_watchdog_arms_with_the_first_command(exhaust, buses):
    a, _, _ = buses
    plant = _plant(a, exhaust)
    for _ in range(60):  # 20 ms before any controller answers: start-up, not a lost loop
        _advance(plant)
    assert not plant.drives[2].disabled


def test_feedback_reports_the_drive_clipping(exhaust, buses):
    a, _, _ = buses
    plant = _plant(a, exhaust)
    d = plant.drives[2]
    d.command = 15.0  # the current loop saturates the 60 V supply at once
    plant.advance()
    status = frames.decode(d.feedback(plant.tick)).signals["drive_status"]
    assert status & frames.DriveStatus.VOLTAGE_LIMITED
    d.command = 0.0
    for _ in range(30):
        plant.advance()
    status = frames.decode(d.feedback(plant.tick)).signals["drive_status"]
    assert not status & frames.DriveStatus.VOLTAGE_LIMITED


# --- frames no one else may send, and lockstep's ticks ------------------------------------

def test_a_frame_on_an_id_only_this_node_sends(exhaust, buses):
    a, b, _ = buses
    for lockstep in (False, True):
        plant = _plant(a, exhaust, lockstep)
        b.send(_fb(0, counts=4))  # someone else publishes the plant's feedback
        if lockstep:
            with pytest.raises(PlantConflict, match="only this plant sends"):
                plant.poll()
        else:
            plant.poll()
            assert plant.counters.wrong_sender == 1
    ctrl = _controller(a, exhaust, lockstep=True)
    b.send(_cmd(0))
    with pytest.raises(ConflictError, match="only this controller sends"):
        ctrl.poll()


def test_a_lockstep_trigger_after_its_tick_ends_the_run(exhaust, buses):
    a, b, _ = buses
    ctrl = _controller(a, exhaust, lockstep=True)
    for k in range(10):
        b.send(_fb(k))
    ctrl.poll()
    b.send(frames.encode_trigger(2, 5, OPEN, 0.005, 0.016, 0.02))  # tick 5, now 9
    with pytest.raises(ConflictError, match="after it"):
        ctrl.poll()
    # real time: a trigger naming one of the 16 ticks just past takes effect at the next
    # tick, counted late. Once the master has been seen stamping its triggers with their tick
    # (three in a row on time), one older than that window is refused and counted, never
    # applied (issue 18: a burst after a 2 s sequencer stop held a valve open 170 ms out of
    # phase); a master that does not stamp (examples/canopen_sequencer.py) is still served
    # on arrival
    rt = _controller(a, exhaust, lockstep=False)
    v = rt.valves[2]
    late_ok = 16
    for k in range(10):
        b.send(_fb(k))
    rt.poll()
    b.send(frames.encode_trigger(2, 8, OPEN, 0.005, 0.016, 0.02))  # tick 8, next 10
    rt.poll()
    assert rt.counters.late == 1 and v.pending[0][0] == 10
    v.pending.clear()
    b.send(frames.encode_trigger(2, 200, OPEN, 0.005, 0.016, 0.02))  # no stamp near: arrival
    rt.poll()
    assert not v.stamped and v.pending[0][0] == 10 and rt.counters.stale == 0
    v.pending.clear()
    for k in range(10, 13):  # three stamped, each on its tick
        b.send(frames.encode_trigger(2, k + 1, OPEN, 0.005, 0.016, 0.02))
        b.send(_fb(k))
        rt.poll()
    assert v.stamped
    v.pending.clear()
    for k in range(13, 13 + late_ok + 20):
        b.send(_fb(k))
    rt.poll()
    b.send(frames.encode_trigger(2, 13, OPEN, 0.005, 0.016, 0.02))  # 35 ticks late
    b.send(frames.encode_trigger(2, 200, OPEN, 0.005, 0.016, 0.02))  # far past (mod 256)
    rt.poll()
    assert rt.counters.stale == 2 and not v.pending
    c = rt.counters
    assert c.received == c.accepted + c.ignored + c.rejected


# --- the sequencer: its clock, and the faults it resets --------------------------------------

def _sequencer(bus, leg, setups, lockstep=True):
    return assemble.sequencer_node(bus, leg, setups, lockstep=lockstep)


def test_only_a_well_formed_clock_frame_moves_the_sequencer(leg, buses):
    """Issue 9: any frame on the feedback id was taken as the clock (a wrong-length one
    shifted a trigger and the trace diverged)."""
    a, b, _ = buses
    seq = _sequencer(a, leg, assemble.setups_for(leg))
    b.send(layout(FK.FEEDBACK, 1).pack(0, 0, 0.0, 1, 0, 0, 0, 0))
    seq.poll()
    for bad in (can.Message(arbitration_id=0x511, data=b"\x05\x00\x00", is_extended_id=False),
                can.Message(arbitration_id=0x511, data=bytes(8), is_remote_frame=True,
                            is_extended_id=False),
                can.Message(arbitration_id=0x511, data=b"\x01\x00" + bytes(5) + b"\xe0",
                            is_extended_id=False)):  # reserved status bits set
        b.send(bad)
    seq.poll()
    assert seq.tick == 0
    c = seq.counters
    assert (c.wrong_length, c.remote_frame, c.out_of_range) == (1, 1, 1)
    b.send(layout(FK.FEEDBACK, 1).pack(1, 0, 0.0, 1, 0, 0, 0, 0))
    seq.poll()
    assert seq.tick == 1
    b.send(layout(FK.FEEDBACK, 1).pack(9, 0, 0.0, 1, 0, 0, 0, 0))  # a jump: lockstep cannot
    with pytest.raises(Exception, match="jumped"):
        seq.poll()


def test_the_sequencer_reports_each_fault_with_its_cause_and_resets_it(leg, buses):
    a, b, _ = buses
    seq = _sequencer(a, leg, assemble.setups_for(leg), lockstep=False)
    b.send(layout(FK.FEEDBACK, 1).pack(0, 0, 0.0, 1, 0, 0, 0, 0))
    seq.poll()
    fault = frames.ControllerState.FAULT
    b.send(frames.encode_status(2, 0, fault, faults.FEEDBACK_LOST, 0.0, fault_count=1))
    seq.poll()
    assert seq.faults_seen == 1 and seq.fault_events[0].as_dict()["causes"] == ["feedback_lost"]
    resets = [m for m in iter(lambda: b.recv(0), None) if m.arbitration_id == 0x412]
    assert len(resets) == 1 and frames.decode(resets[0]).signals["fault_reset"]
    # one that came and went between two status frames still counts, by the counter
    b.send(frames.encode_status(2, 1, frames.ControllerState.SEATED, 0, 0.0, fault_count=2))
    seq.poll()
    assert seq.faults_seen == 2 and seq.recoveries == 1


def test_stamps_land_on_their_ticks_after_a_plant_stall(exhaust, buses):
    """A stamp names the plant's tick. After a plant stall the watchdog runs the cascade
    through the missing periods, and the node's tick must stay the plant's: counted apart,
    the stamps the sequencer sent after the stall read as late, and with late triggers
    refused every reset was, and the valve stayed in FAULT (seen at issue 18 before the
    drive-safety merge)."""
    a, b, _ = buses
    clock = Clock()
    ctrl = _controller(a, exhaust, clock=clock)
    v = ctrl.valves[2]
    for k in range(5):
        b.send(_fb(k))
        ctrl.poll()
        clock.t += v.consts.dt
    clock.t += 1.1 * v.consts.fb_timeout_ticks * v.consts.dt  # the plant held: no feedback
    ctrl.watchdog(clock())
    assert v.flags & faults.FEEDBACK_LOST
    b.send(_fb(5))  # the plant goes on where it was
    ctrl.poll()
    assert v.tick == 5 == v.feedback_seq.count
    for k in range(6, 10):  # stamped two ahead of the plant's tick, as the sequencer does
        b.send(frames.encode_control(2, (k + 1) % 256, True))
        b.send(_fb(k))
        ctrl.poll()
    assert ctrl.counters.stale == 0 and ctrl.counters.late == 0
    b.send(frames.encode_trigger(2, 11, OPEN, 0.005, 0.016, 0.02))  # for plant tick 11
    ctrl.poll()
    assert v.pending[-1][0] == 11
