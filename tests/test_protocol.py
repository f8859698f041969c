"""The DBC and the typed frame API over it: layout, round trips, range errors, rejections."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lvvactl.errors import LvvaError
from lvvactl.protocol import frames
from lvvactl.protocol.frames import (
    ControllerState,
    Decoded,
    DriveStatus,
    FrameKind,
    FrameValueError,
    NmtState,
    Rejected,
    TriggerAction,
    decode,
)
from lvvactl.protocol.sequence import SeqResult, SequenceTracker, SeqVerdict

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "src" / "lvvactl" / "protocol" / "lvva.dbc"


def test_dbc_has_every_frame_at_its_canopen_id() -> None:
    db = cantools.database.load_file(DBC, strict=True)
    names = {m.frame_id: m.name for m in db.messages}
    expected = {0x080: "SYNC"}
    for n in (1, 2, 3, 4):
        c = 0x10 + n  # the controller's own node-id: every PDO at CiA 301's default COB-ID
        expected |= {0x500 + c: f"DRIVE_FEEDBACK_{n}", 0x380 + c: f"CURRENT_COMMAND_{n}",
                     0x180 + c: f"STATUSWORD_{n}", 0x200 + c: f"CONTROLWORD_{n}",
                     0x280 + c: f"CONTROLLER_STATUS_{n}", 0x300 + c: f"LEG_TRIGGER_{n}",
                     0x400 + c: f"STAMPED_CONTROL_{n}", 0x080 + c: f"EMCY_{n}",
                     0x580 + c: f"SDO_TX_{n}", 0x600 + c: f"SDO_RX_{n}",
                     0x780 + n: f"HEARTBEAT_DRIVE_{n}", 0x710 + n: f"HEARTBEAT_CTRL_{n}"}
    expected[0x720] = "HEARTBEAT_SEQUENCER"
    assert names == expected


def test_only_canopen_nodes_send_where_a_scanner_looks() -> None:
    """CiA 301's services a master's scan reads a node-id off (canopen's NodeScanner:
    heartbeat 0x700, SDO answer 0x580, TPDO1-4 0x180/0x280/0x380/0x480, EMCY 0x080, the low 7
    bits the node-id): only the controllers and the sequencer, which are CANopen nodes, send
    there. Before, the plant's drive 2 sent on 0x182 and 0x702, a scanner listed node 2 first,
    and a master's identity read of it (it has no SDO server) timed out (issue 21, item 5)."""
    scanned = (0x700, 0x580, 0x180, 0x280, 0x380, 0x480, 0x080)
    nodes = {m.frame_id & 0x7F for m in frames.database().messages
             if m.frame_id & 0x780 in scanned and m.frame_id & 0x7F}
    assert nodes == {0x11, 0x12, 0x13, 0x14, 0x20}
    # the plant's drives send only outside the CiA 301 heartbeat range 0x701-0x77F
    drive_tx = {m.frame_id for m in frames.database().messages
                if any(s.startswith("DRIVE_") for s in m.senders)}
    assert drive_tx and not {i for i in drive_tx if 0x701 <= i <= 0x77F}
    assert not {i for i in drive_tx if i & 0x780 in scanned}


def test_dbc_frames_are_classic_little_endian_and_bounded() -> None:
    for m in frames.database().messages:
        assert m.length <= 8 and not m.is_extended_frame and not m.is_fd
        for s in m.signals:
            assert s.byte_order == "little_endian", (m.name, s.name)
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)
            # the declared range must be representable in the raw field
            raw_lo = -(1 << (s.length - 1)) if s.is_signed else 0
            raw_hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            assert raw_lo * s.scale - 1e-12 <= s.minimum <= s.maximum <= raw_hi * s.scale + 1e-12


def test_dbc_matches_its_generator() -> None:
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_dbc.py"), "--check"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_constants_come_from_the_dbc() -> None:
    cmd = frames.signal(FrameKind.COMMAND, "current_command")
    fb = frames.signal(FrameKind.FEEDBACK, "current_measured")
    assert frames.CURRENT_LSB_A == cmd.scale == fb.scale == 0.001
    assert (cmd.minimum, cmd.maximum) == (frames.CURRENT_MIN_A, frames.CURRENT_MAX_A)
    assert frames.LIFT_LSB_M == 1e-6 and frames.TIME_LSB_S == 1e-5
    assert frames.FOLLOWING_ERROR_LSB_M == 1e-6
    with pytest.raises(AttributeError):
        frames.NO_SUCH_CONSTANT  # noqa: B018


