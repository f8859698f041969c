"""Open the harness's python-can bus from one settings string.

`interface[:channel][,key=value...]`, e.g. `virtual` (in-process, channel "lvva"),
`udp_multicast:239.74.163.2` (several processes on one host, no kernel CAN), `socketcan:vcan0`,
`pcan:PCAN_USBBUS1,bitrate=500000`. Any python-can interface name passes through; option values
are read as int, float or true/false where they look like one. The interface must be one
python-can knows, and for the software interfaces every option one the interface takes
(a misspelt option is refused with the closest name, not silently ignored).

Notes per interface:
- virtual: buses with the same channel in one process see each other's frames, not their own.
- udp_multicast: every bus also receives the frames it sent (filter by id). The default group is
  IPv4 because the IPv6 default delivers nothing on lo. It is opened with CAN FD on, though
  the LVVA bus is classic, so that an FD frame reaches the node and is counted (with fd off
  the interface drops it unseen). The group must route via loopback
  (`tools/netns-run.sh` arranges it) unless `allow_network=true`: frames then go onto the LAN.
- socketcan: needs a kernel with CAN; `tools/setup-vcan.sh` makes vcan0, `tools/vcan-qemu.sh`
  runs the tests in a VM when this kernel has no CAN.
- a hardware adapter gets the bitrate the user gives (`-b`, `bitrate=`, or python-can's own
  configuration), never one forced: the drive bus runs at 1 Mbit/s (`DRIVE_BITRATE`), which an
  adapter configured elsewhere already has (forcing it overrode the user's configuration).
- udp_multicast and socketcan sockets get a receive buffer of `RECEIVE_BUFFER_BYTES` (as
  root past net.core.rmem_max, else as far as it allows): the kernel's default holds 256
  frames on lo, about 100
  lockstep ticks, which a node the scheduler holds for 25 ms overflows; the frames it drops
  are lost to that node for good (a lockstep clock then jumps).
- udp_multicast datagrams are checked before python-can makes a `can.Message` of them
  (`GuardedUdpMulticastBus`): python-can 4.6 hands the msgpack'd `data` to `bytearray()`, so a
  datagram whose `data` is an integer made it allocate (and zero) that many bytes, ~1.25 s of
  CPU for 2**27, before the frame was refused. A datagram whose fields are not those python-can
  sends (data as bytes of at most 64, ids and flags of their types) is refused as it arrives:
  `can.CanOperationError`, which the node's receiver counts `undecodable`.
"""

from __future__ import annotations

import difflib
import queue
import socket
import struct
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import msgpack
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.virtual import VirtualBus

from lvvactl.errors import ConfigError
from lvvactl.own_time import stamp

DEFAULT_CHANNELS: dict[str, str] = {"virtual": "lvva", "udp_multicast": "239.74.163.2",
                                    "socketcan": "vcan0"}
SOFTWARE_INTERFACES = frozenset({"virtual", "udp_multicast", "socketcan"})
# What each takes (its __init__'s named options, python-can 4.x), and ours: allow_network.
OPTIONS: dict[str, frozenset[str]] = {
    "virtual": frozenset({"receive_own_messages", "rx_queue_size", "preserve_timestamps",
                          "protocol", "can_filters"}),
    "udp_multicast": frozenset({"port", "hop_limit", "fd", "can_filters", "allow_network"}),
    "socketcan": frozenset({"receive_own_messages", "local_loopback", "fd", "can_filters",
                            "ignore_rx_error_frames"}),
}
DRIVE_BITRATE = 1_000_000  # the LVVA drive bus (lvva-reference: CANopen at 1 Mbit/s)
NO_CAN_REASON = "kernel has no CAN (AF_CAN socket failed)"
_VCAN_REMEDY = "run sudo tools/setup-vcan.sh, or tools/vcan-qemu.sh to test in a VM"
RECEIVE_BUFFER_BYTES = 4 << 20  # ≈ 10 000 frames on lo (measured: 256 with the default)
SO_RCVBUFFORCE = 33  # Linux's asm-generic/socket.h; Python's socket module does not name it


# What python-can's udp_multicast sends for a frame (can/interfaces/udp_multicast/utils.py,
# pack_message): each field and the types it may have; anything else was not sent by it
_DATAGRAM_FIELDS: dict[str, tuple[type, ...]] = {
    "timestamp": (float, int), "arbitration_id": (int,), "is_extended_id": (bool,),
    "is_remote_frame": (bool,), "is_error_frame": (bool,), "channel": (str, int, type(None)),
    "dlc": (int,), "data": (bytes,), "is_fd": (bool,), "bitrate_switch": (bool,),
    "error_state_indicator": (bool,)}
MAX_DATA_BYTES = 64  # a CAN FD frame's most


