"""Authenticity within reach of CAN: a lockstep run with a stranger on the bus either equals
the clean run, sample for sample, or ends with a clear error naming the id; never a silent
divergence. Heartbeats and clock frames count only from the expected ids, with the right
length and content.

The stranger replays, forges or mangles frames at chosen ticks through its own `can.Bus`
(python-can's virtual bus, one process, the run's own scheduler)."""

from __future__ import annotations

import dataclasses

import can
import numpy as np
import pytest

from lvvactl.errors import FaultError
from lvvactl.hil.lockstep import run_over_bus
from lvvactl.protocol import frames, nmt
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.fastcodec import layout
from lvvactl.protocol.receive import OwnFrames

FK = frames.FrameKind


@pytest.fixture(scope="module")
def short(leg):
    return dataclasses.replace(leg, duration_s=0.12)  # exhaust opens at 10 ms, intake at 30


@pytest.fixture(scope="module")
def clean(short):
    return run_over_bus(short).traces


def _equal(a, b) -> bool:
    return all(np.array_equal(a[k].data, b[k].data) for k in a)


def _at(tick: int, *msgs: can.Message):
    return lambda k: msgs if k == tick else ()


def _raw(fid: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


HARMLESS = {
    "a feedback-like frame on an id no one uses": _at(40, _raw(0x185, bytes(8))),
    "heartbeat STOPPED from a node that is no peer": _at(40, nmt.heartbeat(
        0x05, frames.NmtState.STOPPED)),
    "a remote frame on the command id": _at(40, can.Message(arbitration_id=0x392,
                                                            is_remote_frame=True, dlc=5,
                                                            is_extended_id=False)),
    "an extended-id frame": _at(40, can.Message(arbitration_id=0x512, data=bytes(8),
                                                is_extended_id=True)),
    "an error frame": _at(40, can.Message(is_error_frame=True)),
    "a trigger for a valve this run does not have": _at(40, frames.encode_trigger(
        4, 100, frames.TriggerAction.OPEN, 0.005, 0.01, 0.01)),
}
# Any frame on an id that only one node of the run sends is a second sender: in lockstep the
# run cannot be trusted after it, however harmless the frame itself (a stale command would
# be dropped by the drive; the run still ends, naming the id).
FORGED = {
    # a recording of the run played back 256 ticks later: an 8-bit counter took these
    "commands replayed from 256 ticks back": (lambda k: (
        [layout(FK.COMMAND, 2).pack((k - 256) % 65536, 8.4, 1, 0)] if k >= 256 else []),
        "0x392"),
    "heartbeat with 2 bytes from the plant's id": (_at(40, _raw(0x782, b"\x04\x00")), "0x782"),
    "a second command for this tick": (lambda k: [layout(FK.COMMAND, 2).pack(k, 9.0, 1, 0)]
                                       if k == 50 else [], "0x392"),
    "feedback from someone else": (_at(50, layout(FK.FEEDBACK, 2).pack(51, 4000, 0.0, 1, 0, 0,
                                                                       0, 0)), "0x512"),
    "a wrong-length frame on the clock's id": (_at(50, _raw(0x512, b"\x33\x00\x01")), "0x512"),
    "a trigger the sequencer did not send": (_at(50, frames.encode_trigger(
        2, 200, frames.TriggerAction.OPEN, 0.005, 0.01, 0.01)), "0x312"),
    "the plant's STOPPED heartbeat, forged": (_at(50, nmt.heartbeat(
        0x82, frames.NmtState.STOPPED)), "0x782"),
}


@pytest.mark.parametrize("name", sorted(HARMLESS))
def test_frames_that_cannot_change_the_run_leave_it_equal(short, clean, name):
    res = run_over_bus(short, inject=HARMLESS[name])
    assert _equal(clean, res.traces), name
    rejected = sum(c["rejected"] + c["ignored"] for c in res.counters.values())
    assert rejected > 0  # seen, and counted


@pytest.mark.parametrize("name", sorted(FORGED))
def test_a_forged_frame_ends_the_run_with_an_error_naming_the_id(short, name):
    inject, fid = FORGED[name]
    with pytest.raises(FaultError) as err:
        run_over_bus(short, inject=inject)
    assert fid in str(err.value) and "\n" not in str(err.value)


def test_a_heartbeat_counts_only_from_a_peer_with_the_right_length_and_state():
    watch = nmt.PeerWatch({0x82: "plant (drive 2)"})
    c = FrameCounters()
    with can.Bus(interface="virtual", channel="auth-hb") as bus:
        own = OwnFrames(bus, [0x712])
    cases = [(nmt.heartbeat(0x82, frames.NmtState.STOPPED), "peer"),
             (nmt.heartbeat(0x05, frames.NmtState.STOPPED), "other"),  # not a peer
             (_raw(0x782, b"\x04\x00"), "rejected"),  # 2 bytes
             (_raw(0x782, b"\x03"), "rejected"),  # 3 is no NMT state
             (can.Message(arbitration_id=0x782, is_remote_frame=True, dlc=1,
                          is_extended_id=False), "rejected"),
             (nmt.heartbeat(0x12, frames.NmtState.OPERATIONAL), "foreign")]  # our own id
    for msg, verdict in cases:
        c.received += 1
        assert nmt.take(msg, c, own, watch) == verdict
    assert watch.stopped_by == 0x82
    assert c.received == c.accepted + c.ignored + c.rejected
    assert (c.wrong_length, c.out_of_range, c.remote_frame, c.wrong_sender) == (1, 1, 1, 1)


def test_a_peer_that_boots_again_is_noted_and_a_silent_one_named():
    watch = nmt.PeerWatch({0x82: "plant (drive 2)", 0x20: "sequencer"}, timeout_s=1.0)
    watch.on_heartbeat(0x82, frames.NmtState.BOOT_UP, now=0.0)
    watch.on_heartbeat(0x20, frames.NmtState.OPERATIONAL, now=0.0)
    watch.on_heartbeat(0x82, frames.NmtState.OPERATIONAL, now=0.9)
    assert watch.silent(0.95) is None
    node, quiet = watch.silent(1.2)
    assert node == 0x20 and quiet == pytest.approx(1.2)
    watch.on_heartbeat(0x82, frames.NmtState.BOOT_UP, now=1.3)
    assert watch.restarts == 1 and watch.booted == [0x82, 0x82]
    watch.on_heartbeat(0x20, frames.NmtState.STOPPED, now=1.3)
    assert watch.silent(5.0)[0] == 0x82  # a stopped peer is not silent: it said goodbye
