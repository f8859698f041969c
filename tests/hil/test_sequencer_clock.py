"""The sequencer's clock and pace, tick by tick (hil/sequencer.py), through a real python-can
bus (virtual) and nothing else: fast enough to judge each mutant of the sequencer's tick
handling (tools/mutate.py, issue 23).

What each test expects comes from the protocol, not from the code: a trigger for tick T goes
out when the clock stands at T - lead (96 ticks in lockstep, 2 in real time), never before,
and carries T mod 256; in lockstep over the bus the sequencer sends SYNC every 16 clock ticks,
its counter the tick over 16 mod 256 (it wraps every 4096 ticks); the clock moves one tick at
a time in lockstep, and anything else is a second sender; a controller in FAULT is sent a
fault reset (controlword bit 7, the tick it lands at named) every 50 ms until it leaves it."""

from __future__ import annotations

import logging
import time
import uuid

import can
import pytest

from lvvactl.hil import assemble
from lvvactl.hil.bus import open_bus
from lvvactl.hil.sequencer import FAULT_LOG_MAX, ConflictError, SequencerNode, Trigger
from lvvactl.protocol import frames, nmt
from lvvactl.protocol.fastcodec import layout

FK = frames.FrameKind
CS = frames.ControllerState
DT = 0.001  # 1 kHz: the reset every 50 ms is 50 ticks
TRIGGER_ID = frames.frame_id(FK.TRIGGER, 2)
CONTROL_ID = frames.frame_id(FK.CONTROL, 2)
SYNC_ID = frames.frame_id(FK.SYNC)


def _trig(*ticks: int) -> list[Trigger]:
    return [Trigger(t, 2, frames.TriggerAction.OPEN, 0.005, 0.016, 0.02, c)
            for c, t in enumerate(ticks)]


def _clock(k: int, counts: int = 0) -> can.Message:
    return layout(FK.FEEDBACK, 2).pack(k % 65536, counts, 0.0, 1, 0, 0, 0, 0)


def _status(state: CS, count: int = 0, flags: int = 0) -> can.Message:
    return frames.encode_status(2, 0, state, flags, 0.0, count)


def _out(b: can.BusABC) -> list[tuple[int, dict]]:
    """What the sequencer sent, in order: (id, signals)."""
    got = []
    while (m := b.recv(0)) is not None:
        d = frames.decode(m)
        got.append((m.arbitration_id, getattr(d, "signals", {})))
    return got


def _trigger_seqs(b: can.BusABC) -> list[int]:
    return [s["seq"] for i, s in _out(b) if i == TRIGGER_ID]


@pytest.fixture
def pair():
    ch = f"virtual:seqclock-{uuid.uuid4().hex[:8]}"
    with open_bus(ch) as a, open_bus(ch) as b:
        yield a, b


def _seq(a: can.BusABC, trig: list[Trigger], lockstep: bool = True, **kw) -> SequencerNode:
    return SequencerNode(a, lambda: iter(trig), DT, 2, lockstep=lockstep, nodes=(2,), **kw)


def _tick(seq: SequencerNode, b: can.BusABC, k: int) -> list[tuple[int, dict]]:
    b.send(_clock(k))
    seq.poll()
    return _out(b)


def test_lockstep_start_sends_what_falls_due_before_the_lead_and_the_first_sync(pair):
    a, b = pair
    seq = _seq(a, _trig(0, 95, 96, 300))
    seq.start()
    got = _out(b)
    assert [s["seq"] for i, s in got if i == TRIGGER_ID] == [0, 95]
    assert [s["sync_counter"] for i, s in got if i == SYNC_ID] == [0]
    assert (seq.sent, seq.syncs_sent, seq.done) == (2, 1, False)