def datagram_problem(fields: object) -> str | None:
    """Why an unpacked udp_multicast datagram is no frame python-can sent, or None. Checked
    before `can.Message(**fields)`, which would build `bytearray(data)` from whatever `data` is
    (an integer: that many bytes)."""
    if not isinstance(fields, dict):
        return f"a msgpack {type(fields).__name__}, not a frame's fields"
    for key, value in fields.items():
        kinds = _DATAGRAM_FIELDS.get(key) if isinstance(key, str) else None
        if kinds is None:
            return f"unknown field {key!r}"
        if not isinstance(value, kinds) or (bool not in kinds and isinstance(value, bool)):
            return f"{key} is a {type(value).__name__}"
    data = fields.get("data", b"")
    if len(data) > MAX_DATA_BYTES:
        return f"{len(data)} data bytes (at most {MAX_DATA_BYTES})"
    return None


class GuardedUdpMulticastBus(UdpMulticastBus):
    """python-can's udp_multicast bus whose receive checks each datagram's fields before it
    becomes a `can.Message` (see `datagram_problem`); a refused one raises
    `can.CanOperationError` as python-can's own unpacking does for a datagram it cannot read."""

    read_at: tuple[float, float, int] | None = None  # the last datagram's read (own_time.stamp)
    bug = None  # TEST ONLY (controller/deliberate_bug.py, where=receive)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        result = self._multicast.recv(timeout)
        if not result:
            return None, False
        # the wait ended here: what the read does from now on is the loop's own work (a
        # stall after the datagram came, inside the read, was counted as waiting: helper-33)
        self.read_at = stamp()
        if self.bug is not None:
            self.bug.strike()
        data, _, timestamp = result
        try:
            fields = msgpack.unpackb(data, raw=False)
        except Exception as exc:  # msgpack's own: truncated, extra data, too deep, ...
            raise can.CanOperationError("could not unpack received message") from exc
        problem = datagram_problem(fields)
        if problem is not None:
            raise can.CanOperationError(f"datagram refused: {problem}")
        fields["timestamp"] = timestamp
        try:
            msg = can.Message(check=True, **fields)
        except Exception as exc:  # python-can's own checks: dlc, id range, ...
            raise can.CanOperationError("could not unpack received message") from exc
        if self.protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            return None, False
        return msg, False


