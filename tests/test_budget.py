"""CAN bit budget: frame lengths against a bit-level stuffer, bus load, loop-rate limit."""

from __future__ import annotations

import can
import pytest

from lvvactl.hil.budget import (
    bus_load,
    frame_bits,
    loop_schedule,
    max_loop_rate,
    schedule_from_frames,
)


def _crc15(bits: list[int]) -> list[int]:
    crc = 0
    for b in bits:
        feedback = b ^ (crc >> 14) & 1
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599  # CAN CRC-15 polynomial
    return [(crc >> (14 - i)) & 1 for i in range(15)]


def _stuffable_bits(ident: int, data: bytes) -> list[int]:
    """SOF, id, RTR, IDE, r0, DLC, data, CRC: the part of a base frame that is stuffed."""
    bits = [0] + [(ident >> (10 - i)) & 1 for i in range(11)] + [0, 0, 0]
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    bits += [(byte >> (7 - i)) & 1 for byte in data for i in range(8)]
    return bits + _crc15(bits)


def _stuff_bits(bits: list[int]) -> int:
    count, run, last = 0, 0, -1
    for b in bits:
        run, last = (run + 1, b) if b == last else (1, b)
        if run == 5:  # the transmitter inserts the opposite bit, which starts a new run
            count, run, last = count + 1, 1, 1 - b
    return count


def _worst_found(dlc: int) -> int:
    """Most stuff bits over every id with data made of 4-bit runs (the costly pattern)."""
    mask = (1 << 8 * dlc) - 1
    patterns = set()
    for shift in range(8):
        v = ((0x0F0F0F0F0F0F0F0F0F << shift) >> 8) & mask
        patterns |= {v, ~v & mask}
    return max(_stuff_bits(_stuffable_bits(ident, v.to_bytes(dlc, "big")))
               for ident in range(2048) for v in patterns)


@pytest.mark.parametrize("dlc", range(9))
def test_frame_bits_formulas(dlc: int) -> None:
    assert frame_bits(dlc, stuffing=False) == 47 + 8 * dlc
    assert frame_bits(dlc) == 55 + 10 * dlc  # the usual closed form of the worst case
    assert frame_bits(dlc, extended=True, stuffing=False) == 67 + 8 * dlc
    assert len(_stuffable_bits(0x511, bytes(dlc))) + 13 == frame_bits(dlc, stuffing=False)


def test_frame_bits_bounds_real_stuffing_and_tindell_does_not() -> None:
    for dlc in (7, 8):
        found = _worst_found(dlc)
        stuffed = frame_bits(dlc) - frame_bits(dlc, stuffing=False)
        assert found <= stuffed
        assert found > (34 + 8 * dlc) // 5  # the older floor(n/5) bound is exceeded
    assert frame_bits(8) == 135 and frame_bits(8, stuffing=False) == 111


def test_frame_bits_rejects_fd_lengths() -> None:
    with pytest.raises(ValueError):
        frame_bits(9)


def test_max_loop_rate() -> None:
    assert max_loop_rate(2, 8) == pytest.approx(1e6 / 270)  # ≈ 3.7 kHz
    assert round(max_loop_rate(2, 8)) == 3704
    assert max_loop_rate(2, 8, load=0.5) == pytest.approx(max_loop_rate(2, 8) / 2)
    assert max_loop_rate(2, 8, bitrate=500_000) == pytest.approx(500_000 / 270)
    assert max_loop_rate(2, 8, stuffing=False) == pytest.approx(1e6 / 222)
    for bad in ({"frames_per_cycle": 0}, {"load": 0}, {"load": 1.5}):
        with pytest.raises(ValueError):
            max_loop_rate(**{"frames_per_cycle": 2, **bad})


