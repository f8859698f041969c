"""The controller's CANopen device as a conformance tester checks it, by CiA 301 service: raw
frames from a second connection to a real virtual bus (no canopen client in between, so what
is on the wire is what is judged), against the device the node serves from its own loop.
Each case is one an outside conformance tester's master found failing (issue 21), with what
it measured before in the test's docstring."""

from __future__ import annotations

import dataclasses
import functools
import struct
import time

import can
import numpy as np
import pytest
from canopen_rig import second_bus, served_controller

from lvvactl.controller import device, faults
from lvvactl.hil.bus import socketcan_problem
from lvvactl.protocol import frames, objects

NID = 0x12  # the exhaust valve's controller (exhaust-1khz: valve 2)
NO_SUB, BAD_COMMAND, INCOMPATIBLE, TIMED_OUT = 0x06090011, 0x05040001, 0x06040043, 0x05040000


# the suite on python-can's virtual bus here and on a real SocketCAN vcan0 in the QEMU VM
# (.ci/run's VM stage: `-m vcan`), where the frames go through the kernel's CAN_RAW sockets
BUSES = ["virtual", pytest.param("socketcan", marks=[
    pytest.mark.vcan, pytest.mark.skipif(
        socketcan_problem("vcan0") is not None,
        reason=f"{socketcan_problem('vcan0')} (tools/vcan-qemu.sh runs this in a VM)")])]


@pytest.fixture(params=BUSES)
def rig(request):
    interface = request.param
    channel = "vcan0" if interface == "socketcan" else f"conf-{request.node.name}"
    with served_controller(channel, interface=interface) as (node, co):
        tester = second_bus(interface, channel)
        _drain(tester)  # a frame of the test before, still in a kernel socket's queue
        yield node, co, tester
        tester.shutdown()


def _drain(bus: can.BusABC) -> None:
    while bus.recv(0) is not None:
        pass


def _await(bus: can.BusABC, can_id: int, seconds: float = 1.0) -> bytes | None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = bus.recv(0.02)
        if m is not None and m.arbitration_id == can_id:
            return bytes(m.data)
    return None


def _sdo(bus: can.BusABC, data: list[int]) -> bytes | None:
    """One SDO request to the device, its answer (None if there is none within 1 s)."""
    _drain(bus)
    bus.send(can.Message(arbitration_id=0x600 + NID, data=bytes(data), is_extended_id=False))
    return _await(bus, 0x580 + NID)


def _upload(bus: can.BusABC, index: int, sub: int) -> bytes | None:
    return _sdo(bus, [0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0])


def _value(answer: bytes | None) -> int:
    assert answer is not None and answer[0] & 0xE0 == 0x40, answer
    return struct.unpack_from("<L", answer, 4)[0]


def _abort(answer: bytes | None) -> int | None:
    if answer is None or answer[0] != 0x80:
        return None
    return struct.unpack_from("<L", answer, 4)[0]


# --- SDO (CiA 301 7.2.4) ---

def test_a_sub_index_of_a_plain_variable_does_not_exist(rig):
    """Before: an upload of 0x1000 sub 5 answered with the device type, a download of 0x1017
    sub 3 was accepted."""
    _, _, bus = rig
    assert _abort(_upload(bus, 0x1000, 5)) == NO_SUB
    period = _value(_upload(bus, 0x1017, 0))
    assert _abort(_sdo(bus, [0x2B, 0x17, 0x10, 3, 50, 0, 0, 0])) == NO_SUB
    assert _value(_upload(bus, 0x1017, 0)) == period
    assert _value(_upload(bus, 0x1000, 0)) == objects.DEVICE_TYPE == 0x00060192
    # an array's sub-index past its last (canopen made one up from its first: 0x1016 sub 5
    # was answered and taken)
    assert _abort(_upload(bus, 0x1016, 5)) == NO_SUB
    assert _abort(_sdo(bus, [0x23, 0x16, 0x10, 5, 0, 0, 0, 0])) == NO_SUB


def test_an_expedited_download_without_its_size_takes_the_objects_own(rig):
    """CiA 301: e=1, s=0, the data's size is the object's. Before: refused, 0x06070010."""
    _, _, bus = rig
    answer = _sdo(bus, [0x22, 0x17, 0x10, 0, 80, 0, 0, 0])
    assert answer is not None and answer[0] == 0x60, answer
    assert _value(_upload(bus, 0x1017, 0)) == 80


def test_a_segment_after_the_transfer_ended_is_refused(rig):
    """Before: a segment request after the client aborted (or after another expedited
    transfer) went on with the old segmented upload."""
    _, _, bus = rig
    first = _upload(bus, 0x1008, 0)  # the device's name: a segmented upload
    assert first is not None and first[0] == 0x41, first
    bus.send(can.Message(arbitration_id=0x600 + NID, is_extended_id=False,
                         data=struct.pack("<BHBL", 0x80, 0x1008, 0, 0x08000000)))
    time.sleep(0.05)
    assert _abort(_sdo(bus, [0x60, 0, 0, 0, 0, 0, 0, 0])) == BAD_COMMAND
    # begun again, then another (expedited) transfer: the old one is over too
    assert _upload(bus, 0x1008, 0)[0] == 0x41
    assert _value(_upload(bus, 0x1000, 0)) == objects.DEVICE_TYPE
    assert _abort(_sdo(bus, [0x60, 0, 0, 0, 0, 0, 0, 0])) == BAD_COMMAND
    # and a segmented upload run through gives the whole name
    assert _upload(bus, 0x1008, 0)[0] == 0x41
    name, toggle = b"", 0
    while True:
        seg = _sdo(bus, [0x60 | toggle, 0, 0, 0, 0, 0, 0, 0])
        assert seg is not None and seg[0] & 0xE0 == 0x00, seg
        name += seg[1:8 - (seg[0] >> 1 & 7)]
        toggle ^= 0x10
        if seg[0] & 1:
            break
    assert name.decode() == "ACJ-055-18 (lvvactl)"


def test_a_block_upload_is_refused_unless_the_client_allows_the_switch(rig):
    """Before: answered with a plain upload whatever the client's protocol switch threshold
    (0: no switch allowed)."""
    _, _, bus = rig
    assert _abort(_sdo(bus, [0xA4, 0x00, 0x10, 0, 0x7F, 0, 0, 0])) == BAD_COMMAND
    switched = _sdo(bus, [0xA4, 0x00, 0x10, 0, 0x7F, 4, 0, 0])  # up to 4 bytes: plain upload
    assert _value(switched) == objects.DEVICE_TYPE
    assert _abort(_sdo(bus, [0xA3, 0, 0, 0, 0, 0, 0, 0])) == BAD_COMMAND  # no block transfer
    # the device's name (20 bytes) with a threshold of 100: a plain (segmented) upload (it
    # was refused: only fixed-size objects were sized; conformance tester)
    assert _sdo(bus, [0xA4, 0x08, 0x10, 0, 0x7F, 100, 0, 0])[0] == 0x41
    assert _abort(_sdo(bus, [0xA4, 0x08, 0x10, 0, 0x7F, 10, 0, 0])) == BAD_COMMAND  # 20 > 10


def test_what_a_third_conformance_tester_found(rig):
    """CiA 301 (helper-27): 0x1014 COB-ID EMCY is mandatory where EMCY is produced (it
    answered 0x06020000 while EMCY went out on 0x80 + node-id); a block upload with block size
    0 is aborted 0x05040002 'invalid block size' (it was answered with a plain upload); a
    BOOLEAN takes 0 or 1 (2 was taken, 0x06090030 now)."""
    _, _, bus = rig
    assert _value(_upload(bus, 0x1014, 0)) == 0x80 + NID
    assert _abort(_sdo(bus, [0x23, 0x14, 0x10, 0, 0x81, 0, 0, 0])) == 0x06010002  # read-only
    assert _abort(_sdo(bus, [0xA4, 0x00, 0x10, 0, 0x00, 4, 0, 0])) == 0x05040002
    assert _abort(_sdo(bus, [0xA4, 0x00, 0x10, 0, 0x80, 4, 0, 0])) == 0x05040002  # 128
    booleans = [(o.index, o.sub) for o in objects.flat().values() if o.dtype == objects.BOOLEAN
                and o.access == "rw"]
    assert booleans, "no writable BOOLEAN to try"
    index, sub = booleans[0]
    assert _abort(_sdo(bus, [0x2F, index & 0xFF, index >> 8, sub, 2, 0, 0, 0])) == 0x06090030


def test_the_sync_the_device_consumes_is_in_its_dictionary(rig):
    """CiA 301 (helper-40): 0x1005 COB-ID SYNC is mandatory where PDOs are synchronous (the
    device takes synchronous RPDOs and sends TPDOs on SYNC); it answered 0x06020000 'object
    does not exist'. It holds the id the device listens to (bit 30 clear: it produces no
    SYNC), read-only (test_synchronous_pdos_go_on_sync: a SYNC on it drives the TPDOs)."""
    node, co, bus = rig
    assert _value(_upload(bus, 0x1005, 0)) == 0x80 == device.SYNC_ID
    assert _abort(_sdo(bus, [0x23, 0x05, 0x10, 0, 0x81, 0, 0, 0])) == 0x06010002  # read-only
    assert _abort(_upload(bus, 0x1005, 1)) == NO_SUB


def test_a_boolean_takes_0_or_1_by_a_segmented_download_too(rig):
    """CiA 301 (7.1.4.2): a BOOLEAN is 0 or 1. The expedited download of 2 was refused
    (helper-27's finding); the same value in a segmented download was taken and read back
    2 (helper-31: 0x2400 sub 4 answered 4F 00 24 04 02). Every writable BOOLEAN of the
    EDS, both transfers."""
    _, _, bus = rig
    booleans = [(o.index, o.sub) for o in objects.flat().values() if o.dtype == objects.BOOLEAN
                and o.access == "rw"]
    assert len(booleans) >= 6, booleans
    for index, sub in booleans:
        m = [index & 0xFF, index >> 8, sub]
        assert _abort(_sdo(bus, [0x2F, *m, 2, 0, 0, 0])) == 0x06090030, (hex(index), sub)
        assert _sdo(bus, [0x21, *m, 1, 0, 0, 0])[0] == 0x60  # segmented, 1 byte
        assert _abort(_sdo(bus, [0x0D, 2, 0, 0, 0, 0, 0, 0])) == 0x06090030, (hex(index), sub)
        assert _value(_upload(bus, index, sub)) & 0xFF == 0, (hex(index), sub)  # unchanged
        assert _sdo(bus, [0x21, *m, 1, 0, 0, 0])[0] == 0x60
        assert _sdo(bus, [0x0D, 1, 0, 0, 0, 0, 0, 0])[0] == 0x20  # 1: taken
        assert _value(_upload(bus, index, sub)) & 0xFF == 1, (hex(index), sub)