def test_drive_status_bits_are_the_dbc_bits() -> None:
    for flag in DriveStatus:
        sig = frames.signal(FrameKind.FEEDBACK, f"status_{flag.name.lower()}")
        assert flag.value == 1 << (sig.start - 56)


@given(node=st.sampled_from(frames.VALVE_NODES), seq=st.integers(0, 200_000),
       counts=st.integers(-(2**23), 2**23 - 1), current=st.floats(-20, 20),
       status=st.integers(0, 31))
def test_feedback_round_trip(node: int, seq: int, counts: int, current: float,
                             status: int) -> None:
    msg = frames.encode_feedback(node, seq, counts, current, status)
    assert msg.arbitration_id == 0x500 + 0x10 + node and msg.dlc == 8 and not msg.is_extended_id
    kind, got_node, sig = decode(msg)
    assert (kind, got_node) == (FrameKind.FEEDBACK, node)
    assert sig["seq"] == seq % 65536 and sig["encoder_counts"] == counts  # the tick, 16 bits
    assert sig["current_measured"] == frames.quantize(FrameKind.FEEDBACK, "current_measured",
                                                      current)
    assert abs(sig["current_measured"] - current) <= frames.CURRENT_LSB_A / 2 + 1e-12
    assert sig["drive_status"] == DriveStatus(status)


@given(current=st.floats(-20, 20))
def test_quantize_current_is_what_the_drive_receives(current: float) -> None:
    from lvvactl.protocol.frames import CURRENT_LSB_A  # a lazy module attribute imports too

    sig = decode(frames.encode_command(2, 0, current, enable=True)).signals
    assert sig["current_command"] == frames.quantize_current(current)  # bit for bit
    # the in-process loop's vectorised form gives the same floats (both round half to even)
    assert float(np.round(current / CURRENT_LSB_A) * CURRENT_LSB_A) == sig["current_command"]


def test_other_frames_round_trip() -> None:
    got = decode(frames.encode_command(4, 65836, -1.5, enable=True, fault_reset=True))
    assert got == Decoded(FrameKind.COMMAND, 4, {"seq": 300, "current_command": -1.5,
                                                 "enable": True, "fault_reset": True})
    got = decode(frames.encode_status(3, 9, ControllerState.OPENING, 0x8001, -20e-6))
    assert got.signals["state"] is ControllerState.OPENING
    assert got.signals["fault_flags"] == 0x8001
    assert got.signals["following_error"] == pytest.approx(-20e-6, abs=1e-12)
    got = decode(frames.encode_trigger(2, 1, TriggerAction.OPEN, 6.24e-3, 12.88e-3, 40e-3, 257))
    assert got.node == 2 and got.signals["action"] is TriggerAction.OPEN
    assert got.signals["cycle"] == 1 and got.signals["valve"] == 2
    assert got.signals["lift"] == pytest.approx(6.24e-3, abs=1e-12)
    assert got.signals["rise_time"] == pytest.approx(12.88e-3, abs=1e-12)
    assert got.signals["hold"] == pytest.approx(40e-3, abs=1e-12)
    got = decode(frames.encode_heartbeat(frames.controller_node_id(3), NmtState.PRE_OPERATIONAL))
    assert got == Decoded(FrameKind.HEARTBEAT, 0x13, {"nmt_state": NmtState.PRE_OPERATIONAL})
    assert decode(frames.encode_heartbeat(0x20, NmtState.BOOT_UP)).node == 0x20
    assert decode(frames.encode_sync(511)) == Decoded(FrameKind.SYNC, 0, {"sync_counter": 255})


def test_encoder_bytes_decode_with_plain_cantools() -> None:
    msg = frames.encode_feedback(1, 5, -7, 2.5, DriveStatus.ENABLED | DriveStatus.FAULT)
    plain = cantools.database.load_file(DBC).decode_message(msg.arbitration_id, msg.data)
    assert plain["encoder_counts"] == -7 and plain["current_measured"] == 2.5
    assert plain["status_enabled"] == 1 and plain["status_fault"] == 1
    assert plain["status_current_limited"] == 0