def test_bus_load_report() -> None:
    report = bus_load({0x391: (4, 1000.0), 0x511: (8, 1000.0)})
    assert [r.frame_id for r in report.rows] == [0x391, 0x511]
    assert [r.name for r in report.rows] == ["CURRENT_COMMAND_1", "DRIVE_FEEDBACK_1"]
    assert report.load == pytest.approx((135 + 95) * 1000 / 1e6)
    assert report.load_unstuffed == pytest.approx((111 + 79) * 1000 / 1e6)
    assert report.frames_per_s == 2000
    assert report.warning(0.7) is None
    warning = report.warning(0.2)
    assert warning is not None and "23%" in warning and "\n" not in warning
    text = report.format()
    assert "0x511" in text and "DRIVE_FEEDBACK_1" in text and "23.00%" in text
    assert bus_load({0x511: (8, 1000.0)}, bitrate=125_000).load == pytest.approx(1.08)


def test_loop_schedule_takes_dlcs_from_the_dbc() -> None:
    sched = loop_schedule([1, 2], 1000.0, status_hz=50.0, sync=True)
    assert sched[0x511] == (8, 1000.0) and sched[0x392] == (5, 1000.0)
    assert sched[0x291] == (6, 50.0) and sched[0x080] == (1, 1000.0)  # status: TPDO2 of 0x11
    assert sched[0x781] == (1, 1.0) and sched[0x712] == (1, 1.0)
    assert len(sched) == 1 + 2 * 5
    one_valve = bus_load(loop_schedule([1], 3000.0, heartbeat_hz=0))
    # feedback 8 bytes, command 5 (16-bit tick): 135 + 105 bits, 72 %: fits at 3 kHz
    assert one_valve.load == pytest.approx(3000 * (135 + 105) / 1e6)
    four = bus_load(loop_schedule([1, 2, 3, 4], 3000.0))
    assert four.warning() is not None  # four valves at 3 kHz do not fit on one 1 Mbit/s bus


def test_schedule_from_frames() -> None:
    msgs = [can.Message(timestamp=k * 1e-3, arbitration_id=0x511, data=bytes(8),
                        is_extended_id=False) for k in range(11)]
    msgs += [can.Message(timestamp=k * 2e-3, arbitration_id=0x391, data=bytes(4),
                         is_extended_id=False) for k in range(6)]
    msgs.sort(key=lambda m: m.timestamp)
    sched = schedule_from_frames(msgs)
    assert sched[0x511] == (8, pytest.approx(1000.0)) and sched[0x391] == (4, pytest.approx(500))
    assert schedule_from_frames(msgs, duration_s=1.0)[0x511] == (8, 11.0)
    with pytest.raises(ValueError, match="duration_s"):
        schedule_from_frames(msgs[:1])
    assert bus_load(sched).load == pytest.approx((1000 * 135 + 500 * 95) / 1e6)


def test_an_overloaded_loop_names_the_rate_that_fits_and_whether_this_bus_has_bit_time():
    """The paper's two valves at 3 kHz load a 1 Mbit/s bus 146 %: on a real adapter that is a
    warning, on a bus with no bit time (virtual, udp_multicast, vcan) a note about a real one;
    either names the loop rate that fits, and that rate does fit (the next 10 % does not)."""
    import re

    from lvvactl.hil import assemble
    from lvvactl.hil.bus import BusSettings
    from lvvactl.hil.scenario import load_scenario

    setups = assemble.setups_for(load_scenario("leg-10hz"))
    lines = {b: assemble.budget_warning(setups, bus=BusSettings.parse(b))[1]
             for b in ("virtual", "udp_multicast:239.74.163.9", "socketcan:vcan0",
                       "socketcan:can0")}
    assert all(lines[b].startswith("note: ") for b in list(lines)[:3]), lines
    assert lines["socketcan:can0"].startswith("warning: bus load 146%"), lines
    fits = {float(re.search(r"fits up to (\d+) Hz", t).group(1)) for t in lines.values()}
    assert len(fits) == 1
    (hz,) = fits
    nodes = [s.valve.node for s in setups]
    load = [bus_load(loop_schedule(nodes, r, status_hz=r / assemble.STATUS_EVERY)).load
            for r in (hz, 1.1 * hz)]
    assert load[0] <= 0.7 < load[1], load
    one = assemble.setups_for(load_scenario("exhaust-1khz"))  # one valve at 1 kHz: no line
    assert assemble.budget_warning(one, bus=BusSettings.parse("socketcan:can0"))[1] is None