def test_a_refused_heartbeat_time_changes_nothing(rig):
    """Before: 0x1017 = 600 (past its EDS HighLimit, 500) was refused with 0x06090031 and
    still read 100, but the heartbeat went out every 600 ms from then on (canopen's own NMT
    slave acted on the write before the firmware's check; conformance tester)."""
    _, _, bus = rig
    assert _abort(_sdo(bus, [0x2B, 0x17, 0x10, 0, 0x58, 0x02, 0, 0])) == 0x06090031
    assert _value(_upload(bus, 0x1017, 0)) == 100
    _drain(bus)
    stamps = []
    end = time.monotonic() + 0.75
    while time.monotonic() < end:
        m = bus.recv(0.05)
        if m is not None and m.arbitration_id == 0x700 + NID:
            stamps.append(time.monotonic())
    gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
    assert len(stamps) >= 5 and max(gaps) < 0.3, gaps


def test_a_transfer_left_open_times_out(rig):
    """Before: no server timeout; a segmented upload left open stayed open for ever."""
    _, _, bus = rig
    assert _upload(bus, 0x1008, 0)[0] == 0x41
    t0 = time.monotonic()
    answer = _await(bus, 0x580 + NID, device.SDO_TIMEOUT_S + 1.0)
    waited = time.monotonic() - t0
    assert _abort(answer) == TIMED_OUT
    assert struct.unpack_from("<HB", answer, 1) == (0x1008, 0)
    assert device.SDO_TIMEOUT_S - 0.1 <= waited <= device.SDO_TIMEOUT_S + 0.5
    assert _abort(_sdo(bus, [0x60, 0, 0, 0, 0, 0, 0, 0])) == BAD_COMMAND


# CiA 301 7.2.4.3.17, table 22: every abort code the standard defines
CIA301_ABORTS = frozenset({
    0x05030000, 0x05040000, 0x05040001, 0x05040002, 0x05040003, 0x05040004, 0x05040005,
    0x06010000, 0x06010001, 0x06010002, 0x06020000, 0x06040041, 0x06040042, 0x06040043,
    0x06040047, 0x06060000, 0x06070010, 0x06070012, 0x06070013, 0x06090011, 0x06090030,
    0x06090031, 0x06090032, 0x06090036, 0x060A0023, 0x08000000, 0x08000020, 0x08000021,
    0x08000022, 0x08000023, 0x08000024})
# the server command specifier (bits 5-7) CiA 301 answers each client command with: download
# segment -> 1, initiate download -> 3, initiate upload -> 2, upload segment -> 0, block upload
# -> 6 (or 2: the switch to a plain upload the client's threshold allows, 7.2.4.3.11)
ANSWER_SCS = {0: {1}, 1: {3}, 2: {2}, 3: {0}, 5: {6, 2}, 6: {5}}
FUZZ_SPECIFIERS = (0x00, 0x10, 0x01, 0x0B, 0x20, 0x21, 0x22, 0x23, 0x27, 0x2B, 0x2F, 0x40, 0x60,
                   0x70, 0x80, 0xA0, 0xA1, 0xA2, 0xA3, 0xA4, 0xC0, 0xC1, 0xC2, 0xC6, 0xE0)


def _handled(node, before: int, seconds: float = 2.0) -> None:  # noqa: ANN001
    """Wait until the node's loop has taken every frame sent so far (its answer, if any, is
    then on the bus: the node answers in the same call)."""
    c, end = node.counters, time.monotonic() + seconds
    while time.monotonic() < end:
        if c.received > before and c.received == c.accepted + c.ignored + c.rejected:
            return
        time.sleep(0.0002)
    raise AssertionError("the node did not take the request")


def test_a_seeded_sdo_fuzz_is_answered_request_by_request(rig):
    """The outside tester's 60 s SDO fuzz (helper-31's harness, t_attack_fuzz.py), bounded and
    seeded: random frames of 0-8 bytes and requests with each client command specifier to the
    objects of the EDS (and some it lacks), random sub-indices and data. CiA 301, judged
    request by request (each taken by the node before the next is sent): an 8-byte request
    other than an abort is answered once, by the server command specifier its client command
    calls for or by an abort with a code the standard defines, naming the object an initiate
    named, an initiate's answer naming its object, a segment's its toggle bit; an abort
    request is not answered; a frame of another length gets no data answer.
    The device keeps serving (its identity read after it) and canopen raised on no frame.
    Over the network it was: 4507 requests in 60 s, all answered as CiA 301 says."""
    import random

    node, co, bus = rig
    rng = random.Random(21)
    indices = sorted(objects.REMAPPABLE) + [o.index for o in objects.dictionary()] + [
        0x1234, 0x6042, 0x2FFF, 0x1005]
    counts: dict[str, int] = {}
    codes: dict[int, int] = {}
    bad = []
    transfers_timed_out = 0
    for k in range(2500):
        if rng.random() < 0.4:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
        else:
            index = rng.choice(indices)
            data = bytes([rng.choice(FUZZ_SPECIFIERS), index & 0xFF, index >> 8,
                          rng.choice((0, 0, 1, 2, 3, 5, 8, 9, 0xFF))]) + bytes(
                rng.randrange(256) for _ in range(4))
            data = data[:rng.choice((8, 8, 8, 8, 4, 7))]
        before = node.counters.received
        bus.send(can.Message(arbitration_id=0x600 + NID, data=data, is_extended_id=False))
        _handled(node, before)
        answers = []
        while (m := bus.recv(0)) is not None:
            if m.arbitration_id == 0x580 + NID:
                answers.append(bytes(m.data))
        # a transfer the fuzz left open for SDO_TIMEOUT_S is aborted by the server's timer
        timed_out = [a for a in answers if _abort(a) == TIMED_OUT]
        if timed_out and len(answers) > 1:
            answers = [a for a in answers if a not in timed_out[:1]]
            transfers_timed_out += 1
        ccs = data[0] >> 5 if data else None
        kind = "short" if len(data) != 8 else ("abort request" if ccs == 4 else "request")
        got = "none" if not answers else ("abort" if answers[0][0] == 0x80 else "answer")
        counts[f"{kind}: {got}"] = counts.get(f"{kind}: {got}", 0) + 1
        why = None
        if kind == "request":
            if len(answers) != 1:
                why = f"{len(answers)} answers"
            elif answers[0][0] == 0x80:
                code = _abort(answers[0])
                codes[code] = codes.get(code, 0) + 1
                initiate = ccs in (1, 2) or (ccs == 5 and not data[0] & 3) or (
                    ccs == 6 and not data[0] & 1)
                if code not in CIA301_ABORTS:
                    why = f"abort code {code:#010x} is none of CiA 301's"
                elif initiate and answers[0][1:4] != data[1:4]:
                    why = "the abort names another object"
            elif answers[0][0] >> 5 not in ANSWER_SCS.get(ccs, set()):
                why = f"server command {answers[0][0] >> 5} to client command {ccs}"
            elif ccs in (1, 2) and answers[0][1:4] != data[1:4]:
                why = "an initiate answered for another object"
            elif ccs in (0, 3) and answers[0][0] & 0x10 != data[0] & 0x10:
                why = "a segment answered with the other toggle bit"
        elif answers and (kind == "abort request" or answers[0][0] != 0x80):
            why = "answered"
        if why:
            bad.append((k, data.hex(), [a.hex() for a in answers], why))
    assert not bad, bad[:10]
    assert co.library_errors == 0  # canopen raised on nothing the gate passed it
    assert counts.get("request: answer", 0) > 100 and counts.get("request: abort", 0) > 500, \
        counts
    assert len(codes) >= 6, codes  # the fuzz reached many of the server's refusals
    assert _value(_upload(bus, 0x1000, 0)) == objects.DEVICE_TYPE  # still serving
    del transfers_timed_out


# --- heartbeat consumer (0x1016) ---

def test_a_peer_monitored_twice_or_one_not_consumed_is_refused(rig):
    """Before: a duplicate entry was taken, and an entry for any node accepted but never
    monitored."""
    _, co, bus = rig
    first = _value(_upload(bus, 0x1016, 1))
    assert _abort(_sdo(bus, [0x23, 0x16, 0x10, 2, *struct.pack("<L", first)])) == INCOMPATIBLE
    stranger = 0x7E << 16 | 500
    assert _abort(_sdo(bus, [0x23, 0x16, 0x10, 2, *struct.pack("<L", stranger)])) == INCOMPATIBLE
    assert _sdo(bus, [0x23, 0x16, 0x10, 2, 0, 0, 0, 0])[0] == 0x60  # switched off: taken
    assert _value(_upload(bus, 0x1016, 2)) == 0


def test_a_lost_peer_is_told_once_until_it_is_heard_again(rig):
    """Before: every fault reset latched heartbeat_lost again at once while the peer stayed
    silent (CiA 301: the consumer's event is once, re-armed by the peer's next heartbeat)."""
    node, co, _ = rig
    v = node.valves[2]
    v.tick = 0
    node._step(v, 0, True, 0)
    now = time.perf_counter()
    drive = frames.drive_id(2)  # the plant's drive 2 (no CANopen node: 0x782)
    node.watch.on_heartbeat(drive, objects_nmt().OPERATIONAL, now - 1.5)
    _until(lambda: v.flags & faults.HEARTBEAT_LOST)
    assert drive in co.devices[2].consumer_lost
    co.devices[2].reset_done()  # what a fault reset ends with
    v.state[1][:] = v.state[1] * 0  # the cascade's flags cleared by the reset itself
    time.sleep(0.1)
    assert not v.flags & faults.HEARTBEAT_LOST  # still silent, not told again
    node.watch.on_heartbeat(drive, objects_nmt().OPERATIONAL, time.perf_counter())  # heard
    _until(lambda: drive not in co.devices[2].consumer_lost)
    node.watch.on_heartbeat(drive, objects_nmt().OPERATIONAL, time.perf_counter() - 1.5)
    _until(lambda: v.flags & faults.HEARTBEAT_LOST)  # lost again: told again


# --- NMT (CiA 301 7.2.8) ---

def test_reset_communication_restores_the_communication_objects_only(rig):
    """Before: a changed heartbeat time (0x1017) survived a reset communication."""
    node, co, bus = rig
    period = _value(_upload(bus, 0x1017, 0))
    assert period != 50
    assert _sdo(bus, [0x2B, 0x17, 0x10, 0, 50, 0, 0, 0])[0] == 0x60
    follow = _value(_upload(bus, 0x2120, 0))
    assert _sdo(bus, [0x23, 0x20, 0x21, 0, *struct.pack("<L", follow - 1)])[0] == 0x60
    _drain(bus)
    bus.send(can.Message(arbitration_id=0, data=bytes([0x82, NID]), is_extended_id=False))
    assert _await(bus, 0x700 + NID) == b"\x00"  # its boot-up
    time.sleep(0.05)
    assert _value(_upload(bus, 0x1017, 0)) == period
    assert _value(_upload(bus, 0x2120, 0)) == follow - 1  # the application's value kept


