"""Bus settings and real buses: virtual, udp_multicast (in a netns), socketcan vcan0 (in a VM).

udp_multicast tests run only where the group routes via lo (`tools/netns-run.sh python -m
pytest tests/test_bus.py`); vcan tests only where the kernel has CAN (`tools/vcan-qemu.sh`).
"""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import cantools
import pytest

from lvvactl.errors import ConfigError
from lvvactl.hil.bus import (
    NO_CAN_REASON,
    RECEIVE_BUFFER_BYTES,
    BusSettings,
    BusUnavailableError,
    bus_socket,
    multicast_on_loopback,
    open_bus,
    route_device,
    socketcan_problem,
)
from lvvactl.protocol import frames
from lvvactl.protocol.sequence import SequenceTracker

DBC = Path(frames.__file__).with_name("lvva.dbc")
GROUP = "239.74.163.2"
ROUTE = route_device(GROUP)
needs_multicast = pytest.mark.skipif(
    not multicast_on_loopback(GROUP),
    reason=f"multicast to {GROUP} routes via {ROUTE}, not lo: run under tools/netns-run.sh")
VCAN_PROBLEM = socketcan_problem("vcan0")


@pytest.mark.parametrize(("text", "interface", "channel", "options"), [
    ("virtual", "virtual", "lvva", {}),
    ("virtual:bench", "virtual", "bench", {}),
    ("udp_multicast", "udp_multicast", GROUP, {}),
    ("udp_multicast:239.1.2.3,hop_limit=2", "udp_multicast", "239.1.2.3", {"hop_limit": 2}),
    ("udp_multicast:ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", "udp_multicast",
     "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", {}),
    ("socketcan", "socketcan", "vcan0", {}),
    ("socketcan:can1", "socketcan", "can1", {}),
    ("pcan:PCAN_USBBUS1, bitrate=500000, fd=false", "pcan", "PCAN_USBBUS1",
     {"bitrate": 500000, "fd": False}),
    ("kvaser:0,data_bitrate=2e6,name=x", "kvaser", 0, {"data_bitrate": 2e6, "name": "x"}),
    ("slcan", "slcan", None, {}),
])
def test_parse_settings(text: str, interface: str, channel, options: dict) -> None:
    got = BusSettings.parse(text)
    assert (got.interface, got.channel, dict(got.options)) == (interface, channel, options)
    assert BusSettings.parse(str(got)) == got


@pytest.mark.parametrize("text", ["", ":vcan0", "virtual,bitrate", "virtual,1x=2", "vir tual"])
def test_bad_settings_are_a_config_error(text: str) -> None:
    with pytest.raises(ConfigError, match="interface|key=value"):
        BusSettings.parse(text)


def test_bus_kwargs_defaults() -> None:
    # no bitrate forced on an adapter (it overrode the user's own configuration: issue 20)
    assert "bitrate" not in BusSettings.parse("pcan:PCAN_USBBUS1").bus_kwargs()
    assert BusSettings.parse("pcan:PCAN_USBBUS1,bitrate=500000").bus_kwargs()["bitrate"] == 500000
    assert "bitrate" not in BusSettings.parse("virtual").bus_kwargs()
    udp = BusSettings.parse("udp_multicast,allow_network=true").bus_kwargs()
    # fd on, so that an FD frame reaches the node and is counted (off, the interface drops it)
    assert udp["fd"] is True and "allow_network" not in udp


def test_route_device_reads_the_routing_table(tmp_path: Path) -> None:
    head = "Iface\tDestination\tGateway\tFlags\tRefCnt\tUse\tMetric\tMask\tMTU\tWindow\tIRTT\n"
    host = tmp_path / "host"
    host.write_text(head + "eth0\t00000000\t010200C0\t0003\t0\t0\t0\t00000000\t0\t0\t0\n"
                    "eth0\t000200C0\t00000000\t0001\t0\t0\t0\t00FFFFFF\t0\t0\t0\n")
    netns = tmp_path / "netns"
    netns.write_text(head + "lo\t000000E0\t00000000\t0001\t0\t0\t0\t000000F0\t0\t0\t0\n")
    both = tmp_path / "both"
    both.write_text(host.read_text() + netns.read_text().split("\n", 1)[1])
    assert route_device(GROUP, host) == "eth0"
    assert route_device(GROUP, netns) == "lo"
    assert route_device(GROUP, both) == "lo"  # /4 beats the default route
    assert route_device("192.0.2.9", both) == "eth0"
    assert route_device("10.0.0.1", netns) is None
    assert route_device("ff15::1", netns) is None