def test_each_trigger_goes_out_exactly_lead_ticks_before_its_tick(pair):
    a, b = pair
    ticks = [0, 95, 96, 97, 150, 300, 301, 700]
    seq = _seq(a, _trig(*ticks))
    seq.start()
    _out(b)
    sent_at = {}
    for k in range(0, 700):
        for i, s in _tick(seq, b, k):
            if i == TRIGGER_ID:
                sent_at[s["seq"]] = k
        assert seq.tick == k
    # ticks 0 and 95 went with the start; each other at its tick - 96, carrying tick mod 256
    assert sent_at == {96 % 256: 0, 97: 1, 150: 54, 300 % 256: 204, 301 % 256: 205,
                       700 % 256: 604}
    assert seq.done and seq.sent == len(ticks) and seq.skipped == 0


def test_sync_every_16_ticks_its_counter_the_tick_over_16_wrapping_past_4096(pair):
    a, b = pair
    seq = _seq(a, [])
    seq.start()
    syncs = [(0, s["sync_counter"]) for i, s in _out(b) if i == SYNC_ID]
    for k in range(0, 4200):
        syncs += [(k, s["sync_counter"]) for i, s in _tick(seq, b, k) if i == SYNC_ID]
    expected = [(0, 0)] + [(k, (k // 16) % 256) for k in range(16, 4200, 16)]
    assert syncs == expected  # tick 0's once (with the start), 4096's counter back at 0
    assert seq.syncs_sent == len(expected) == 1 + 4199 // 16
    assert seq.report()["syncs_sent"] == seq.syncs_sent


def test_a_sequencer_paced_by_a_shared_clock_sends_no_sync(pair):
    """In the plant's own process (lockstep with `clock`) the sequencer is stepped with the
    plant and paces nothing."""
    a, b = pair
    now = [0]
    seq = _seq(a, _trig(10, 120), clock=lambda: now[0])
    seq.start()
    assert _trigger_seqs(b) == [10]
    for k in range(1, 40):
        now[0] = k
        assert seq.poll() == (1 if k == 120 - 96 else 0)
    assert not [i for i, _ in _out(b) if i == SYNC_ID]
    assert "syncs_sent" not in seq.report() and seq.tick == 39


def test_lockstep_ends_at_a_clock_that_jumps(pair):
    a, b = pair
    seq = _seq(a, [])
    for k in range(6):
        _tick(seq, b, k)
    b.send(_clock(7))
    with pytest.raises(ConflictError, match="jumped 2 ticks"):
        seq.poll()
    assert seq.counters.conflict == 1 and seq.tick == 5


def test_a_repeated_clock_frame_is_stale_and_a_different_one_for_the_tick_a_conflict(pair):
    a, b = pair
    seq = _seq(a, [])
    for k in range(4):
        _tick(seq, b, k)
    _tick(seq, b, 3)  # the same frame again: counted, not taken
    assert (seq.tick, seq.counters.repeated, seq.counters.conflict) == (3, 1, 0)
    assert seq.counters.accepted == 4
    b.send(_clock(3, counts=77))
    with pytest.raises(ConflictError, match="two different clock frames"):
        seq.poll()
    assert seq.counters.conflict == 1


def test_real_time_counts_a_conflict_and_goes_on(pair):
    a, b = pair
    seq = _seq(a, [], lockstep=False)
    for k in range(4):
        _tick(seq, b, k)
        time.sleep(DT)
    _tick(seq, b, 3)
    b.send(_clock(3, counts=77))
    seq.poll()
    assert seq.counters.conflict == 1 and seq.tick == 3
    time.sleep(DT)
    _tick(seq, b, 4)
    assert seq.tick == 4 and seq.counters.conflict == 1


def test_a_clock_frame_of_the_wrong_length_moves_no_time(pair):
    a, b = pair
    seq = _seq(a, [])
    _tick(seq, b, 0)
    good = _clock(1)
    b.send(can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data)[:-1],
                       is_extended_id=False))
    seq.poll()
    assert seq.tick == 0 and seq.counters.wrong_length == 1
    assert seq.counters.accepted == 1
    _tick(seq, b, 1)
    assert seq.tick == 1


def test_joining_a_running_clock_skips_what_fell_due_before_it(pair):
    """Real time (lead 2): the first clock frame says where the sequence stands; what fell
    due at that tick or before is skipped and counted, the rest goes on at its phase."""
    a, b = pair
    seq = _seq(a, _trig(100, 400, 500, 501, 503, 510), lockstep=False)
    got = _tick(seq, b, 500)
    assert seq.skipped == 3  # 100, 400 and 500 itself
    assert [s["seq"] for i, s in got if i == TRIGGER_ID] == [501 % 256]  # due by 500 + 2
    time.sleep(DT)
    assert [s["seq"] for i, s in _tick(seq, b, 501) if i == TRIGGER_ID] == [503 % 256]
    assert seq.late_skipped == 0 and seq.sent == 2


def test_a_backlog_skips_only_what_a_controller_would_refuse_as_late(pair):
    """A clock frame read 50 ms after it arrived: the plant stands 50 ticks later, and a
    controller takes a trigger up to 16 ticks late (RT_LATE_TICKS): triggers for ticks before
    tick + 50 - 16 are not sent; the one exactly there still is."""
    a, b = pair
    seq = _seq(a, _trig(0, 40, 83, 84, 85, 200), lockstep=False)
    _tick(seq, b, 0)
    _out(b)
    for k in range(1, 50):
        time.sleep(DT)
        _tick(seq, b, k)
    assert seq.sent == 1  # tick 40's, at tick 38
    late = _clock(50)
    late.timestamp = time.time() - 0.0505
    seq.handle(late)  # as read from a backlog
    assert seq.tick == 50 and seq.late_skipped == 1  # tick 83 < 50 + 50 - 16 = 84
    assert not [i for i, _ in _out(b) if i == TRIGGER_ID]  # 84 is not due by 50 + 2
    for k in range(51, 83):
        time.sleep(DT)
        _tick(seq, b, k)
    assert seq.sent == 2 and seq.late_skipped == 1  # 84 at tick 82: a controller takes it


def test_a_restarted_clock_starts_the_sequence_over(pair):
    a, b = pair
    made = []

    def make():
        made.append(1)
        return iter(_trig(0, 30, 300))

    seq = SequencerNode(a, make, DT, 2, lockstep=False, nodes=(2,))
    for k in range(200, 205):
        _tick(seq, b, k)
        time.sleep(DT)
    assert seq.skipped == 2 and len(made) == 1
    seq.clock_restarted()
    assert seq.tick == -1
    got = _tick(seq, b, 0)  # the plant's ticks from 0 again
    assert len(made) == 2 and seq.tick == 0
    assert seq.skipped == 3  # tick 0's of the new sequence
    assert [s["seq"] for i, s in got if i == TRIGGER_ID] == []
    time.sleep(DT)
    _tick(seq, b, 1)
    for k in range(2, 29):
        time.sleep(DT)
        _tick(seq, b, k)
    assert [s["seq"] for i, s in _tick(seq, b, 29) if i == TRIGGER_ID] == []
    assert seq.sent == 1  # tick 30's went out at tick 28 (lead 2)


def _fault_rig(pair):
    a, b = pair
    now = [0]
    seq = _seq(a, [], clock=lambda: now[0])
    seq.start()
    _out(b)

    def at(k: int, msg: can.Message) -> list[tuple[int, dict]]:
        now[0] = k
        seq.poll()
        seq.handle(msg)
        return [(i, s) for i, s in _out(b) if i == CONTROL_ID]

    return seq, at


def test_a_fault_is_reset_at_once_then_every_50_ms_until_it_clears(pair):
    seq, at = _fault_rig(pair)
    assert at(10, _status(CS.SEATED, 0)) == []
    got = at(11, _status(CS.FAULT, 1, flags=0x4))
    assert [(s["seq"], s["fault_reset"]) for _, s in got] == [((11 + 96) % 256, 1)]
    assert seq.faults_seen == 1 and seq.in_fault == {2: 11}
    assert seq.fault_events[0].as_dict()["tick"] == 11
    assert at(60, _status(CS.FAULT, 1)) == []  # 49 ticks on
    got = at(61, _status(CS.FAULT, 1))  # 50 on: again
    assert [s["seq"] for _, s in got] == [(61 + 96) % 256]
    assert at(62, _status(CS.FAULT, 1)) == [] and seq.resets_sent == 2
    assert seq.faults_seen == 1  # the same fault, its counter unchanged
    at(63, _status(CS.SEATED, 1))
    assert seq.recoveries == 1 and seq.in_fault == {}
    at(64, _status(CS.SEATED, 1))
    assert seq.recoveries == 1
    rep = seq.report()
    assert (rep["resets_sent"], rep["recoveries"], rep["in_fault"]) == (2, 1, [])


def test_faults_that_came_and_went_between_two_status_frames_are_counted(pair):
    seq, at = _fault_rig(pair)
    at(5, _status(CS.SEATED, 14))
    at(6, _status(CS.SEATED, 1))  # the 4-bit counter wrapped: 15, 0, 1
    assert seq.faults_seen == 3 and len(seq.fault_events) == 3 and seq.resets_sent == 0
    assert seq.recoveries == 0


def test_no_reset_before_the_clock_has_a_tick(pair):
    a, b = pair
    seq = _seq(a, [], lockstep=False)
    seq.handle(_status(CS.FAULT, 1))
    assert seq.faults_seen == 1 and seq.resets_sent == 0
    assert not [i for i, _ in _out(b) if i == CONTROL_ID]
    _tick(seq, b, 100)
    got = [s for i, s in _out(b) if i == CONTROL_ID]
    seq.handle(_status(CS.FAULT, 1))
    got += [s for i, s in _out(b) if i == CONTROL_ID]
    assert [s["seq"] for s in got] == [(100 + 2) % 256]  # real time: lead 2


def test_after_a_restart_a_fault_is_reset_at_the_next_status(pair):
    a, b = pair
    seq = _seq(a, [], lockstep=False)
    for k in range(300, 303):
        _tick(seq, b, k)
        time.sleep(DT)
    seq.handle(_status(CS.FAULT, 1))
    assert seq.resets_sent == 1
    seq.clock_restarted()  # the old tick 300 means nothing now
    _tick(seq, b, 0)
    seq.handle(_status(CS.FAULT, 1))
    assert seq.resets_sent == 2


def test_a_status_frame_that_does_not_decode_is_counted_rejected(pair):
    a, b = pair
    seq = _seq(a, [])
    good = _status(CS.FAULT, 1)
    bad = bytearray(good.data)
    bad[1] = (bad[1] & 0xF0) | 7  # a state no controller has (the DBC's 0-4)
    seq.on_status(can.Message(arbitration_id=good.arbitration_id, data=bytes(bad),
                              is_extended_id=False))
    assert seq.counters.rejected == 1 and seq.faults_seen == 0


def test_a_clock_frame_with_a_reserved_bit_set_is_out_of_range_and_moves_no_time(pair):
    a, b = pair
    seq = _seq(a, [])
    _tick(seq, b, 0)
    good = bytearray(_clock(1).data)
    good[7] |= 0x80  # bit 63: no signal of the feedback frame has it
    b.send(can.Message(arbitration_id=_clock(1).arbitration_id, data=bytes(good),
                       is_extended_id=False))
    seq.poll()
    assert seq.tick == 0 and seq.counters.out_of_range == 1
    assert seq.counters.wrong_length == 0


def test_a_different_frame_for_the_tick_is_a_conflict_whichever_its_bytes(pair):
    """Smaller bytes than the frame taken, as well as larger ones."""
    a, b = pair
    seq = _seq(a, [])
    _tick(seq, b, 0)
    b.send(_clock(1, counts=77))
    seq.poll()
    b.send(_clock(1, counts=5))
    with pytest.raises(ConflictError, match="two different clock frames"):
        seq.poll()


def test_a_heartbeat_on_the_sequencers_own_id_from_another_sender_ends_lockstep(pair):
    a, b = pair
    seq = _seq(a, [])
    _tick(seq, b, 0)
    b.send(frames.encode_heartbeat(frames.SEQUENCER_NODE_ID, frames.NmtState.OPERATIONAL))
    with pytest.raises(ConflictError, match="another sender"):
        seq.poll()
    assert seq.counters.wrong_sender == 1


def _watched(a: can.BusABC, trig: list[Trigger], made: list) -> SequencerNode:
    def make():
        made.append(1)
        return iter(trig)

    seq = SequencerNode(a, make, DT, 2, lockstep=False, nodes=(2,))
    seq.watch = nmt.PeerWatch({frames.drive_id(2): "plant (drive 2)"})
    return seq


def test_the_clock_drives_boot_up_starts_the_sequence_over_once_it_has_a_tick(pair):
    a, b = pair
    made: list = []
    seq = _watched(a, _trig(0, 30, 300), made)
    boot = frames.encode_heartbeat(frames.drive_id(2), frames.NmtState.BOOT_UP)
    b.send(boot)  # before its first tick a boot-up is the plant's start: nothing to redo
    assert seq.poll() == 0
    assert seq.tick == -1 and len(made) == 1
    for k in range(200, 203):
        _tick(seq, b, k)
        time.sleep(DT)
    assert seq.skipped == 2
    b.send(boot)  # the plant restarted: its ticks start over
    seq.poll()
    assert seq.tick == -1 and not seq.watch.booted
    time.sleep(DT)
    _tick(seq, b, 0)
    assert len(made) == 2 and seq.tick == 0  # made afresh at the new clock's first tick
    for k in range(1, 29):
        time.sleep(DT)
        _tick(seq, b, k)
    assert seq.sent == 1 and seq.counters.conflict == 0  # tick 30's, at 28: the new sequence


def test_poll_counts_the_triggers_it_sent_and_nothing_else(pair):
    a, b = pair
    made: list = []
    seq = _watched(a, _trig(5, 6), made)
    seq.handle(_clock(0))
    _out(b)
    time.sleep(DT)
    b.send(frames.encode_heartbeat(frames.drive_id(2), frames.NmtState.OPERATIONAL))
    b.send(_status(CS.FAULT, 1))
    b.send(_clock(1))
    b.send(frames.encode_heartbeat(0x11, frames.NmtState.OPERATIONAL))  # nobody watched
    time.sleep(0.002)
    b.send(_clock(2))
    b.send(_clock(3))
    assert seq.poll() == 1  # tick 5's, at tick 3 (lead 2); the heartbeat and status send none
    time.sleep(DT)
    b.send(_clock(4))
    assert seq.poll() == 1 and seq.sent == 2


def test_a_status_frame_taken_is_counted_accepted(pair):
    seq, at = _fault_rig(pair)
    before = seq.counters.accepted
    at(5, _status(CS.SEATED, 0))
    at(6, _status(CS.OPEN, 0))
    assert seq.counters.accepted == before + 2


def test_the_fault_log_keeps_the_first_thousand_and_counts_them_all(pair):
    seq, at = _fault_rig(pair)
    count = 0
    at(1, _status(CS.SEATED, count))
    for k in range(67):  # 15 new faults a frame: the most a 4-bit counter can tell
        count = (count + 15) % 16
        at(2 + k, _status(CS.SEATED, count))
    assert seq.faults_seen == 67 * 15 == 1005
    assert len(seq.fault_events) == FAULT_LOG_MAX == 1000
    assert len(seq.report()["faults"]) == 1000


def test_real_time_logs_the_first_ten_conflicts_and_counts_every_one(pair, caplog):
    a, b = pair
    seq = _seq(a, [], lockstep=False)
    for k in range(3):
        _tick(seq, b, k)
        time.sleep(DT)
    with caplog.at_level(logging.WARNING, logger="lvvactl.hil.sequencer"):
        for n in range(12):
            b.send(_clock(2, counts=100 + n))  # a second, different frame for tick 2
            assert seq.poll() == 0  # a conflict sends nothing
    assert seq.counters.conflict == 12 and seq.tick == 2
    said = [r for r in caplog.records if "counted, not taken" in r.getMessage()]
    assert len(said) == 10


# --- helper-44's kills (an outside tester's 53 hand mutants of hil/sequencer.py: these are
# the behaviour-changing survivors of the first version of this file) --------------------

def test_a_held_lockstep_sequencer_still_sends_every_trigger(pair):
    """Lockstep paces the plant: a held sequencer's backlog is no lateness (a mutant that
    skipped as real time does dropped tick 150's trigger, said nowhere)."""
    a, b = pair
    seq = _seq(a, _trig(150))
    for k in range(11):
        _tick(seq, b, k)
    b.send(_clock(11))
    time.sleep(0.2)  # held 0.2 s with the frame waiting
    seq.poll()
    got = _trigger_seqs(b)
    for k in range(12, 55):
        b.send(_clock(k))
        seq.poll()
        got += _trigger_seqs(b)
    assert got == [150] and seq.late_skipped == 0


def test_real_time_lost_clock_frames_move_the_tick_by_what_was_lost(pair):
    a, b = pair
    seq = _seq(a, _trig(17), lockstep=False)
    for k in range(11):
        _tick(seq, b, k)
        time.sleep(DT)
    time.sleep(5 * DT)  # ticks 11-14 lost
    b.send(_clock(15))
    seq.poll()
    assert _trigger_seqs(b) == [17]  # due by 15 + 2: not 4 ticks late for good
    assert seq.tick == 15 and seq.counters.lost == 4 and seq.counters.conflict == 0


def test_the_tick_unwraps_past_the_16_bit_counter(pair):
    a, b = pair
    seq = _seq(a, _trig(65700))
    got = []
    for k in range(65530, 65611):
        b.send(_clock(k))
        seq.poll()
        got += _trigger_seqs(b)
    assert seq.tick == 65610 and got == [65700 % 256]


def test_lockstep_ends_at_a_stranger_on_the_trigger_id(pair):
    a, b = pair
    seq = _seq(a, [])
    _tick(seq, b, 0)
    b.send(frames.encode_trigger(2, 5, frames.TriggerAction.OPEN))
    with pytest.raises(ConflictError, match=f"0x{TRIGGER_ID:03X}"):
        seq.poll()


def test_a_plant_that_boots_again_right_after_its_tick_0_restarts_the_clock(pair):
    a, b = pair
    seq = _watched(a, [], [])
    _tick(seq, b, 0)
    b.send(frames.encode_heartbeat(frames.drive_id(2), frames.NmtState.BOOT_UP))
    seq.poll()
    assert seq.tick == -1


def test_the_reset_period_is_the_nearest_whole_tick_to_50_ms(pair):
    """333.3 Hz (a 3 kHz loop over 9, which hil/setup.py accepts): 50 ms is 16.7 ticks, so a
    reset every 17 ticks (51 ms), not 16."""
    a, b = pair
    now = [0]
    seq = SequencerNode(a, lambda: iter(()), 9 / 3000, 2, nodes=(2,), clock=lambda: now[0])
    sent = []
    for k in range(10, 60):
        now[0] = k
        seq.poll()
        seq.handle(_status(CS.FAULT, 1, flags=4))
        sent += [k for i, _ in _out(b) if i == CONTROL_ID]
    assert sent[:3] == [10, 27, 44]


def test_with_the_cadence_on_a_spoof_of_the_next_tick_well_early_is_not_taken():
    """As `lvvactl sequence` runs in real time (hil/node_loops.py turns the cadence on): a
    frame for the next tick 0.9 period before the plant's deadline is another sender's. The
    estimate is judged on after 10 frames here (100 in a run), at 20 ms a tick, so the test
    spends 0.3 s; an attempt whose spoof left later than 0.7 period early (this process held
    beside other work: it failed once so in a loaded run) says nothing and is made again."""
    p, n = 0.02, 12
    for _attempt in range(3):
        ch = f"virtual:seqcad-{uuid.uuid4().hex[:8]}"
        with open_bus(ch) as a, open_bus(ch) as b:
            seq = SequencerNode(a, lambda: iter(()), p, 2, lockstep=False, nodes=(2,))
            seq.clock_stream.cadence = True
            seq.clock_stream.cadence_min = 10
            start = time.perf_counter()
            for k in range(n):
                while time.perf_counter() < start + k * p:
                    pass
                _tick(seq, b, k)
            while time.perf_counter() < start + (n - 0.9) * p:
                pass
            b.send(_clock(n, counts=77))
            if time.perf_counter() > start + (n - 0.7) * p:
                continue  # not early enough to say anything
            seq.poll()
            assert seq.tick == n - 1 and seq.counters.conflict == 1
            return
    pytest.fail("in 3 attempts the spoof never left 0.7 period early: the machine held "
                "this process each time")


def test_its_own_heartbeat_handed_back_is_no_stranger():
    """A bus that hands back what a node sent (udp_multicast does): the sequencer's own
    heartbeat coming back is its echo, not a second sender."""
    ch = f"seqecho-{uuid.uuid4().hex[:8]}"
    with can.Bus(interface="virtual", channel=ch, receive_own_messages=True) as own:
        seq = _seq(own, [])
        seq.send(frames.encode_heartbeat(frames.SEQUENCER_NODE_ID, frames.NmtState.OPERATIONAL))
        assert seq.poll() == 0 and seq.counters.wrong_sender == 0


def test_only_the_clock_drives_boot_up_restarts_the_clock(pair):
    a, b = pair
    seq = _watched(a, [], [])
    for k in range(5):
        _tick(seq, b, k)
        time.sleep(DT)
    b.send(frames.encode_heartbeat(frames.drive_id(2), frames.NmtState.OPERATIONAL))
    seq.poll()
    assert seq.tick == 4


def test_a_clock_that_goes_on_after_the_plants_stopped_refutes_it(pair):
    a, b = pair
    seq = _watched(a, [], [])
    seq.watch.ends = frozenset({frames.drive_id(2)})
    for k in range(3):
        _tick(seq, b, k)
        time.sleep(DT)
    b.send(frames.encode_heartbeat(frames.drive_id(2), frames.NmtState.STOPPED))
    seq.poll()
    time.sleep(DT)
    _tick(seq, b, 3)
    assert seq.counters.refuted == 1 and seq.tick == 3


def test_frames_not_taken_send_nothing_and_count_nothing_sent(pair):
    a, b = pair
    seq = _seq(a, _trig(3, 98, 99), lockstep=False)
    for k in range(3):
        _tick(seq, b, k)
        time.sleep(DT)
    bad = bytearray(_clock(3).data)
    bad[7] |= 0x80
    b.send(can.Message(arbitration_id=_clock(3).arbitration_id, data=bytes(bad),
                       is_extended_id=False))
    b.send(_clock(2))  # the tick again: repeated
    b.send(_clock(1))  # an older one: stale
    assert seq.poll() == 0
    assert seq.counters.out_of_range == 1 and seq.counters.repeated == 1
    assert seq.counters.stale == 1 and seq.tick == 2


@pytest.mark.parametrize("rate, spacing", [(1000, 60), (3000, 150)])
def test_at_the_shipped_status_rate_a_reset_goes_with_the_first_status_50_ms_on(rate,
                                                                                spacing):
    """A reset goes out with a status frame (one every assemble.STATUS_EVERY control
    periods): at 1 kHz (30 ms apart) the first at least 50 ms after the last reset is 60 ms
    on; at 3 kHz (10 ms apart), 50 ms (helper-44 measured 60 ms at 1 kHz where the README
    said every 50 ms)."""
    ch = f"virtual:seqrate-{uuid.uuid4().hex[:8]}"
    with open_bus(ch) as a, open_bus(ch) as b:
        now = [0]
        seq = SequencerNode(a, lambda: iter(()), 1 / rate, 2, nodes=(2,), clock=lambda: now[0])
        sent = []
        for k in range(0, 10 * spacing, assemble.STATUS_EVERY):
            now[0] = k
            seq.poll()
            seq.handle(_status(CS.FAULT, 1, flags=4))
            sent += [k for i, _ in _out(b) if i == CONTROL_ID]
    assert [y - x for x, y in zip(sent, sent[1:], strict=False)] == [spacing] * 9