def test_an_nmt_command_right_after_the_boot_up_is_taken(rig):
    """CiA 301 7.3.2.2: the boot-up message is the device's entry into PRE-OPERATIONAL, so
    an NMT command after it is taken. canopen's master resets a node, waits for its boot-up
    (`nmt.wait_for_bootup()`) and starts it: before (helper-31), 6 of 6 such starts after a
    reset communication or reset node were dropped (the device ignored NMT for the 5 ms it
    holds PRE-OPERATIONAL back behind its boot-up, issue #560) and it stayed
    PRE-OPERATIONAL; a stop right behind a reset was dropped the same way."""
    import canopen

    node, co, bus = rig
    dev = co.devices[2]
    net = canopen.Network(bus)
    net.connect()
    try:
        drive = canopen.RemoteNode(NID, _eds())
        net.add_node(drive)
        for reset in ("RESET COMMUNICATION", "RESET"):
            drive.nmt.state = reset
            drive.nmt.wait_for_bootup(2.0)
            drive.nmt.state = "OPERATIONAL"  # at once, as canopen's master does
            time.sleep(0.05)
            assert dev.local.nmt.state == "OPERATIONAL", (reset, dev.local.nmt.state)
            drive.nmt.wait_for_heartbeat(1.0)
            assert drive.nmt.state == "OPERATIONAL", reset  # the heartbeat says so too
        for cmd in (0x82, 0x02):  # reset communication and stop, back to back
            bus.send(can.Message(arbitration_id=0, data=bytes([cmd, NID]), is_extended_id=False))
        time.sleep(0.05)
        assert dev.local.nmt.state == "STOPPED", dev.local.nmt.state
    finally:
        net.disconnect()


# --- EMCY (CiA 301 7.2.7) ---

def test_an_emergency_is_sent_in_pre_operational_too(rig):
    """Before: no EMCY outside OPERATIONAL, so an SDO-only master never heard of a fault."""
    node, co, bus = rig
    bus.send(can.Message(arbitration_id=0, data=bytes([0x80, NID]), is_extended_id=False))
    time.sleep(0.05)
    _drain(bus)
    v = node.valves[2]
    node.latch(v, faults.FOLLOWING_ERROR)
    v.tick = 0
    node._step(v, 0, True, 0)  # the machine follows on the node's next tick
    emcy = _await(bus, 0x80 + NID)
    assert emcy is not None and struct.unpack_from("<H", emcy)[0] == 0x8611, emcy


def objects_nmt():  # noqa: ANN201
    from lvvactl.protocol.enums import NmtState
    return NmtState


def _until(cond, seconds: float = 5.0) -> None:  # noqa: ANN001
    end = time.monotonic() + seconds
    while not cond():
        assert time.monotonic() < end, "not within 5 s"
        time.sleep(0.01)


# --- drive state machine (CiA 402): the fault reset ---

def test_a_fault_reset_during_the_fault_reaction_is_not_taken_and_no_fault_comes_back(rig):
    """A master's fault reset 0-4 ms after a fault: the state machine had left
    FAULT_REACTION_ACTIVE as soon as the valve was in its seat band, took the reset, the loop
    (its close still running) refused it, and 20 ms later the fault came back with a second
    EMCY (3 of 3, conformance tester). The reaction now lasts until the close has landed: a
    reset before is not taken, one after is, and one EMCY is sent for one fault."""
    from lvvactl.controller import cascade
    from lvvactl.controller.cia402 import State

    node, co, bus = rig
    v, dev = node.valves[2], co.devices[2]
    s, si = v.state
    s[cascade.X_EST] = 3e-3  # open, 3 mm
    si[cascade.MODE] = cascade.OPEN
    emcys = []
    node.latch(v, faults.FOLLOWING_ERROR)  # its close from 3 mm, over the fault's close time
    close_ticks = round(v.consts.fault_close_time / v.consts.dt)

    def ticks(a: int, b: int) -> None:
        for k in range(a, b):
            v.tick = k
            node._step(v, 0, True, k)  # the valve already on its seat
            while (m := bus.recv(0)) is not None:
                if m.arbitration_id == 0x80 + NID and bytes(m.data)[:2] != b"\0\0":
                    emcys.append(bytes(m.data))

    ticks(0, 3)
    assert dev.machine.state is State.FAULT_REACTION_ACTIVE
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x80, 0, 0, 0])[0] == 0x60  # fault reset, 3 ms in
    ticks(3, close_ticks + 40)
    assert dev.machine.state is State.FAULT and v.mode == cascade.FAULT  # not taken
    assert len(emcys) == 1, emcys
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x00, 0, 0, 0])[0] == 0x60
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x80, 0, 0, 0])[0] == 0x60  # after the reaction
    ticks(close_ticks + 40, close_ticks + 100)
    assert dev.machine.state is State.SWITCH_ON_DISABLED and v.mode == cascade.SEATED
    assert len(emcys) == 1, emcys


def _sw(dev) -> int:  # noqa: ANN001
    return dev.statusword() & 0x6F


def test_a_mode_the_device_does_not_list_is_refused(rig):
    """0x6502 lists profile position (1) and the LEG trigger (-1): 0x6060 = 0 was taken and
    0x6061 read 0 (conformance tester, CiA 402 6.3.1)."""
    _, _, bus = rig
    assert _abort(_sdo(bus, [0x2F, 0x60, 0x60, 0, 0, 0, 0, 0])) == 0x06090030
    assert _value(_upload(bus, 0x6061, 0)) & 0xFF == 0xFF  # still -1


def test_a_controlword_pdo_outside_operational_is_not_taken(rig):
    """CiA 301: PDOs only in OPERATIONAL (an outside mutant honouring them in PRE-OPERATIONAL
    walked the drive to operation enabled by RPDO and survived)."""
    node, co, bus = rig
    dev = co.devices[2]
    bus.send(can.Message(arbitration_id=0, data=bytes([0x80, NID]), is_extended_id=False))
    time.sleep(0.05)
    ignored = co.pdos_ignored
    bus.send(can.Message(arbitration_id=0x200 + NID, data=bytes([0x06, 0]), is_extended_id=False))
    time.sleep(0.05)
    assert _sw(dev) == 0x40 and co.pdos_ignored == ignored + 1  # still switch-on disabled
    bus.send(can.Message(arbitration_id=0, data=bytes([0x01, NID]), is_extended_id=False))
    time.sleep(0.05)
    bus.send(can.Message(arbitration_id=0x200 + NID, data=bytes([0x06, 0]), is_extended_id=False))
    time.sleep(0.05)
    assert _sw(dev) == 0x21  # OPERATIONAL: ready to switch on


def test_shutdown_in_operation_enabled_leaves_it_and_closes_the_valve(rig):
    """CiA 402 transition 8 (shutdown from operation enabled): ready to switch on, and the
    firmware closes the valve (an outside mutant without the transition left it free)."""
    from lvvactl.controller import cascade

    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    for cw in (0x06, 0x07, 0x0F):
        assert _sdo(bus, [0x2B, 0x40, 0x60, 0, cw, 0, 0, 0])[0] == 0x60
    assert _sw(dev) == 0x27  # operation enabled
    v.pending.clear()
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x06, 0, 0, 0])[0] == 0x60
    assert _sw(dev) == 0x21
    assert any(p[1] == cascade.CLOSE_ACTION for p in v.pending), v.pending


def test_target_reached_waits_for_the_position_window_time(rig):
    """Copley's move done: inside the position window (0x6067) for the window time (0x6068)
    before statusword bit 10 (an outside mutant without the window time survived; the bug of
    bed0a07 would come back unnoticed)."""
    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    for cw in (0x06, 0x07, 0x0F):
        assert _sdo(bus, [0x2B, 0x40, 0x60, 0, cw, 0, 0, 0])[0] == 0x60
    assert _sdo(bus, [0x2F, 0x60, 0x60, 0, 1, 0, 0, 0])[0] == 0x60  # profile position
    assert _sdo(bus, [0x2B, 0x68, 0x60, 0, 50, 0, 0, 0])[0] == 0x60  # 50 ms
    assert _sdo(bus, [0x23, 0x7A, 0x60, 0, 0, 0, 0, 0])[0] == 0x60  # target: where it is
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x1F, 0, 0, 0])[0] == 0x60  # new set-point
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x0F, 0, 0, 0])[0] == 0x60
    reached = []
    for k in range(80):  # 80 ms at 1 kHz, the valve on its seat (counts 0)
        v.tick = k
        node._step(v, 0, True, k)
        reached.append(bool(dev.statusword() & 0x400))
    first = reached.index(True)
    assert 49 <= first <= 52, first  # after the window time, not at once
    assert all(reached[first:])


def test_the_pre_defined_error_field_keeps_the_faults_newest_first(rig):
    """CiA 301 0x1003 (expected by masters of servo drives, conformance tester): each fault's
    EMCY code in sub 1 with the older ones below, the count in sub 0; writing 0 clears it,
    any other value is refused (0x06090030)."""
    node, co, bus = rig
    assert _value(_upload(bus, 0x1003, 0)) & 0xFF == 0
    dev, v = co.devices[2], node.valves[2]
    for k, flag in enumerate((faults.FOLLOWING_ERROR, faults.HEARTBEAT_LOST)):
        dev.fault(flag)
        assert _value(_upload(bus, 0x1003, 0)) & 0xFF == k + 1
    assert _value(_upload(bus, 0x1003, 1)) & 0xFFFF == 0x8130  # newest: heartbeat lost
    assert _value(_upload(bus, 0x1003, 2)) & 0xFFFF == 0x8611  # then the following error
    assert _value(_upload(bus, 0x1003, 1)) >> 16 == faults.HEARTBEAT_LOST
    for _ in range(objects.ERROR_HISTORY + 3):
        dev.fault(faults.FOLLOWING_ERROR)
    assert _value(_upload(bus, 0x1003, 0)) & 0xFF == objects.ERROR_HISTORY
    assert _abort(_sdo(bus, [0x2F, 0x03, 0x10, 0, 3, 0, 0, 0])) == 0x06090030
    assert _sdo(bus, [0x2F, 0x03, 0x10, 0, 0, 0, 0, 0])[0] == 0x60
    assert _value(_upload(bus, 0x1003, 0)) & 0xFF == 0
    assert _value(_upload(bus, 0x1003, 1)) == 0
    assert _abort(_upload(bus, 0x1003, objects.ERROR_HISTORY + 1)) == NO_SUB  # none there
    del v


# --- drive state machine (CiA 402): quick stop option code (0x605A) ---

def _enable(bus: can.BusABC) -> None:
    for cw in (0x06, 0x07, 0x0F):
        assert _sdo(bus, [0x2B, 0x40, 0x60, 0, cw, 0, 0, 0])[0] == 0x60


def _run(node, v, ticks: range, counts: int = 0) -> None:  # noqa: ANN001
    for k in ticks:
        v.tick = k
        node._step(v, counts, True, k)