@pytest.mark.parametrize("make", [
    lambda: frames.encode_command(1, 0, 20.01, enable=True),
    lambda: frames.encode_command(1, 0, float("nan"), enable=True),
    lambda: frames.encode_feedback(1, 0, 2**31, 0.0),
    lambda: frames.encode_feedback(1, 0, 0, 0.0, status=32),
    lambda: frames.encode_feedback(5, 0, 0, 0.0),
    lambda: frames.encode_feedback(1, -1, 0, 0.0),
    lambda: frames.encode_trigger(1, 0, TriggerAction.OPEN, lift_m=-1e-6),
    lambda: frames.encode_trigger(1, 0, TriggerAction.OPEN, lift_m=0.017),
    lambda: frames.encode_trigger(1, 0, TriggerAction.OPEN, rise_time_s=0.33),
    lambda: frames.encode_trigger(1, 0, 2),
    lambda: frames.encode_status(1, 0, ControllerState.OPEN, following_error_m=0.04),
    lambda: frames.encode_heartbeat(0x30, NmtState.OPERATIONAL),
    lambda: frames.encode_heartbeat(1, 3),
], ids=["current", "nan", "counts", "status_bits", "node", "seq", "lift_neg", "lift_max",
        "rise", "action", "following_error", "heartbeat_id", "nmt_state"])
def test_encoding_out_of_range_raises(make) -> None:
    with pytest.raises(FrameValueError):
        make()
    assert issubclass(FrameValueError, LvvaError) and issubclass(FrameValueError, ValueError)


FB1, CMD1 = 0x511, 0x391  # valve 1's feedback (its controller's RPDO4) and command (TPDO3)


def _raw(fid: int, data: bytes, **kw) -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=kw.pop("ext", False), **kw)


@pytest.mark.parametrize(("msg", "reason"), [
    (_raw(FB1, bytes(7)), "wrong_length"),
    (_raw(CMD1, bytes(8)), "wrong_length"),
    (_raw(0x123, bytes(8)), "unknown_id"),
    (_raw(0x181, bytes(8)), "unknown_id"),  # drive 1's TPDO1: no one's now
    (_raw(0x515, bytes(8)), "unknown_id"),
    (_raw(FB1, bytes(8), ext=True), "extended_id"),
    (_raw(FB1, b"", is_remote_frame=True, dlc=8), "remote_frame"),
    (_raw(FB1, bytes(8), is_error_frame=True), "error_frame"),
    (_raw(FB1, bytes(8), is_fd=True), "fd_frame"),
    # current_measured raw 25000 = 25 A, beyond the DBC's 20 A
    (_raw(FB1, bytes(5) + (25000).to_bytes(2, "little", signed=True) + b"\0"), "out_of_range"),
    (_raw(0x291, bytes([0, 7, 0, 0, 0, 0])), "out_of_range"),  # state 7 is not defined
    (_raw(0x711, bytes([3])), "out_of_range"),  # NMT state 3 is not defined
    (_raw(0x311, bytes([0, 0, 2, 0, 0, 0, 0, 0])), "node_mismatch"),  # valve 2 on node 1's id
    (_raw(0x311, bytes(8)), "out_of_range"),  # valve 0
])
def test_decoding_bad_frames_gives_a_reason(msg: can.Message, reason: str) -> None:
    got = decode(msg)
    assert isinstance(got, Rejected), got
    assert got.reason == reason and got.reason in frames.REJECT_REASONS
    assert got.arbitration_id == msg.arbitration_id and got.detail


# --- sequence counters ------------------------------------------------------------------------

def _verdicts(tracker: SequenceTracker, seqs: list[int]) -> list[tuple[str, int]]:
    return [(r.verdict.value, r.missing) for r in map(tracker.classify, seqs)]


def test_sequence_wraps_around() -> None:
    t = SequenceTracker()
    assert _verdicts(t, [254, 255, 0, 1]) == [("ok", 0)] * 4
    assert _verdicts(t, [1, 0, 255]) == [("repeated", 0), ("stale", 0), ("stale", 0)]
    t = SequenceTracker(last=250)
    assert _verdicts(t, [2]) == [("lost", 7)]  # 251..255, 0, 1 missing across the wrap
    assert (t.ok, t.lost_events, t.missing, t.repeated, t.stale) == (0, 1, 7, 0, 0)


def test_sequence_window_splits_loss_from_staleness() -> None:
    assert SequenceTracker(last=0).classify(128) == SeqResult(SeqVerdict.LOST, 127)
    assert SequenceTracker(last=0).classify(129).verdict is SeqVerdict.STALE
    assert SequenceTracker(last=0, window=4).classify(5).verdict is SeqVerdict.STALE
    with pytest.raises(ValueError):
        SequenceTracker().classify(256)
    with pytest.raises(ValueError):
        SequenceTracker(window=256)