def test_virtual_bus_carries_lvva_frames_to_every_other_bus() -> None:
    settings = BusSettings.parse(f"virtual:test-{uuid.uuid4().hex}")  # no state shared
    with open_bus(settings) as a, open_bus(settings) as b, open_bus(settings) as c:
        sent = frames.encode_feedback(1, 41, -1234, 3.217, frames.DriveStatus.ENABLED)
        a.send(sent)
        for bus in (b, c):
            got = bus.recv(1.0)
            assert got is not None and got.arbitration_id == 0x511
            plain = cantools.database.load_file(DBC).decode_message(got.arbitration_id, got.data)
            assert plain["seq"] == 41 and plain["encoder_counts"] == -1234
            assert plain["current_measured"] == 3.217 and plain["status_enabled"] == 1
        assert a.recv(0.05) is None  # a virtual bus does not hear itself


def test_socketcan_without_kernel_can_says_what_to_do() -> None:
    if VCAN_PROBLEM != NO_CAN_REASON:
        pytest.skip(f"this kernel has CAN ({VCAN_PROBLEM or 'vcan0 exists'})")
    with pytest.raises(BusUnavailableError) as err:
        open_bus("socketcan:vcan0")
    text = str(err.value)
    assert "kernel has no CAN" in text and "tools/setup-vcan.sh" in text
    assert "tools/vcan-qemu.sh" in text and "\n" not in text


@pytest.mark.host_network
def test_udp_multicast_refuses_a_group_that_leaves_the_host() -> None:
    if multicast_on_loopback(GROUP):
        pytest.skip("the group routes via lo here (netns or VM)")
    with pytest.raises(BusUnavailableError, match="netns-run.sh"):
        open_bus(f"udp_multicast:{GROUP}")


@needs_multicast
def test_udp_multicast_in_process_hears_itself_too() -> None:
    with open_bus("udp_multicast") as a, open_bus("udp_multicast") as b:
        a.send(frames.encode_command(2, 7, -0.5, enable=True))
        for bus in (b, a):  # each udp_multicast bus also receives its own frames
            got = bus.recv(2.0)
            assert got is not None
            assert frames.decode(got).signals["current_command"] == -0.5


BACKLOG = 3000  # frames sent to a reader that does not read: the kernel's default keeps 256


def _held_while_not_reading(settings: str) -> int:
    """How many of BACKLOG frames a bus that reads nothing meanwhile gets afterwards (a node
    the scheduler held): each one, with the receive buffer open_bus gives it."""
    with open_bus(settings) as reader, open_bus(settings) as sender:
        granted = bus_socket(reader).getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        if granted < RECEIVE_BUFFER_BYTES:  # not root, and net.core.rmem_max below it
            pytest.skip(f"the kernel granted a {granted} B receive buffer (not root; raise "
                        f"net.core.rmem_max to {RECEIVE_BUFFER_BYTES} or run as root)")
        for k in range(BACKLOG):
            sender.send(frames.encode_feedback(2, k, k, 0.0))
        got = 0
        while (msg := reader.recv(0.5)) is not None:
            got += msg.arbitration_id == 0x512
    return got


@needs_multicast
def test_udp_multicast_holds_a_backlog_for_a_node_that_was_held() -> None:
    assert _held_while_not_reading("udp_multicast") == BACKLOG


@pytest.mark.vcan
@pytest.mark.skipif(VCAN_PROBLEM is not None, reason=str(VCAN_PROBLEM))
def test_vcan0_holds_a_backlog_for_a_node_that_was_held() -> None:
    assert _held_while_not_reading("socketcan:vcan0") == BACKLOG


ECHO = textwrap.dedent("""
    import sys
    from lvvactl.hil.bus import open_bus
    from lvvactl.protocol import frames
    bus = open_bus(sys.argv[1])
    print("ready", flush=True)
    answered = 0
    while answered < int(sys.argv[2]):
        msg = bus.recv(5.0)
        if msg is None:
            sys.exit("echo: no feedback for 5 s")
        got = frames.decode(msg)
        if isinstance(got, frames.Rejected) or got.kind != frames.FrameKind.FEEDBACK:
            continue  # our own commands come back too
        sig = got.signals
        bus.send(frames.encode_command(got.node, sig["seq"], sig["current_measured"] / 2, True))
        answered += 1
    bus.shutdown()
""")