def test_the_quick_stop_option_code_takes_the_reactions_the_device_has(rig):
    """CiA 402 0x605A: 2 (slow down on the quick stop ramp, then switch on disabled) and 6 (the
    same ramp, then stay in quick stop active) are this device's, its ramp the valve's close to
    its seat; the others (0 and 1/3/4/5/7/8: coast, the slow-down ramp the firmware does not
    use, the current and voltage limits, each of which would drop a valve that has no spring)
    are refused with a CiA 301 value abort, 0x06090030 inside the range. Before: no 0x605A."""
    from lvvactl.controller import cascade

    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    assert _value(_upload(bus, 0x605A, 0)) & 0xFFFF == 6
    for code in (3, 4, 5):
        assert _abort(_sdo(bus, [0x2B, 0x5A, 0x60, 0, code, 0, 0, 0])) == 0x06090030
    for code in (0, 1, 7, 8, 0xFFFF):
        assert _abort(_sdo(bus, [0x2B, 0x5A, 0x60, 0, code & 0xFF, code >> 8, 0, 0])) in (
            0x06090030, 0x06090031, 0x06090032), code
    assert _value(_upload(bus, 0x605A, 0)) & 0xFFFF == 6  # unchanged
    # 6: quick stop active until the master enables operation again (transition 16)
    _enable(bus)
    v.pending.clear()
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x02, 0, 0, 0])[0] == 0x60
    assert any(p[1] == cascade.CLOSE_ACTION for p in v.pending)  # the ramp: closed, held
    _run(node, v, range(0, 100))
    assert _sw(dev) == 0x07  # quick stop active (bit 5 clear)
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x0F, 0, 0, 0])[0] == 0x60
    assert _sw(dev) == 0x27  # operation enabled again
    # 2: once the ramp has landed the valve, switch on disabled (transition 12), and enable
    # operation does not bring it back (no transition 16)
    assert _sdo(bus, [0x2B, 0x5A, 0x60, 0, 2, 0, 0, 0])[0] == 0x60
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x02, 0, 0, 0])[0] == 0x60
    assert _sw(dev) == 0x07
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x0F, 0, 0, 0])[0] == 0x60
    assert _sw(dev) == 0x07  # still stopping
    _run(node, v, range(100, 200))
    assert v.mode == cascade.SEATED
    assert _sw(dev) == 0x40  # switch on disabled


# --- profile position (CiA 402): software position limits (0x607D) ---

def _pp(bus: can.BusABC) -> None:
    _enable(bus)
    assert _sdo(bus, [0x2F, 0x60, 0x60, 0, 1, 0, 0, 0])[0] == 0x60  # profile position


def _new_setpoint(bus: can.BusABC, target: int) -> None:
    assert _sdo(bus, [0x23, 0x7A, 0x60, 0, *struct.pack("<l", target)])[0] == 0x60
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x1F, 0, 0, 0])[0] == 0x60
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x0F, 0, 0, 0])[0] == 0x60


def test_a_target_beyond_the_software_limits_is_clipped_to_them(rig):
    """CiA 402 0x607D: sub 1 the minimum, sub 2 the maximum position (counts); a target outside
    them is taken and the move goes to the limit. Before: no 0x607D, and a target past the
    valve's position limit was refused (0x06090031) though it lay inside the EDS's range."""
    from lvvactl.controller import cascade

    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    lo, hi = _value(_upload(bus, 0x607D, 1)), _value(_upload(bus, 0x607D, 2))
    assert lo == 0 and hi == round(v.consts.pos_limit / v.consts.enc_res)  # the stroke's
    # the device's own limit is the most a master can set; min above max is refused
    assert _abort(_sdo(bus, [0x23, 0x7D, 0x60, 2, *struct.pack("<l", hi + 1)])) == 0x06090031
    assert _abort(_sdo(bus, [0x23, 0x7D, 0x60, 1, *struct.pack("<l", hi + 1)])) is not None
    # a minimum above the seat (the valve's closed state) is refused: with 2000 taken, every
    # set-point from the seat was clipped to 2 mm, a jump, a following error (helper-39)
    assert _abort(_sdo(bus, [0x23, 0x7D, 0x60, 1, *struct.pack("<l", 2000)])) == 0x06090031
    assert _sdo(bus, [0x23, 0x7D, 0x60, 2, *struct.pack("<l", 5000)])[0] == 0x60
    _pp(bus)
    v.pending.clear()
    _new_setpoint(bus, 8000)  # past the software maximum: clipped to 5000
    opens = [p for p in v.pending if p[1] == cascade.OPEN_ACTION]
    assert opens and abs(opens[-1][2] - 5000 * v.consts.enc_res) < 1e-9, v.pending
    assert dev.target == 5000


# --- profile position (CiA 402): halt (controlword bit 8) ---

def test_halt_stops_the_move_holds_the_valve_and_resumes_when_cleared(rig):
    """CiA 402, profile position, controlword bit 8: the move stops and the valve is held where
    it stopped (closed loop: never dropped), statusword bit 10 (target reached) set once it is
    at rest there; bit 8 cleared, the move goes on to its target. Before: bit 8 was ignored."""
    from lvvactl.controller import cascade

    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    _pp(bus)
    _new_setpoint(bus, 4000)  # 4 mm
    s = v.state[0]
    k = 0
    while s[cascade.X_REF] < 1e-3:  # the reference rises (the test's valve follows it)
        v.tick = k
        node._step(v, round(s[cascade.X_REF] / v.consts.enc_res), True, k)
        k += 1
        assert k < 2000
    assert not dev.statusword() & 0x400
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x0F, 0x01, 0, 0])[0] == 0x60  # halt
    refs = []
    for j in range(k, k + 60):
        v.tick = j
        node._step(v, round(s[cascade.X_REF] / v.consts.enc_res), True, j)
        refs.append(s[cascade.X_REF])
    held = refs[-1]
    assert 1e-3 <= held < 1.6e-3, refs  # stopped near where the halt came, not at 4 mm
    assert max(refs) - held < 1e-5 and all(abs(r - held) < 1e-9 for r in refs[-20:])
    assert v.mode == cascade.OPEN  # held open by the loop, not dropped
    assert dev.statusword() & 0x400  # halted at rest: target reached
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x0F, 0x00, 0, 0])[0] == 0x60  # halt cleared
    for j in range(k + 60, k + 2000):
        v.tick = j
        node._step(v, round(s[cascade.X_REF] / v.consts.enc_res), True, j)
        if dev.statusword() & 0x400:
            break
    assert abs(s[cascade.X_REF] - 4e-3) < 1e-6  # resumed to the target


# --- the tracking error window (0x2120, Copley's): the following error's fault limit ---

def test_a_tracking_window_of_one_count_is_taken_and_the_next_move_faults(rig):
    """Copley's tracking error window (CopleyAmp.eds 0x2120, the EDS's 'fault limit'): a
    following error beyond it latches the tracking error fault. Its EDS LowLimit, 1 count,
    is taken with the valve seated; the next profile-position move, the valve not yet
    following, is a following-error fault within a few ticks (EMCY 0x8611, 0x2183 bit 9,
    0x1003 sub 1), the valve closed and held; with the window back (written in FAULT, the
    valve on its seat) the fault reset is taken and nothing latches again. Checked, nothing
    to fix (helper-31, item 2): the window written is the one the loop uses (a write stored
    but not applied leaves the 2 mm window, and 10 ticks latch nothing)."""
    from lvvactl.controller import cascade
    from lvvactl.controller.cia402 import State

    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    window = _value(_upload(bus, 0x2120, 0))
    assert window == 2000  # exhaust-1khz's 2 mm
    _pp(bus)
    assert _sdo(bus, [0x23, 0x20, 0x21, 0, 1, 0, 0, 0])[0] == 0x60  # its LowLimit: taken
    assert _value(_upload(bus, 0x2120, 0)) == 1
    _new_setpoint(bus, 3000)
    _drain(bus)
    for k in range(10):  # the valve still on its seat (0 counts) while the reference rises
        _run(node, v, range(k, k + 1))
        if v.flags & faults.FOLLOWING_ERROR:
            break
    assert v.flags & faults.FOLLOWING_ERROR, "no fault in 10 ticks with a 1-count window"
    assert k <= 6, k
    emcy = _await(bus, 0x80 + NID)
    assert emcy is not None and emcy[:2] == b"\x11\x86", emcy  # 0x8611 following error
    assert _value(_upload(bus, 0x2183, 0)) & 1 << 9  # Copley's tracking error bit
    assert _value(_upload(bus, 0x1003, 1)) & 0xFFFF == 0x8611
    _run(node, v, range(k + 1, k + 1 + round(v.consts.fault_close_time / v.consts.dt) + 40))
    assert dev.machine.state is State.FAULT and v.mode == cascade.FAULT  # closed, held
    # the way back: the window again (the valve on its seat), then the fault reset
    assert _sdo(bus, [0x23, 0x20, 0x21, 0, *struct.pack("<l", window)])[0] == 0x60
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x00, 0, 0, 0])[0] == 0x60
    assert _sdo(bus, [0x2B, 0x40, 0x60, 0, 0x80, 0, 0, 0])[0] == 0x60
    end = k + 200 + round(v.consts.fault_close_time / v.consts.dt)
    _run(node, v, range(end - 150, end))
    assert dev.machine.state is State.SWITCH_ON_DISABLED and v.mode == cascade.SEATED
    assert not v.flags & faults.FOLLOWING_ERROR


# --- the LEG trigger (mode -1, the maker's) and moves: never faster than the loop is proven ---

def test_an_opening_faster_than_the_loop_is_proven_at_is_refused(rig):
    """The valve's model (the plant the firmware is judged on) with the firmware's loop: a LEG
    trigger opening 9.2 mm (the position limit) in 7 ms runs the valve into its open stop
    (9.5 mm), 5 mm in 10 ms lands it at more than 0.05 m/s; the shipped LEG's 6.24 mm in 16 ms
    opens to its lift and lands softly. Before (helper-31): the firmware took every trigger
    whose lift was inside the position limit, whatever its rise (the harness's A4 used 10 us,
    which faults at once; 3-10 ms is what reaches the stop). Now an opening faster than the
    shortest rise its gains are proven at is refused (counted, the valve stays seated), a close
    that fast is slowed to it, and a profile-position move is never planned shorter."""
    from lvvactl.controller import cascade
    from lvvactl.hil import assemble
    from lvvactl.hil.run import run_setup
    from lvvactl.hil.scenario import Event, load_scenario
    from lvvactl.hil.trace import CHANNELS

    node, co, bus = rig
    v = node.valves[2]
    setup = assemble.setups_for(load_scenario("exhaust-1khz"))[0]
    stop = setup.plant.mechanics.stop_position_m
    x_at, seat_v_at = list(CHANNELS).index("x"), list(CHANNELS).index("seat_v")

    unguarded = dataclasses.replace(setup, ctrl_consts=setup.ctrl_consts._replace(rise_min=0.0))

    def on_model(lift: float, rise: float, s=unguarded) -> tuple[float, float]:  # noqa: ANN001
        tr = run_setup(s, [Event(time_s=0.01, valve=s.valve.name, lift_m=lift,
                                 rise_time_s=rise, hold_s=0.04)], 0.2)
        a = tr.data if hasattr(tr, "data") else tr.array
        return a[:, x_at].max(), -a[:, seat_v_at].min()

    # the open stop, without the refusal (7 ms: at 8 ms the following error's close now
    # stops it at 9.11 mm, since its latching tick no longer pushes towards the reference)
    assert on_model(9.2e-3, 7e-3)[0] > stop
    assert on_model(5e-3, 10e-3)[1] > 0.05  # a hard landing
    top, landing = on_model(6.24e-3, 16e-3)  # the shipped LEG's opening
    assert top < 6.24e-3 + 0.5e-3 and landing <= 0.05
    # in process the firmware's own constants refuse both as the bus's node does below
    assert on_model(9.2e-3, 8e-3, setup)[0] <= 0.0 and on_model(5e-3, 10e-3, setup)[0] <= 0.0
    rise_min = v.consts.rise_min
    assert 8e-3 < rise_min <= 16e-3  # what the firmware takes: between the two
    _enable(bus)  # operation enabled, mode -1 (the LEG trigger)

    def sent(action, lift: float, rise: float, hold: float) -> None:  # noqa: ANN001
        """The trigger for the next tick, taken by the serving thread, then that tick run."""
        v.pending.clear()
        bus.send(frames.encode_trigger(2, (v.tick + 1) % 256, action, lift, rise, hold))
        _until(lambda: v.pending, 1.0)
        _run(node, v, range(v.tick + 1, v.tick + 3))

    refused = v.refused_triggers
    for lift, rise in ((9.2e-3, 8e-3), (5e-3, 10e-3)):
        sent(frames.TriggerAction.OPEN, lift, rise, 0.04)
        assert v.mode == cascade.SEATED, (lift, rise)
    assert v.refused_triggers == refused + 2
    assert v.flags & faults.TRIGGER_REJECTED
    sent(frames.TriggerAction.OPEN, 6.24e-3, 16e-3, 0.024)
    assert v.mode == cascade.OPENING and v.refused_triggers == refused + 2
    s = v.state[0]
    assert s[cascade.TJ_X1] == pytest.approx(6.24e-3) and s[cascade.TJ_T] == pytest.approx(16e-3)
    sent(frames.TriggerAction.CLOSE, 0.0, 1e-3, 0.0)
    assert v.mode == cascade.CLOSING and v.refused_triggers == refused + 2  # not refused:
    assert s[cascade.TJ_T] == pytest.approx(rise_min)  # slowed to the shortest rise
    _run(node, v, range(v.tick + 1, v.tick + round(0.1 / v.consts.dt)))  # seated again
    # profile position at 0x6081's maximum: a 3 mm move (8.7 ms at the proven mean speed)
    assert _sdo(bus, [0x2F, 0x60, 0x60, 0, 1, 0, 0, 0])[0] == 0x60
    assert _sdo(bus, [0x23, 0x81, 0x60, 0, *struct.pack("<L", 100_000_000)])[0] == 0x60
    v.pending.clear()
    _new_setpoint(bus, 3000)
    opens = [p for p in v.pending if p[1] == cascade.OPEN_ACTION]
    assert opens and opens[-1][3] >= rise_min - 1e-9, v.pending


