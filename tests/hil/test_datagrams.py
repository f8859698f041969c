"""A udp_multicast datagram never makes a node allocate what its sender asks (issue 18 item 8).

python-can 4.6 builds `can.Message(**fields)` from any msgpack'd dict, and a Message makes
`bytearray(data)` of its `data`: an integer 2**27 was 128 MiB, zeroed (≈ 1.25 s of CPU a
node, eight such datagrams ended a lockstep run; in real time the valve reached 9.6 mm).
lvvactl's udp_multicast bus (hil/bus.py) checks the fields before: such a datagram is counted
`undecodable` by every node, and nothing of its size is allocated."""

from __future__ import annotations

import socket
import tracemalloc

import msgpack
import pytest
from support import need_multicast

from lvvactl.hil.bus import datagram_problem, open_bus
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.receive import Receiver

GROUP, PORT = "239.74.163.2", 43113
GOOD = {"timestamp": 0.0, "arbitration_id": 0x512, "is_extended_id": False,
        "is_remote_frame": False, "is_error_frame": False, "channel": None, "dlc": 8,
        "data": bytes(8), "is_fd": False, "bitrate_switch": False,
        "error_state_indicator": False}


@pytest.mark.parametrize("fields, why", [
    (2**27, "a msgpack int"),
    ([1, 2], "a msgpack list"),
    ({**GOOD, "data": 2**27}, "data is a int"),
    ({**GOOD, "data": "x" * 8}, "data is a str"),
    ({**GOOD, "data": [0] * 8}, "data is a list"),
    ({**GOOD, "data": bytes(65)}, "65 data bytes"),
    ({**GOOD, "dlc": True}, "dlc is a bool"),
    ({**GOOD, "arbitration_id": 1.5}, "arbitration_id is a float"),
    ({**GOOD, "evil": 1}, "unknown field 'evil'"),
    ({**GOOD, 7: 1}, "unknown field 7"),
])
def test_fields_python_can_never_sends_are_refused(fields, why):
    assert why in datagram_problem(fields)


def test_the_fields_python_can_sends_pass():
    assert datagram_problem(GOOD) is None
    assert datagram_problem({**GOOD, "data": bytes(64), "is_fd": True, "dlc": 64}) is None


def test_an_integer_data_datagram_is_counted_and_allocates_nothing_of_its_size():
    need_multicast(GROUP)
    bomb = msgpack.packb({**GOOD, "data": 2**27}, use_bin_type=True)
    with open_bus(f"udp_multicast:{GROUP}") as bus:
        rx = Receiver(bus, FrameCounters())
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        try:
            for _ in range(8):  # eight ended a lockstep run
                sock.sendto(bomb, (GROUP, PORT))
            sock.sendto(msgpack.packb(GOOD, use_bin_type=True), (GROUP, PORT))
            tracemalloc.start()
            got = None
            for _ in range(200):
                got = rx.recv(0.01)
                if got is not None:
                    break
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        finally:
            sock.close()
    assert got is not None and got.arbitration_id == 0x512  # the good frame behind them
    assert rx.counters.undecodable == 8 and rx.counters.received == 8
    assert peak < 1 << 20, peak  # python-can alone: 128 MiB for each