def _exchange(settings: str, n: int) -> None:
    """Feedback/command lockstep with an echo process: every command answers its feedback."""
    proc = subprocess.Popen([sys.executable, "-c", ECHO, settings, str(n)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        tracker = SequenceTracker(modulo=frames.TICK_MODULO)
        with open_bus(settings) as bus:
            for k in range(n):
                bus.send(frames.encode_feedback(2, k, k, 0.002 * k))
                while True:
                    msg = bus.recv(5.0)
                    assert msg is not None, f"no command for feedback {k}"
                    got = frames.decode(msg)
                    if got.kind == frames.FrameKind.COMMAND:
                        break
                assert got.node == 2 and tracker.classify(got.signals["seq"]).fresh
                assert got.signals["current_command"] == frames.quantize_current(0.001 * k)
        assert proc.wait(10) == 0
        assert (tracker.ok, tracker.missing, tracker.stale, tracker.repeated) == (n, 0, 0, 0)
    finally:
        proc.kill()


@needs_multicast
def test_udp_multicast_exchange_between_processes() -> None:
    _exchange("udp_multicast", 300)


@pytest.mark.vcan
@pytest.mark.skipif(VCAN_PROBLEM is not None, reason=str(VCAN_PROBLEM))
def test_vcan0_two_buses_send_and_receive() -> None:
    with open_bus("socketcan:vcan0") as a, open_bus("socketcan:vcan0") as b:
        sent = [frames.encode_trigger(1, k, frames.TriggerAction.OPEN, 5.5e-3, 9.12e-3, 0.02, k)
                for k in range(50)]
        for msg in sent:
            a.send(msg)
        db = cantools.database.load_file(DBC)
        for k, msg in enumerate(sent):
            got = b.recv(2.0)
            assert got is not None and got.arbitration_id == msg.arbitration_id == 0x311
            assert bytes(got.data) == bytes(msg.data) and got.channel == "vcan0"
            plain = db.decode_message(got.arbitration_id, got.data, decode_choices=False)
            assert plain["seq"] == k and plain["action"] == 1 and plain["valve"] == 1
        assert a.recv(0.05) is None  # socketcan does not loop back to the sender by default


@pytest.mark.vcan
@pytest.mark.skipif(VCAN_PROBLEM is not None, reason=str(VCAN_PROBLEM))
def test_vcan0_exchange_between_processes() -> None:
    _exchange("socketcan:vcan0", 100)


def test_the_virtual_bus_hands_each_listener_the_frame_python_cans_own_would():
    """`CopyingVirtualBus` copies field by field instead of deepcopy (issue 24: deepcopy was
    a fifth of a lockstep tick): every field python-can's own virtual bus delivers is the
    same, each listener gets its own data (a change to one reaches no other, nor the
    sender's), and a sender does not hear itself unless asked."""
    import can
    from can.interfaces.virtual import VirtualBus

    from lvvactl.hil.bus import CopyingVirtualBus, open_bus

    fields = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "dlc",
              "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator", "channel")
    frames = [can.Message(arbitration_id=0x512, data=bytes(range(8)), is_extended_id=False),
              can.Message(arbitration_id=0x1ABCDE, data=b"\x01", is_extended_id=True),
              can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=3,
                          is_extended_id=False),
              can.Message(arbitration_id=0x123, data=bytes(64), is_fd=True,
                          bitrate_switch=True, error_state_indicator=True,
                          is_extended_id=False)]
    got = {}
    for name, make in (("python-can", lambda ch: VirtualBus(channel=ch)),
                       ("ours", lambda ch: open_bus(f"virtual:{ch}"))):
        ch = f"copy-test-{name}"
        with make(ch) as tx, make(ch) as a, make(ch) as b:
            assert isinstance(a, CopyingVirtualBus) == (name == "ours")
            for m in frames:
                tx.send(m)
            ra, rb = [a.recv(1) for _ in frames], [b.recv(1) for _ in frames]
            assert tx.recv(0) is None
            ra[0].data[0] = 0xFF   # one listener's copy is its own
            assert rb[0].data[0] == 0 and frames[0].data[0] == 0
            got[name] = [{f: getattr(m, f) for f in fields if f != "channel"} for m in rb]
            assert all(m.channel == ch for m in rb)
    assert got["ours"] == got["python-can"]