def test_new_gains_by_sdo_are_held_to_the_rise_the_judge_proves_them_at():
    """A master's new gains are judged at the standard 16 ms opening only: the firmware's
    shortest rise becomes that (an opening between the two, taken before the write, is refused
    after it). leg-10hz's exhaust (11 ms; exhaust-1khz's is 16 ms already)."""
    from lvvactl.controller import cascade
    from lvvactl.hil import gains_judge

    with served_controller("conf-new-gains-rise", "leg-10hz") as (node, co):
        bus = can.Bus(interface="virtual", channel="conf-new-gains-rise")
        try:
            _new_gains_raise_the_rise(node, bus, cascade, gains_judge)
        finally:
            bus.shutdown()


def _new_gains_raise_the_rise(node, bus, cascade, gains_judge) -> None:  # noqa: ANN001
    v = node.valves[2]
    before = v.consts.rise_min
    assert before < gains_judge.JUDGE_RISE_S
    raw = _value(_upload(bus, 0x2382, 1))  # the position loop gain (Copley's 0x2382 sub 1)
    answer = _sdo(bus, [0x23, 0x82, 0x23, 1, *struct.pack("<L", round(raw * 0.98))])
    assert answer[0] == 0x60, answer
    assert v.consts.pos_gain == pytest.approx(raw * 0.98e-6, rel=1e-6)
    assert v.consts.rise_min == gains_judge.JUDGE_RISE_S
    _enable(bus)
    refused = v.refused_triggers
    v.pending.clear()
    bus.send(frames.encode_trigger(2, (v.tick + 1) % 256, frames.TriggerAction.OPEN, 5e-3,
                                    0.5 * (before + gains_judge.JUDGE_RISE_S), 0.02))
    _until(lambda: v.pending, 1.0)
    _run(node, v, range(v.tick + 1, v.tick + 3))
    assert v.mode == cascade.SEATED and v.refused_triggers == refused + 1


# --- profile position (CiA 402): following error window and time out (0x6065, 0x6066) ---

def test_the_following_error_bit_waits_for_the_time_out(rig):
    """CiA 402: statusword bit 13 (following error) once the following error has stood outside
    the window 0x6065 for longer than the time out 0x6066 (ms), not at once. Before: no 0x6066,
    bit 13 on the first tick outside."""
    from lvvactl.controller import cascade

    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    assert _sdo(bus, [0x2B, 0x66, 0x60, 0, 30, 0, 0, 0])[0] == 0x60  # 30 ms
    assert _sdo(bus, [0x23, 0x65, 0x60, 0, 100, 0, 0, 0])[0] == 0x60  # 100 counts
    window = 100 * v.consts.enc_res
    _pp(bus)
    _new_setpoint(bus, 1000)  # 1 mm, and the valve does not move: the error grows
    outside, bits = [], []
    for k in range(80):
        v.tick = k
        node._step(v, 0, True, k)
        outside.append(abs(v.state[0][cascade.FOLLOW]) > window)
        bits.append(bool(dev.statusword() & 0x2000))
    assert not v.flags, v.flags  # inside the tracking window (0x2120): no fault
    lag = bits.index(True) - outside.index(True)
    assert 29 <= lag <= 31, (outside.index(True), bits.index(True))
    assert all(bits[bits.index(True):])
    v.state[0][cascade.FOLLOW] = 0.0  # back inside: cleared at once
    assert not dev.statusword() & 0x2000


# --- the EDS (CiA 306): its limits are the device's ---

@pytest.mark.parametrize(("index", "size"), [(0x2110, 2), (0x2111, 2), (0x607A, 4)])
def test_the_eds_high_limit_is_what_the_device_takes(rig, index, size):
    """A master sizes its writes by the EDS's HighLimit (CiA 306): the device takes that value
    (no range abort; the valve at rest on its seat) and refuses one more with 0x06090031.
    Before: 0x2110 and 0x2111 up to 2000 (20 A) in the EDS, refused above 1500 (the drive's
    15 A); 0x607A up to 16383, refused above the valve's position limit."""
    import canopen

    from lvvactl.controller import od_check

    _, _, bus = rig
    high = canopen.import_od(str(od_check.shipped_eds()), NID)[index].max
    cmd = {2: 0x2B, 4: 0x23}[size]
    fmt = {2: "<h", 4: "<l"}[size]
    if index == 0x2111:  # at most the peak: the peak at its highest first
        assert _sdo(bus, [0x2B, 0x10, 0x21, 0, *struct.pack("<h", high), 0, 0])[0] == 0x60
    got = _sdo(bus, [cmd, index & 0xFF, index >> 8, 0, *struct.pack(fmt, high), *bytes(4 - size)])
    assert _abort(got) not in (0x06090031, 0x06090032, 0x06090036), hex(_abort(got) or 0)
    too = _sdo(bus, [cmd, index & 0xFF, index >> 8, 0, *struct.pack(fmt, high + 1),
                     *bytes(4 - size)])
    assert _abort(too) == 0x06090031


def test_every_entry_of_the_eds_is_read_and_written_as_its_access_type_says(rig):
    """A master walking the shipped EDS with python canopen alone (CiA 306 AccessType, CiA
    301): every entry, sub 0 of each record and array too, is readable, its answer as long as
    its data type (a string: its text); a `const` entry reads its DefaultValue; writing an
    `ro` or `const` entry is refused 0x06010002 and changes nothing; an `rw` entry takes the
    value it holds, in PRE-OPERATIONAL, a PDO's mapping and inhibit time with the PDO not
    valid and the mapping's sub 0 at 0 first (CiA 301 7.5.2.35-38: the procedure canopen's
    pdo.save() follows). The entries come from the file, as a master reads them, not from
    the firmware's table; the walk must meet all of them."""
    import canopen
    from canopen.objectdictionary import ODVariable

    node, co, bus = rig
    net = canopen.Network(bus)
    net.connect()
    size = {0x01: 1, 0x02: 1, 0x03: 2, 0x04: 4, 0x05: 1, 0x06: 2, 0x07: 4, 0x10: 3}
    try:
        drive = canopen.RemoteNode(NID, _eds())
        net.add_node(drive)
        drive.sdo.RESPONSE_TIMEOUT = 0.5
        drive.nmt.state = "PRE-OPERATIONAL"
        time.sleep(0.05)
        entries = [(obj, True) if isinstance(obj, ODVariable) else None for obj in _eds().values()]
        entries = [(var, False) for obj in _eds().values() if not isinstance(obj, ODVariable)
                   for var in obj.values()] + [e for e in entries if e is not None]
        walked = {"read": 0, "refused": 0, "written": 0}
        for var, _ in sorted(entries, key=lambda e: (e[0].index, e[0].subindex)):
            where = f"{var.index:#06x} sub {var.subindex} ({var.name}, {var.access_type})"
            data = drive.sdo.upload(var.index, var.subindex)
            walked["read"] += 1
            if var.data_type in size:
                assert len(data) == size[var.data_type], (where, data.hex())
            else:
                assert data, where
            if var.access_type == "const":
                assert var.decode_raw(data) == var.default, (where, data)
            if var.access_type in ("ro", "const"):
                with pytest.raises(canopen.SdoAbortedError) as refused:
                    drive.sdo.download(var.index, var.subindex, data)
                assert refused.value.code == 0x06010002, (where, hex(refused.value.code))
                walked["refused"] += 1
            else:
                pdo_map = 0x1600 <= var.index < 0x1800 or 0x1A00 <= var.index < 0x1C00
                comm = var.index - 0x200 if pdo_map else var.index
                fenced = pdo_map or (0x1400 <= var.index < 0x1C00 and var.subindex == 3)
                if fenced:  # CiA 301: the PDO not valid, its mapping off, then the change
                    cob = drive.sdo[comm][1].raw
                    drive.sdo[comm][1].raw = cob | 1 << 31
                    count = drive.sdo[comm + 0x200][0].raw
                    drive.sdo[comm + 0x200][0].raw = 0
                drive.sdo.download(var.index, var.subindex, data)
                if fenced:
                    drive.sdo[comm + 0x200][0].raw = count if (var.index, var.subindex) != (
                        comm + 0x200, 0) else var.decode_raw(data)
                    drive.sdo[comm][1].raw = cob
                walked["written"] += 1
            assert drive.sdo.upload(var.index, var.subindex) == data, where
    finally:
        net.disconnect()
    assert walked["read"] == len(entries) == walked["refused"] + walked["written"], walked
    from lvvactl.controller import od_check

    in_file = od_check.shipped_eds().read_text().count("\nAccessType=")
    assert walked["read"] == in_file, (walked, in_file)  # every entry of the file (180)
    assert walked["refused"] > 40 and walked["written"] > 60, walked


# --- the network: every node a scan lists is a CANopen node (CiA 301 7.2.8.3, 7.4.3) ---