def test_sequence_resyncs_after_a_sender_restart() -> None:
    t = SequenceTracker(last=50)
    got = _verdicts(t, [0, 1, 2, 3, 4])  # the sender rebooted: 0.. is 'behind' 50
    assert got == [("stale", 0)] * 3 + [("ok", 0), ("ok", 0)]
    assert t.resyncs == 1 and t.stale == 3 and t.last == 4
    t.reset()
    assert t.classify(99).verdict is SeqVerdict.OK


def test_scattered_stale_frames_never_resync() -> None:
    """A replayer mixing old frames in cannot take the tracker over: only a stream of stale
    frames that follow each other is a restarted sender."""
    t = SequenceTracker(last=50)
    assert _verdicts(t, [7, 30, 12, 3, 40, 9]) == [("stale", 0)] * 6
    assert t.resyncs == 0 and t.last == 50
    t = SequenceTracker(last=50)
    for k in range(10):  # the old stream goes on, the real one too: never resynced
        assert t.classify(k).verdict is SeqVerdict.STALE
        assert t.classify(51 + k).verdict is SeqVerdict.OK
    assert t.resyncs == 0


def test_repeats_do_not_trigger_a_resync() -> None:
    t = SequenceTracker(last=10)
    assert [t.classify(10).verdict for _ in range(6)] == [SeqVerdict.REPEATED] * 6
    assert t.resyncs == 0 and t.classify(11).verdict is SeqVerdict.OK


@given(start=st.integers(0, 255),
       fate=st.lists(st.sampled_from(["deliver", "drop", "twice"]), min_size=1, max_size=600))
def test_sequence_counts_losses_and_repeats_exactly(start: int, fate: list[str]) -> None:
    # keep gaps interpretable: never more than window - 1 drops in a row, first frame arrives
    fate[0] = "deliver"
    run = 0
    for i, f in enumerate(fate):
        run = run + 1 if f == "drop" else 0
        if run >= 128:
            fate[i], run = "deliver", 0
    last_delivered = max(i for i, f in enumerate(fate) if f != "drop")
    t = SequenceTracker()
    fresh = 0
    for k, f in enumerate(fate):
        seq = (start + k) % 256
        for _ in range({"deliver": 1, "drop": 0, "twice": 2}[f]):
            fresh += t.classify(seq).fresh
    delivered = sum(f != "drop" for f in fate)
    assert fresh == t.ok + t.lost_events == delivered
    assert t.missing == sum(f == "drop" for f in fate[:last_delivered])
    assert t.repeated == fate.count("twice") and t.stale == 0
    assert t.received == delivered + fate.count("twice")


@given(n=st.integers(3, 700), swap=st.integers(1, 690), start=st.integers(0, 255))
def test_a_late_frame_is_stale_and_counted_once_as_lost(n: int, swap: int, start: int) -> None:
    swap = min(swap, n - 2)
    order = list(range(n))
    order[swap], order[swap + 1] = order[swap + 1], order[swap]
    t = SequenceTracker()
    got = [t.classify((start + k) % 256).verdict for k in order]
    assert got[swap] is SeqVerdict.LOST and got[swap + 1] is SeqVerdict.STALE
    assert (t.missing, t.stale, t.ok) == (1, 1, n - 2)


def test_screening_counts_each_frame_once_under_its_own_reason():
    """Every received frame is counted once, and a refused one under the reason that refused
    it: error, remote, extended-id and FD frames, unknown ids; a known classic frame passes."""
    from lvvactl.protocol.counters import FrameCounters
    from lvvactl.protocol.frames import known_ids

    known = known_ids()
    fid = min(known)
    cases = [
        (can.Message(is_error_frame=True), "error_frame"),
        (can.Message(arbitration_id=fid, is_remote_frame=True, is_extended_id=False),
         "remote_frame"),
        (can.Message(arbitration_id=fid, is_extended_id=True), "extended_id"),
        (can.Message(arbitration_id=fid, is_fd=True, is_extended_id=False, data=bytes(12)),
         "fd_frame"),
        (can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\0"), "unknown_id"),
    ]
    assert 0x7FF not in known
    c = FrameCounters()
    for k, (msg, reason) in enumerate(cases, start=1):
        assert c.screen(msg, known) is False
        assert c.received == k and getattr(c, reason) == 1 and c.rejected == k, reason
    ok = can.Message(arbitration_id=fid, is_extended_id=False, data=b"\0")
    assert c.screen(ok, known) is True
    assert c.received == len(cases) + 1 and c.rejected == len(cases)
    c.reject("node_mismatch")  # the decoder's word for a field out of range
    assert c.out_of_range == 1
    with pytest.raises(ValueError):
        c.reject("no_such_reason")