class CopyingVirtualBus(VirtualBus):
    """python-can's virtual bus whose send copies the frame for each listener field by field
    (`can.Message(...)`, a fresh bytearray of data) instead of `copy.deepcopy`: the same frames,
    stamps and flags, a sixth of the cost (1.4 against 8.7 µs a copy here; deepcopy was a
    fifth of a lockstep tick over the bus, issue 24)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = can.Message(
                timestamp=timestamp, arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame, channel=self.channel_id, dlc=msg.dlc,
                data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=bus_queue is not self.queue,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


def has_bit_time(bus: BusSettings) -> bool:
    """Whether frames on this bus take wire time: not python-can's `virtual`, not
    `udp_multicast`, not a SocketCAN vcan (a real adapter's bit rate is the budget's)."""
    if bus.interface in ("virtual", "udp_multicast"):
        return False
    return not (bus.interface == "socketcan" and str(bus.channel).startswith("vcan"))


class BusUnavailableError(ConfigError):
    """The bus named by the settings cannot be opened on this machine."""


def _value(text: str) -> Any:
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class BusSettings:
    """Which python-can bus to open: interface, channel and extra keyword options."""

    interface: str = "virtual"
    channel: str | int | None = "lvva"
    options: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> BusSettings:
        """Parse `interface[:channel][,key=value...]`; raises ConfigError on a bad string."""
        head, *opts = [part.strip() for part in text.strip().split(",")]
        interface, _, channel_text = head.partition(":")  # IPv6 groups keep their colons
        if not interface or not interface.replace("_", "").isalnum():
            raise ConfigError(f"bus {text!r}", "expected interface[:channel][,key=value...]")
        options: dict[str, Any] = {}
        for opt in opts:
            key, eq, val = opt.partition("=")
            if not eq or not key.strip().isidentifier():
                raise ConfigError(f"bus {text!r}", f"option {opt!r} is not key=value")
            options[key.strip()] = _value(val.strip())
        channel: str | int | None = channel_text or DEFAULT_CHANNELS.get(interface)
        if isinstance(channel, str) and channel.isdigit():
            channel = int(channel)  # numbered adapters (kvaser:0) want an int
        _check_names(text, interface, options)
        _check_values(text, options)
        if interface == "udp_multicast":
            _check_group(text, channel)
        return cls(interface, channel, options)

    @classmethod
    def of(cls, interface: str, channel: str | int | None = None,
           options: Mapping[str, Any] | None = None) -> BusSettings:
        """From its parts (python-can's `-i/-c/-b`, or its configuration), checked as
        `parse` checks a string; raises ConfigError."""
        head = interface if channel in (None, "") else f"{interface}:{channel}"
        opts = "".join(f",{k}={str(v).lower() if isinstance(v, bool) else v}"
                       for k, v in (options or {}).items())
        return cls.parse(head + opts)

    def __str__(self) -> str:
        head = self.interface if self.channel is None else f"{self.interface}:{self.channel}"
        opts = "".join(f",{k}={str(v).lower() if isinstance(v, bool) else v}"
                       for k, v in self.options.items())
        return head + opts

    def bus_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for `can.Bus`, with this module's defaults filled in."""
        kwargs: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.interface == "udp_multicast":
            kwargs["fd"] = True  # so an FD frame arrives, to be counted (see above)
        kwargs.update(self.options)
        kwargs.pop("allow_network", None)
        return kwargs


def _check_names(text: str, interface: str, options: Mapping[str, Any]) -> None:
    from can.interfaces import BACKENDS

    where = f"bus {text!r}"
    if interface not in BACKENDS:
        close = difflib.get_close_matches(interface, list(BACKENDS), 1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise ConfigError(where, f"python-can has no interface {interface!r}{hint}")
    known = OPTIONS.get(interface)
    for key in options:
        if known is not None and key not in known:
            close = difflib.get_close_matches(key, sorted(known), 1)
            hint = f"did you mean {close[0]}?" if close else "it takes " + ", ".join(
                sorted(known))
            raise ConfigError(where, f"{interface} has no option {key!r}; {hint}")


# The options a bus string may give a value for, with the range each holds and why (what is
# not here passes to python-can as typed, but never a non-finite number).
OPTION_RANGES: dict[str, tuple[int, int, str]] = {  # whole numbers lo..hi
    "port": (1, 65535, "a UDP port (0 is 'any', which two nodes cannot share)"),
    "hop_limit": (0, 255, "the IP TTL / IPv6 hop limit, 8 bits (0: this host only)"),
    "rx_queue_size": (0, 10_000_000, "frames (0: unbounded, python-can's default)"),
    "bitrate": (5_000, 1_000_000, "classic CAN, ISO 11898: up to 1 Mbit/s"),
    "data_bitrate": (5_000, 8_000_000, "CAN FD's data phase: up to 8 Mbit/s"),
}
BOOL_OPTIONS = frozenset({"receive_own_messages", "preserve_timestamps", "fd", "local_loopback",
                          "ignore_rx_error_frames", "allow_network"})


def _check_group(text: str, channel: object) -> None:
    """udp_multicast's channel is a multicast group address (IPv4 224.0.0.0/4 or IPv6
    ff00::/8): anything else passed --check and failed only when the run opened the bus."""
    import ipaddress

    try:
        group = ipaddress.ip_address(str(channel))
    except ValueError:
        raise ConfigError(f"bus {text!r}", f"{channel!r} is not an IP address; give a "
                          "multicast group such as 239.74.163.2") from None
    if not group.is_multicast:
        raise ConfigError(f"bus {text!r}", f"{group} is not a multicast group (IPv4 "
                          "224.0.0.0-239.255.255.255 or IPv6 ff00::/8)")


def _check_values(text: str, options: Mapping[str, Any]) -> None:
    import math

    where = f"bus {text!r}"
    for key, value in options.items():
        if key == "can_filters":
            raise ConfigError(where, "can_filters takes a list of filters, which a bus string "
                              "cannot carry")
        if key in BOOL_OPTIONS and not isinstance(value, bool):
            raise ConfigError(where, f"{key}={value} must be true or false")
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(where, f"{key}={value} is not a finite number")
        if key in OPTION_RANGES:
            lo, hi, why = OPTION_RANGES[key]
            whole = isinstance(value, int | float) and not isinstance(value, bool) and \
                value == int(value)  # 2e6 is a whole number
            if not whole or not lo <= value <= hi:
                raise ConfigError(where, f"{key}={value} must be a whole number {lo}-{hi} "
                                  f"({why})")


def socketcan_problem(channel: str = "vcan0") -> str | None:
    """Why `socketcan:<channel>` cannot open here, or None if it can."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError):
        return NO_CAN_REASON
    try:
        socket.if_nametoindex(channel)
    except OSError:
        return f"no network interface {channel}"
    return None


def route_device(group: str, route_file: str | Path = "/proc/net/route") -> str | None:
    """Network device the kernel's main IPv4 table routes `group` through, or None.

    Reads /proc/net/route (longest prefix, then lowest metric); nothing is sent. IPv6 groups
    and systems without that file give None.
    """
    try:
        addr = struct.unpack("=I", socket.inet_aton(group))[0]  # host order, like the file
        rows = Path(route_file).read_text().splitlines()[1:]
    except OSError:
        return None
    best: tuple[int, int, str] | None = None
    for row in rows:
        iface, dest, _gw, flags, _ref, _use, metric, mask = row.split()[:8]
        up = int(flags, 16) & 0x1
        if up and addr & int(mask, 16) == int(dest, 16):
            key = (bin(int(mask, 16)).count("1"), -int(metric), iface)
            best = max(best, key) if best else key
    return best[2] if best else None


def multicast_on_loopback(group: str = DEFAULT_CHANNELS["udp_multicast"]) -> bool:
    """True if frames sent to `group` stay on this host (as inside tools/netns-run.sh)."""
    return route_device(group) == "lo"


CONFIG_SOURCES = ("CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE / CAN_CONFIG, or a python-can "
                  "config file: ~/can.conf, /etc/can.conf, ~/.can, ~/.canrc")


def from_python_can_config(context: str | None = None) -> tuple[BusSettings, list[str]] | None:
    """The bus python-can's own configuration names (`can.util.load_config`: the environment,
    then its config files), or None when it names none; with the keys left out (a software
    interface takes none of a hardware adapter's, such as bitrate). Raises ConfigError when the
    configuration names a bus that is no bus."""
    try:
        cfg = dict(can.util.load_config(context=context))
    except can.CanInterfaceNotImplementedError as exc:
        if '"None"' in str(exc):  # python-can's way of saying no interface is configured
            return None
        raise ConfigError("python-can configuration", f"{exc} ({CONFIG_SOURCES})") from None
    except Exception as exc:  # a config file python-can cannot read
        raise ConfigError("python-can configuration", f"{type(exc).__name__}: {exc}") from None
    interface = str(cfg.pop("interface"))
    channel = cfg.pop("channel", None)
    known = OPTIONS.get(interface)
    dropped = sorted(k for k in cfg if known is not None and k not in known)
    options = {k: v for k, v in cfg.items() if k not in dropped and v is not None}
    try:
        return BusSettings.of(interface, channel, options), dropped
    except ConfigError as exc:
        raise ConfigError("python-can configuration", f"{exc.reason} ({CONFIG_SOURCES})") \
            from None


def open_bus(settings: BusSettings | str = "virtual") -> can.BusABC:
    """Open the bus; raises BusUnavailableError with a remedy when it cannot be had here."""
    if isinstance(settings, str):
        settings = BusSettings.parse(settings)
    where = f"bus {settings}"
    if settings.interface == "socketcan":
        problem = socketcan_problem(str(settings.channel))
        if problem:
            raise BusUnavailableError(where, f"{problem}; {_VCAN_REMEDY}")
    if settings.interface == "udp_multicast" and not settings.options.get("allow_network"):
        group = str(settings.channel)
        if not multicast_on_loopback(group):
            device = route_device(group)
            route = f"routes via {device}" if device else "has no known IPv4 route"
            raise BusUnavailableError(
                where, f"group {group} {route}, not lo; run under tools/netns-run.sh or add "
                "allow_network=true to send onto the network")
    try:
        kwargs = settings.bus_kwargs()
        interface = kwargs.pop("interface")
        if interface == "udp_multicast":
            bus = GuardedUdpMulticastBus(**kwargs)
        elif interface == "virtual":
            bus = CopyingVirtualBus(**kwargs)
        else:
            bus = can.Bus(**settings.bus_kwargs())
    except Exception as exc:  # an adapter's driver may raise anything when it is missing
        raise BusUnavailableError(where, f"{type(exc).__name__}: {exc}") from exc
    sock = bus_socket(bus)
    if sock is not None:
        enlarge_receive_buffer(sock)
    return bus


def enlarge_receive_buffer(sock: socket.socket, size: int = RECEIVE_BUFFER_BYTES) -> int:
    """Give the socket a `size` receive buffer: past net.core.rmem_max where the process may
    (root or CAP_NET_ADMIN: SO_RCVBUFFORCE; a kernel's default rmem_max, 208 KiB, held 555 CAN
    frames in the VM), else as far as rmem_max allows. Returns the size the kernel granted."""
    try:
        if not sys.platform.startswith("linux"):
            raise PermissionError
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, size)
    except PermissionError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def bus_socket(bus: can.BusABC) -> socket.socket | None:
    """The kernel socket under a udp_multicast or socketcan bus (python-can 4.x keeps it in
    `_multicast._socket` and `socket`), or None for any other interface."""
    inner = getattr(getattr(bus, "_multicast", None), "_socket", None) or getattr(
        bus, "socket", None)
    return inner if isinstance(inner, socket.socket) else None