@pytest.fixture
def with_sequencer(request):
    """The controller's devices and lvvactl's sequencer (real time, its own heartbeat and
    receive loop, as `lvvactl sequence` runs it) on one virtual bus, and a tester's bus."""
    import threading

    from lvvactl.hil import assemble
    from lvvactl.hil.scenario import load_scenario
    from lvvactl.protocol import nmt

    channel = f"scan-{request.node.name}"
    with served_controller(channel) as (node, co):
        sc = load_scenario("exhaust-1khz")
        setups = assemble.setups_for(sc)
        seq = assemble.sequencer_node(can.Bus(interface="virtual", channel=channel), sc,
                                      setups, lockstep=False)
        producer = nmt.Producer(seq.send, [frames.SEQUENCER_NODE_ID])
        seq.serve_identity(producer)
        producer.boot()
        producer.operational()
        stop = threading.Event()

        def serve() -> None:
            while not stop.is_set():
                msg = seq.rx.recv(0.0005)
                if msg is not None:
                    seq.handle(msg)
                producer.tick(time.perf_counter())

        th = threading.Thread(target=serve, daemon=True)
        th.start()
        tester = can.Bus(interface="virtual", channel=channel)
        try:
            yield seq, producer, tester
        finally:
            stop.set()
            th.join(2)
            tester.shutdown()


def test_every_node_canopens_scanner_lists_answers_its_device_type(with_sequencer):
    """CiA 301: 0x1000 (device type) is mandatory in every CANopen device, and a node whose
    heartbeat is on 0x700 + id is one. canopen's `scanner.search()` lists the nodes it hears
    (heartbeats too): with the sequencer running it listed 0x20, whose read of 0x1000 timed
    out (no SDO server: issue 21). Now each node listed answers, the sequencer as an NMT
    master device (device type 0: no device profile)."""
    import canopen

    _, _, bus = with_sequencer
    net = canopen.Network(bus)
    net.connect()
    try:
        time.sleep(0.25)  # a heartbeat period: the nodes heard
        net.scanner.search()
        time.sleep(0.3)
        listed = sorted(net.scanner.nodes)
        assert listed == [NID, frames.SEQUENCER_NODE_ID], listed
        types = {}
        for n in listed:
            probe = net.add_node(canopen.RemoteNode(n, canopen.ObjectDictionary()))
            probe.sdo.RESPONSE_TIMEOUT = 0.5
            types[n] = int.from_bytes(probe.sdo.upload(0x1000, 0), "little")
        assert types == {NID: objects.DEVICE_TYPE, frames.SEQUENCER_NODE_ID: 0}
    finally:
        net.disconnect()


def test_the_sequencer_answers_as_an_nmt_master_device(with_sequencer):
    """CiA 301's mandatory objects (0x1000, 0x1001, 0x1018 with its four entries) and what a
    master reads of an NMT master (CiA 302: 0x1F80 bit 0; 0x1017 its producer heartbeat time,
    which is its period on the bus), CiA 301's abort codes for the rest: no object
    0x06020000, no sub-index 0x06090011, read-only 0x06010002, a segment outside a transfer
    0x05040001. Before: no answer to any of them."""
    seq, producer, bus = with_sequencer
    sid = frames.SEQUENCER_NODE_ID

    def ask(data: list[int]) -> bytes | None:
        _drain(bus)
        bus.send(can.Message(arbitration_id=0x600 + sid, data=bytes(data), is_extended_id=False))
        return _await(bus, 0x580 + sid)

    def up(index: int, sub: int = 0) -> bytes | None:
        return ask([0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0])

    assert up(0x1000)[0] == 0x43 and _value(up(0x1000)) == 0
    assert up(0x1001)[0] == 0x4F  # one byte, size indicated
    assert _value(up(0x1018, 0)) & 0xFF == 4
    assert _value(up(0x1018, 4)) == sid
    assert _value(up(0x1F80)) & 1
    assert up(0x1017)[0] == 0x4B and _value(up(0x1017)) & 0xFFFF == 100
    assert _abort(up(0x6041)) == 0x06020000
    assert _abort(up(0x1018, 5)) == NO_SUB
    assert _abort(ask([0x23, 0x00, 0x10, 0, 1, 0, 0, 0])) == 0x06010002
    assert _abort(ask([0x60, 0, 0, 0, 0, 0, 0, 0])) == BAD_COMMAND
    # its heartbeat time written is its period (within the drives' 10-500 ms)
    assert _abort(ask([0x2B, 0x17, 0x10, 0, 0xF4, 0x01 + 1, 0, 0])) == 0x06090031
    assert ask([0x2B, 0x17, 0x10, 0, 50, 0, 0, 0])[0] == 0x60
    assert producer.period_s == 0.05 and _value(up(0x1017)) & 0xFFFF == 50


# --- PDO (CiA 301 7.2.2): the mapped objects are the PDOs' data ---

@functools.cache
def _eds():  # noqa: ANN202
    """The shipped EDS as python canopen reads it (a master's view of the device)."""
    import canopen

    from lvvactl.controller import od_check

    return canopen.import_od(str(od_check.shipped_eds()), NID)


def _mapped(bus: can.BusABC, mapping: int, data: bytes) -> dict[int, int]:
    """The fields of PDO `data` as the device's mapping parameter (read by SDO, as a master's
    pdo.read() does) lays them out: sub -> raw value, each from its bit offset and length,
    sign-extended where the EDS's data type is signed."""
    od = _eds()
    raw, at, out = int.from_bytes(data, "little"), 0, {}
    for k in range(1, (_value(_upload(bus, mapping, 0)) & 0xFF) + 1):
        entry = _value(_upload(bus, mapping, k))
        index, sub, bits = entry >> 16, entry >> 8 & 0xFF, entry & 0xFF
        field = raw >> at & ((1 << bits) - 1)
        if od[index][sub].data_type in (0x02, 0x03, 0x04, 0x10) and field >> (bits - 1):
            field -= 1 << bits
        out[sub] = field
        at += bits
    return out


def _read_signed(bus: can.BusABC, index: int, sub: int) -> int:
    var = _eds()[index][sub]
    answer = _upload(bus, index, sub)
    assert answer is not None and answer[0] & 0xE3 == 0x43, answer  # expedited, size given
    n = 4 - (answer[0] >> 2 & 3)
    return int.from_bytes(answer[4:4 + n], "little",
                          signed=var.data_type in (0x02, 0x03, 0x04, 0x10))


def test_an_sdo_read_of_a_mapped_object_gives_what_its_pdo_carries(rig):
    """CiA 301 7.2.2: a PDO carries the values of the objects it maps, so an SDO read of one
    gives what the PDO carries (and what an RPDO brought). Before (helper-31, a run with a
    fault): TPDO2 0x292 carried state 4, a fault count of 1 and the fault flags, TPDO3 0x392
    the command's -40 mA and enable, RPDO4 0x512 the feedback it stepped on, while an SDO
    read of 0x2402, 0x2411 and 0x2410 gave 0 for every field (the EDS's defaults)."""
    node, co, bus = rig
    v = node.valves[2]
    _drain(bus)
    for k in range(31):  # the plant's feedback, as its RPDO4 carries it: 31 ticks, 3 counts
        before = node.counters.received
        bus.send(frames.encode_feedback(2, k, 3 + k % 2, -0.04, frames.DriveStatus.ENABLED))
        _handled(node, before)
        if k == 20:
            node.latch(v, faults.FOLLOWING_ERROR)  # a fault: the status frame says so
    last: dict[int, bytes] = {}
    while (m := bus.recv(0)) is not None:
        last[m.arbitration_id] = bytes(m.data)
    fb = frames.encode_feedback(2, 30, 3, -0.04, frames.DriveStatus.ENABLED)
    trigger = frames.encode_trigger(2, 7, frames.TriggerAction.OPEN, 2e-3, 5e-3, 10e-3)
    before = node.counters.received
    bus.send(trigger)  # RPDO2 (the drive is switched off: taken, not acted on)
    _handled(node, before)
    carried = {0x1603: (0x2410, bytes(fb.data)), 0x1A01: (0x2402, last[0x280 + NID]),
               0x1A02: (0x2411, last[0x380 + NID]), 0x1601: (0x2400, bytes(trigger.data))}
    for mapping, (index, data) in carried.items():
        fields = _mapped(bus, mapping, data)
        assert any(fields.values()), (hex(index), fields)  # something to tell apart from 0
        got = {sub: _read_signed(bus, index, sub) for sub in fields}
        assert got == fields, (hex(index), got, fields)
    # an SDO write of one field of the trigger: the record holds it, the rest as the PDO left it
    assert _sdo(bus, [0x2F, 0x00, 0x24, 1, 9, 0, 0, 0])[0] == 0x60
    fields = _mapped(bus, 0x1601, bytes(trigger.data))
    assert {sub: _read_signed(bus, 0x2400, sub) for sub in fields} == {**fields, 1: 9}


# --- PDO (CiA 301 7.2.2, 7.5.2.35-38): a master maps them ---

def _nmt(bus: can.BusABC, cmd: int) -> None:
    bus.send(can.Message(arbitration_id=0, data=bytes([cmd, NID]), is_extended_id=False))
    time.sleep(0.05)


def _w32(bus: can.BusABC, index: int, sub: int, value: int) -> bytes | None:
    return _sdo(bus, [0x23, index & 0xFF, index >> 8, sub, *struct.pack("<L", value)])


def _w8(bus: can.BusABC, index: int, sub: int, value: int) -> bytes | None:
    return _sdo(bus, [0x2F, index & 0xFF, index >> 8, sub, value, 0, 0, 0])


def test_a_master_remaps_a_tpdo_and_the_device_sends_what_it_mapped(rig):
    """canopen's own PDO configuration (`pdo.read()`, remap, `pdo.save()`: disable by COB-ID
    bit 31, sub 0 to 0, the entries, sub 0, enable) in PRE-OPERATIONAL: TPDO1 to 0x6064
    (position actual) + 0x6041 (statusword); in OPERATIONAL its frames carry them, decoded by
    canopen from the map it saved. Before: every PDO parameter read-only (0x06010002), the
    save failed. A reset communication brings back the EDS's static default (CiA 301)."""
    import canopen

    from lvvactl.controller import od_check

    node, co, bus = rig
    v = node.valves[2]
    v.last_counts = 1234  # the encoder's last feedback
    net = canopen.Network(bus)
    net.connect()
    try:
        drive = canopen.RemoteNode(NID, str(od_check.shipped_eds()))
        net.add_node(drive)
        drive.nmt.state = "PRE-OPERATIONAL"
        time.sleep(0.05)
        drive.tpdo.read()
        assert [var.index for var in drive.tpdo[1].map] == [0x6041, 0x6061]  # the EDS's
        drive.tpdo[1].clear()
        drive.tpdo[1].add_variable(0x6064)
        drive.tpdo[1].add_variable(0x6041)
        drive.tpdo[1].trans_type = 254
        drive.tpdo[1].event_timer = 10
        drive.tpdo[1].enabled = True
        drive.tpdo[1].save()  # this PDO (tpdo.save() also saves the static ones: refused)
        # (the bus is canopen's now: read through its client)
        assert drive.sdo[0x1A00][0].raw == 2 and drive.sdo[0x1A00][1].raw == 0x60640020
        drive.nmt.state = "OPERATIONAL"
        drive.tpdo[1].wait_for_reception(1.0)
        time.sleep(0.05)
        drive.tpdo[1].wait_for_reception(1.0)
        assert drive.tpdo[1]["Position actual value"].raw == 1234
        assert drive.tpdo[1]["Statusword"].raw == co.devices[2].statusword()
        assert len(drive.tpdo[1].data) == 6
    finally:
        net.notifier.stop()  # the bus stays the rig's
    _nmt(bus, 0x82)  # reset communication: the power-on (EDS) mapping again
    time.sleep(0.05)
    assert _value(_upload(bus, 0x1A00, 0)) & 0xFF == 2
    assert _value(_upload(bus, 0x1A00, 1)) == 0x60410010
    assert _value(_upload(bus, 0x1A00, 2)) == 0x60610008


def test_the_mapping_is_refused_while_operational_or_the_pdo_valid(rig):
    """CiA 301: the mapping changes only with the PDO not valid and its sub 0 at 0 (0x06090030
    otherwise; the device refuses it in OPERATIONAL too, 0x08000022), each entry an object the
    device can map (0x06040041: not mappable, not in that direction, or not whole; 0x06020000
    no such object) and the PDO's objects within its 8 bytes when sub 0 is set (0x06040042).
    The COB-ID keeps its CAN-ID (0x06090030 for another), transmission types 241-253 are
    refused, the lvvactl frames' PDOs stay static (0x06010002)."""
    _, co, bus = rig
    dev = co.devices[2]
    assert _abort(_w8(bus, 0x1A00, 0, 0)) == 0x08000022  # OPERATIONAL
    _nmt(bus, 0x80)
    assert _abort(_w8(bus, 0x1A00, 0, 0)) == 0x06090030  # valid
    assert _w32(bus, 0x1800, 1, 0xC0000000 | 0x180 + NID)[0] == 0x60  # not valid (no RTR)
    assert _abort(_w32(bus, 0x1A00, 1, 0x60640020)) == 0x06090030  # sub 0 is 2
    assert _w8(bus, 0x1A00, 0, 0)[0] == 0x60
    assert _abort(_w32(bus, 0x1A00, 1, 0x21100010)) == 0x06040041  # not mappable
    assert _abort(_w32(bus, 0x1A00, 1, 0x60640010)) == 0x06040041  # half of 0x6064
    assert _abort(_w32(bus, 0x1A00, 1, 0x60990020)) == 0x06020000  # no such object
    for k, raw in enumerate((0x60640020, 0x60F40020, 0x607A0020), 1):
        assert _w32(bus, 0x1A00, k, raw)[0] == 0x60
    assert _abort(_w8(bus, 0x1A00, 0, 3)) == 0x06040042  # 96 bits
    assert _abort(_w8(bus, 0x1A00, 0, 4)) == 0x06040041  # entry 4 is empty
    assert _w8(bus, 0x1A00, 0, 2)[0] == 0x60
    assert _abort(_w32(bus, 0x1800, 1, 0x40000000 | 0x181 + NID)) == 0x06090030  # CAN-ID
    assert _abort(_w8(bus, 0x1800, 2, 252)) == 0x06090030  # RTR: not served
    assert _w32(bus, 0x1800, 1, 0x40000000 | 0x180 + NID)[0] == 0x60  # valid again
    assert dev.pdo_map(0x1800) == [(0x6064, 0, 32), (0x60F4, 0, 32)]
    # an RPDO maps what the firmware takes (the statusword is read-only: not into an RPDO)
    assert _w32(bus, 0x1400, 1, 0x80000000 | 0x200 + NID)[0] == 0x60
    assert _w8(bus, 0x1600, 0, 0)[0] == 0x60
    assert _abort(_w32(bus, 0x1600, 1, 0x60410010)) == 0x06040041
    # the static PDOs of the lvvactl frames (the LEG trigger, the inner link)
    assert _abort(_w8(bus, 0x1601, 0, 0)) == 0x06010002
    assert _abort(_w32(bus, 0x1802, 1, 0xC0000000 | 0x380 + NID)) == 0x06010002


def test_a_tpdo_says_it_takes_no_remote_request_and_keeps_to_it(rig):
    """CiA 301 7.5.2.36: bit 30 of a TPDO's COB-ID is 0 where remote requests (RTR) for the
    PDO are allowed, 1 where not; the device serves none (the gate drops remote frames,
    transmission types 252/253 are refused). Before (helper-31): every TPDO's COB-ID had bit
    30 clear (0x192, 0x292, 0x392, 0x80000492), so a master's remote request for TPDO1 went
    unanswered where the device said it allowed it, and a COB-ID written with bit 30 clear was
    taken. Each TPDO: where it says RTR allowed, a remote frame is answered with the PDO;
    asking for RTR where it is refused, writing bit 30 clear, is refused (0x06090030)."""
    _, co, bus = rig
    assert _sdo(bus, [0x2B, 0x00, 0x18, 5, 0, 0, 0, 0])[0] == 0x60  # TPDO1: no event timer
    time.sleep(0.05)
    for comm in (0x1800, 0x1801, 0x1802, 0x1803):
        cob = _value(_upload(bus, comm, 1))
        if not cob & 1 << 30:  # RTR allowed: a remote frame for a valid PDO is answered
            assert not cob & 1 << 31, f"{comm:#06x}: {cob:#010x}"
            _drain(bus)
            bus.send(can.Message(arbitration_id=cob & 0x7FF, is_remote_frame=True, dlc=8,
                                 is_extended_id=False))
            got = _await(bus, cob & 0x7FF, 0.2)
            assert got is not None, f"{comm:#06x} ({cob:#010x}): RTR allowed, not answered"
    _nmt(bus, 0x80)
    for comm in (0x1800, 0x1803):  # the remappable TPDOs (the static ones refuse any write)
        cob = _value(_upload(bus, comm, 1))
        assert _w32(bus, comm, 1, cob | 1 << 31)[0] == 0x60  # not valid, as canopen does
        assert _abort(_w32(bus, comm, 1, cob & ~(1 << 30) | 1 << 31)) == 0x06090030, hex(comm)
        assert _w32(bus, comm, 1, cob)[0] == 0x60  # as it was


def test_synchronous_pdos_go_on_sync(rig):
    """CiA 301 transmission types: a TPDO of type n is sent on every n-th SYNC (TPDO4, mapped
    by the EDS to 0x6064 + 0x60F4, enabled by a master); an RPDO of type 0-240 is actuated at
    the next SYNC, not on arrival (RPDO1 remapped to the controlword + 0x607A). Before: no
    PDO parameter could be written and SYNC was ignored."""
    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    v.last_counts = 321
    _nmt(bus, 0x80)
    assert _w8(bus, 0x1803, 2, 2)[0] == 0x60  # every 2nd SYNC
    assert _w32(bus, 0x1803, 1, 0x40000000 | 0x480 + NID)[0] == 0x60  # valid (no RTR)
    assert _w32(bus, 0x1400, 1, 0x80000000 | 0x200 + NID)[0] == 0x60
    assert _w8(bus, 0x1600, 0, 0)[0] == 0x60
    assert _w32(bus, 0x1600, 1, 0x60400010)[0] == 0x60
    assert _w32(bus, 0x1600, 2, 0x607A0020)[0] == 0x60
    assert _w8(bus, 0x1600, 0, 2)[0] == 0x60
    assert _w8(bus, 0x1400, 2, 1)[0] == 0x60  # synchronous
    assert _w32(bus, 0x1400, 1, 0x200 + NID)[0] == 0x60
    _nmt(bus, 0x01)
    _drain(bus)
    sync = can.Message(arbitration_id=0x80, data=b"", is_extended_id=False)
    got = []
    for _ in range(4):
        bus.send(sync)
        got.append(_await(bus, 0x480 + NID, 0.2))
    assert [g is not None for g in got] == [False, True, False, True], got
    assert struct.unpack("<ll", got[1]) == (321, 0)
    bus.send(can.Message(arbitration_id=0x200 + NID, data=struct.pack("<Hl", 0x06, 777),
                         is_extended_id=False))
    time.sleep(0.05)
    assert dev.get(0x607A) != 777 and dev.machine.state.name == "SWITCH_ON_DISABLED"
    bus.send(sync)
    time.sleep(0.05)
    assert dev.get(0x607A) == 777 and dev.machine.state.name == "READY_TO_SWITCH_ON"
    # of another length than its mapping (6 bytes): not processed (CiA 301)
    bus.send(can.Message(arbitration_id=0x200 + NID, data=bytes([0x07, 0]),
                         is_extended_id=False))
    bus.send(sync)
    time.sleep(0.05)
    assert dev.machine.state.name == "READY_TO_SWITCH_ON"


# --- cyclic synchronous position (CiA 402 mode 8) ---

def _csp(bus: can.BusABC) -> None:
    """Mode 8, operation enabled (SDO), OPERATIONAL."""
    _enable(bus)
    assert _w8(bus, 0x6060, 0, 8)[0] == 0x60


def _sync_ticks(node, co, bus, k0: int, n: int, counts) -> int:  # noqa: ANN001
    """SYNC, then one tick per period (the rig's valve at `counts(tick)`)."""
    v = node.valves[2]
    for k in range(k0, k0 + n):
        bus.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        time.sleep(0.003)
        v.tick = k
        node._step(v, counts(k), True, k)
    return k0 + n


def test_csp_is_a_supported_mode_and_its_period_a_whole_number_of_ticks(rig):
    """CiA 402: 0x6502 bit 7 (cyclic synchronous position), 0x6060 = 8 taken and displayed;
    0x60C2 (interpolation time period) a whole number of the loop's periods. Before: 0x6502
    0x00010001 and 0x6060 = 8 refused."""
    _, _, bus = rig
    assert _value(_upload(bus, 0x6502, 0)) & 1 << 7
    assert _w8(bus, 0x6060, 0, 8)[0] == 0x60 and _value(_upload(bus, 0x6061, 0)) & 0xFF == 8
    assert _abort(_w8(bus, 0x6060, 0, 7)) == 0x06090030  # interpolated position: not here
    assert _value(_upload(bus, 0x60C2, 1)) & 0xFF == 1
    assert _abort(_w8(bus, 0x60C2, 1, 0)) == 0x06090032  # CiA 402: 1-255
    assert _w8(bus, 0x60C2, 1, 2)[0] == 0x60  # 2 ms: two periods at 1 kHz
    assert _abort(_sdo(bus, [0x2F, 0xC2, 0x60, 2, 0xFC, 0, 0, 0])) == 0x06090030  # 200 us


def test_csp_follows_the_set_points_within_the_limits_and_a_jump_is_a_following_error(rig):
    """Each SYNC's 0x607A is the set-point of the next period, the reference a straight line
    to it (clipped to 0x607D, as profile position); a set-point further than the valve can
    follow in one period is a following error (CiA 402): EMCY 0x8611, the fault's slow close
    (the reference never jumps: the valve is not driven onto the seat). Before: no mode 8."""
    from lvvactl.controller import cascade
    from lvvactl.controller.cia402 import State

    node, co, bus = rig
    dev, v = co.devices[2], node.valves[2]
    s = v.state[0]
    _csp(bus)
    assert _sdo(bus, [0x23, 0x7D, 0x60, 2, *struct.pack("<l", 3000)])[0] == 0x60
    follow = lambda k: round(s[cascade.X_REF] / v.consts.enc_res)  # noqa: E731
    k = 0
    for x in range(100, 3501, 100):  # 0.1 mm a period, up to past the software limit
        assert _sdo(bus, [0x23, 0x7A, 0x60, 0, *struct.pack("<l", x)])[0] == 0x60
        k = _sync_ticks(node, co, bus, k, 1, follow)
    k = _sync_ticks(node, co, bus, k, 3, follow)
    assert abs(s[cascade.X_REF] - 3e-3) < 1e-9, s[cascade.X_REF]  # clipped at 0x607D
    assert v.mode in (cascade.OPENING, cascade.OPEN) and not v.flags
    _drain(bus)
    assert _sdo(bus, [0x23, 0x7A, 0x60, 0, *struct.pack("<l", 0)])[0] == 0x60  # 3 mm to 0
    k = _sync_ticks(node, co, bus, k, 2, follow)
    assert v.flags & faults.FOLLOWING_ERROR and dev.csp_jumps == 1
    assert dev.machine.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    emcy = _await(bus, 0x80 + NID)
    assert emcy is not None and struct.unpack_from("<H", emcy)[0] == 0x8611
    # the fault's close from 3 mm over its slow close time, not the jump
    refs = []
    for j in range(k, k + round(v.consts.fault_close_time / v.consts.dt)):
        v.tick = j
        node._step(v, follow(j), True, j)
        refs.append(s[cascade.X_REF])
    steps = np.abs(np.diff(refs))
    assert refs[0] > 2.5e-3 and steps.max() < 3e-3 / (0.25 * len(refs)), steps.max()


def _sync(bus: can.BusABC, x: int, node=None) -> None:  # noqa: ANN001
    """The master's set-point `x` (counts) and its SYNC, no tick stepped; with the served
    `node`, until it has read the SYNC (a fixed 3 ms, in a CI run with other work beside it,
    once left the SYNC unread when the test stepped the tick: [1000, 1000, 1000])."""
    assert _sdo(bus, [0x23, 0x7A, 0x60, 0, *struct.pack("<l", x)])[0] == 0x60
    seen = node.counters.received if node is not None else 0
    bus.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
    end = time.monotonic() + 1.0
    while node is not None and node.counters.received == seen and time.monotonic() < end:
        time.sleep(0.0005)
    time.sleep(0.003)


def test_csp_a_late_set_point_is_extrapolated_one_period_and_a_burst_never_jumps(rig):
    """The drive's clock times the interpolation from each SYNC's arrival, from where the
    reference is (CiA 402 CSP as drives do it: a late set-point is extrapolated along the last
    segment for at most one interpolation period, then held; never past 0x607D). Two SYNCs in
    one period (a late master catching up): the second's segment takes the next period (a
    set-point waits at most three); more: the reference moves on from where it is, its speed
    bounded (twice the proven mean speed), never a jump. Before: a late SYNC held the
    reference at the last set-point at once (the valve braked, then lagged: the real-time CSP
    test 2.4 % short in 2 of 6 runs) and a burst jumped it a whole set-point in no time."""
    from lvvactl.controller import cascade

    node, co, bus = rig
    v = node.valves[2]
    s = v.state[0]
    _csp(bus)
    assert _sdo(bus, [0x23, 0x7D, 0x60, 2, *struct.pack("<l", 3000)])[0] == 0x60
    ref = lambda: round(s[cascade.X_REF] / v.consts.enc_res)  # noqa: E731
    k = 0
    for x in range(100, 1001, 100):  # 0.1 mm a period, the valve where its reference is
        _sync(bus, x, node)
        _run(node, v, range(k, k + 1), ref())
        k += 1
    refs = []
    for j in range(k, k + 3):  # the next SYNC is late: three ticks without one
        _run(node, v, range(j, j + 1), ref())
        refs.append(ref())
    k += 3
    assert refs == [1000, 1100, 1100], refs  # the last segment on for one period, then held
    _sync(bus, 1100, node)  # the late one: where the extrapolation is, the reference waits there
    _run(node, v, range(k, k + 1), ref())
    k += 1
    assert ref() == 1100
    _sync(bus, 1200, node)
    _sync(bus, 1300, node)  # two in one period
    refs = []
    for j in range(k, k + 4):  # and the next one late again
        _run(node, v, range(j, j + 1), ref())
        refs.append(ref())
    k += 4
    # each in its own period (the second waits for the next slot: the drive keeps its
    # rhythm; run at once, two segments in one period and none in the next overshot the
    # lift by up to 107 counts in real time), from where it is, not from 1200 at once; then
    # on at the master's speed (0.1 mm a period) for the late one's period
    assert refs == [1100, 1200, 1300, 1400], refs
    # a late master's burst: set-points 0.5 mm apart, each followable, 2 mm ahead in all
    for x in range(1800, 3301, 500):
        _sync(bus, x, node)
    refs = []
    for j in range(k, k + 12):  # the master holds its target, past the software limit: the
        if j >= k + 4:          # reference brakes to the limit on the way (helper-38)
            _sync(bus, 3300, node)
        _run(node, v, range(j, j + 1), ref())
        refs.append(ref())
    k += 12
    step = 2 * v.move_speed_max / v.consts.enc_res * v.consts.dt  # counts a period, at most
    assert max(np.diff([1400, *refs])) <= step + 1, refs
    assert refs[-1] == 3000 and not v.flags, (refs, v.flags)  # clipped at 0x607D, no fault
    for j in range(k, k + 3):  # late at the software limit: the extrapolation stops there
        _run(node, v, range(j, j + 1), ref())
        assert ref() == 3000


def test_csp_a_master_sending_too_fast_waits_a_bounded_time_and_the_landing_comes_last(rig):
    """A master whose SYNCs come twice a period (its clock fast, or catching up for a while):
    no set-point waits more than `CSP_BUFFER_PERIODS` for its slot (the queue never grows:
    the reference is never more than that and one period behind the newest set-point), and
    a set-point on the seat is the landing (the firmware's own close, once) in its slot after
    those still waiting: no set-point runs after it, and the valve seats with no fault.
    Before (a landing at once, closing from a reference three periods behind at the speed
    planned from the last set-point): a following error at the close, 2 real-time runs in
    3."""
    from lvvactl.controller import cascade
    from lvvactl.controller.node import CSP_ACTION

    node, co, bus = rig
    v = node.valves[2]
    s = v.state[0]
    _csp(bus)
    ref = lambda: round(s[cascade.X_REF] / v.consts.enc_res)  # noqa: E731
    k, x = 0, 100  # off the seat band (a set-point there is a landing)
    for _ in range(10):  # two set-points a period, 10 counts apart: the master's 20 um/ms
        for _ in range(2):
            x += 10
            _sync(bus, x, node)
        waiting = [p[0] for p in v.pending if p[1] == CSP_ACTION]
        assert waiting and max(waiting) <= v.tick + 1 + device.CSP_BUFFER_PERIODS, waiting
        _run(node, v, range(k, k + 1), ref())
        k += 1
    assert x - ref() <= (device.CSP_BUFFER_PERIODS + 1) * 20 + 1 and not v.flags, (x, ref())
    _sync(bus, x + 10, node)
    _sync(bus, 0, node)  # the landing, with set-points still waiting for their slots
    _sync(bus, 0, node)  # and another: one close
    closes = [p[0] for p in v.pending if p[1] == cascade.CLOSE_ACTION]
    assert len(closes) == 1, v.pending
    # (in the same tick the close, queued after, is taken last)
    assert all(p[0] <= closes[0] for p in v.pending if p[1] == CSP_ACTION), v.pending
    for j in range(k, k + 60):  # the valve where its reference is
        _run(node, v, range(j, j + 1), ref())
    assert ref() <= 0 and v.mode == cascade.SEATED and not v.flags, (ref(), v.mode)


def test_csp_in_lockstep_takes_one_sync_a_period_however_fast_the_master_sends():
    """Lockstep, mode 8: each SYNC's set-point lands on its own period. The drive answers a
    SYNC's TPDO4 at once, so a master that waits for it (examples/canopen_csp.py --lockstep)
    sends faster than the plant and controller step; a SYNC that comes before the last one's
    period has run waits for it (the plant waits for the drive's tick as the tick waits for
    its SYNC). Before: three SYNCs before the next feedback all landed on one tick, the
    reference jumped to the last but one and the next tick waited for a SYNC that had come
    (a lockstep CSP run read the lift as -8 counts: the jumps tripped the following error
    before the valve moved, EMCY 0x8611, 1 run of 2 on a loaded machine)."""
    from lvvactl.controller import cascade
    from lvvactl.hil import assemble
    from lvvactl.hil.scenario import load_scenario

    setups = assemble.setups_for(load_scenario("exhaust-1khz"))
    bus = can.Bus(interface="virtual", channel="conf-csp-lockstep")
    tester = can.Bus(interface="virtual", channel="conf-csp-lockstep")
    try:
        node = assemble.controller_node(bus, setups, lockstep=True, own_process=True)
        co = device.attach(node, enabled=False)
        producer = co.producer()
        producer.boot()
        producer.operational()
        v = node.valves[2]
        s = v.state[0]

        def frame(can_id: int, data: bytes) -> None:
            node.handle(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

        def sdo(data: list[int]) -> None:
            frame(0x600 + NID, bytes(data))
            answer = _await(tester, 0x580 + NID, 0.5)
            assert answer is not None and answer[0] == 0x60, answer

        def feedback(k: int) -> None:
            frame(*_fb(k, round(s[cascade.X_REF] / v.consts.enc_res)))

        for k in range(3):
            feedback(k)
        for cw in (0x06, 0x07, 0x0F):
            sdo([0x2B, 0x40, 0x60, 0, cw, 0, 0, 0])
        sdo([0x2F, 0x60, 0x60, 0, 8, 0, 0, 0])
        for x in (100, 200, 300):  # the master's next three, before the plant's next tick
            sdo([0x23, 0x7A, 0x60, 0, *struct.pack("<l", x)])
            frame(0x80, b"")
        refs = []
        for k in range(3, 7):
            feedback(k)
            refs.append((v.tick, round(s[cascade.X_REF] / v.consts.enc_res)))
        # one set-point a tick (each the next period's); the fourth tick waits for a SYNC
        assert refs == [(3, 0), (4, 100), (5, 200), (5, 200)], refs
        assert co.devices[2].syncs_deferred == 2 and not v.flags
        frame(0x80, b"")  # 0x607A is still 300: the held tick goes on
        assert v.tick == 6 and round(s[cascade.X_REF] / v.consts.enc_res) == 300
    finally:
        tester.shutdown()
        bus.shutdown()


def _fb(k: int, counts: int) -> tuple[int, bytes]:
    msg = frames.encode_feedback(2, k, counts, 0.0)
    return msg.arbitration_id, bytes(msg.data)
