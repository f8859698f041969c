"""No frame kills a node, and every frame is counted once: fuzz through real `can.Bus`
interfaces, not `node.handle()` fed well-formed messages.

- property tests: whatever python-can's virtual bus carries (remote, error, extended, FD
  frames, any length, any id) reaches each node through its own bus connection;
- property tests: whatever bytes arrive as a udp_multicast datagram (msgpack'd frames python-
  can itself refuses, 11-bit ids above 0x7FF, 9 bytes on a classic frame, FD frames, bytes
  that are no msgpack at all) are decoded by the interface or counted undecodable;
- 100 000 frames per category (random, the DBC's ids with garbage, a replayed recording,
  a 0x000 flood) at the plant, the controller, the sequencer and the recorder at once.
Each node counts: received == accepted + ignored + rejected. Nodes run in real-time mode
here (count and drop); lockstep ends on a foreign frame instead (test_authenticity.py).
"""

from __future__ import annotations

import socket
import uuid
from collections.abc import Iterator
from contextlib import ExitStack

import can
import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import need_multicast

from lvvactl.hil import assemble
from lvvactl.hil.bus import open_bus
from lvvactl.hil.lockstep import run_over_bus
from lvvactl.hil.recorder import Recorder
from lvvactl.protocol import frames

GROUP = "239.74.163.2"
PORT = 43113  # python-can's udp_multicast default
KNOWN = sorted(frames.known_ids())


class Nodes:
    """Plant, controller, sequencer and recorder of leg-10hz, each on its own connection to
    one channel, in real-time mode; `send` goes through a fifth connection."""

    def __init__(self, stack: ExitStack, leg, settings: str, log) -> None:
        setups = assemble.setups_for(leg)
        buses = [stack.enter_context(open_bus(settings)) for _ in range(5)]
        self.tx = buses[0]
        self.plant = assemble.plant_node(buses[1], setups, 1000, lockstep=False)
        self.ctrl = assemble.controller_node(buses[2], setups, lockstep=False)
        self.seq = assemble.sequencer_node(buses[3], leg, setups, lockstep=False)
        self.rec = stack.enter_context(Recorder(buses[4], log))

    def poll(self, timeout: float = 0.0) -> None:
        self.plant.poll(timeout)
        self.ctrl.poll()
        self.seq.poll()
        self.rec.poll()

    def counters(self) -> dict:
        return {"plant": self.plant.counters, "controller": self.ctrl.counters,
                "sequencer": self.seq.counters, "recorder": self.rec.counters}

    def check(self, n: int | None = None) -> None:
        for name, c in self.counters().items():
            assert c.received == c.accepted + c.ignored + c.rejected, (name, c.as_dict())
            if n is not None:  # the fuzz, and what the other nodes sent in answer to it
                assert c.received >= n, (name, c.as_dict())
        r = self.rec
        assert r.counters.received == r.frames + r.unwritable + r.counters.undecodable
        for d in self.plant.drives.values():
            x = d.state[0][0]
            assert d.finite() and -1e-3 < x < d.setup.plant.mechanics.stop_position_m + 1e-3


def _frame(fid: int, data: bytes, ext: bool, remote: bool, error: bool, fd: bool) -> can.Message:
    return can.Message(arbitration_id=fid, data=b"" if remote else data, dlc=len(data),
                       is_extended_id=ext, is_remote_frame=remote, is_error_frame=error,
                       is_fd=fd, check=False)


FRAME = st.builds(
    _frame,
    fid=st.one_of(st.sampled_from(KNOWN), st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF)),
    data=st.binary(max_size=64), ext=st.booleans(), remote=st.booleans(),
    error=st.booleans(), fd=st.booleans())


def _totals(nodes: Nodes) -> dict[str, int]:
    return {name: c.received for name, c in nodes.counters().items()}


def test_any_frame_the_virtual_bus_carries_is_counted_once_by_every_node(leg, tmp_path):
    with ExitStack() as stack:
        nodes = Nodes(stack, leg, f"virtual:fuzz-{uuid.uuid4().hex[:8]}", tmp_path / "v.blf")

        @settings(max_examples=150, suppress_health_check=[HealthCheck.too_slow])
        @given(batch=st.lists(FRAME, min_size=1, max_size=40))
        def each(batch: list[can.Message]) -> None:
            before = _totals(nodes)
            for msg in batch:
                nodes.tx.send(msg)
            nodes.poll()
            nodes.check()
            assert all(n - before[k] == len(batch) for k, n in _totals(nodes).items())

        each()


# --- udp_multicast: the datagrams themselves -------------------------------------------------

def _packed(fields: dict) -> bytes:
    return msgpack.packb(fields, use_bin_type=True)


MESSAGE_FIELDS = st.fixed_dictionaries({
    "timestamp": st.floats(allow_nan=False), "arbitration_id": st.integers(-1, 2**32),
    "is_extended_id": st.booleans(), "is_remote_frame": st.booleans(),
    "is_error_frame": st.booleans(), "channel": st.none(), "dlc": st.integers(0, 70),
    "data": st.binary(max_size=70), "is_fd": st.booleans(), "bitrate_switch": st.booleans(),
    "error_state_indicator": st.booleans()})
DATAGRAM = st.one_of(
    st.binary(max_size=200),  # no msgpack at all, or truncated
    MESSAGE_FIELDS.map(_packed),  # a frame python-can may or may not accept
    st.dictionaries(st.text(max_size=8), st.integers(-2**63, 2**63 - 1),
                    max_size=4).map(_packed),  # no frame
    st.integers(-2**63, 2**63 - 1).map(msgpack.packb),
)


@pytest.fixture
def multicast():
    need_multicast(GROUP)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    yield sock
    sock.close()


def test_any_udp_datagram_is_decoded_or_counted_undecodable(leg, tmp_path, multicast):
    with ExitStack() as stack:
        nodes = Nodes(stack, leg, f"udp_multicast:{GROUP}", tmp_path / "udp.blf")

        @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
        @given(datagrams=st.lists(DATAGRAM, min_size=1, max_size=20))
        def each(datagrams: list[bytes]) -> None:
            before = _totals(nodes)
            for d in datagrams:
                multicast.sendto(d, (GROUP, PORT))
            for _ in range(50):  # until each node has seen every datagram
                nodes.poll(0.005)
                if all(n - before[k] >= len(datagrams) for k, n in _totals(nodes).items()):
                    break
            nodes.check()
            assert all(n - before[k] == len(datagrams) for k, n in _totals(nodes).items())

        each()


def test_the_frames_that_killed_every_node_are_counted(leg, tmp_path, multicast):
    """Issue 9's three: an undecodable datagram, an 11-bit id above 0x7FF, 9 data bytes on a
    classic frame; and an FD frame (dropped uncounted with fd off)."""
    good = {"timestamp": 0.0, "arbitration_id": 0x512, "is_extended_id": False,
            "is_remote_frame": False, "is_error_frame": False, "channel": None, "dlc": 8,
            "data": bytes(8), "is_fd": False, "bitrate_switch": False,
            "error_state_indicator": False}
    bad = [b"\x00garbage", _packed({**good, "arbitration_id": 0x900}),
           _packed({**good, "dlc": 9, "data": bytes(9)}),
           _packed({**good, "is_fd": True, "dlc": 12, "data": bytes(12)})]
    with ExitStack() as stack:
        nodes = Nodes(stack, leg, f"udp_multicast:{GROUP}", tmp_path / "bad.blf")
        for d in bad:
            multicast.sendto(d, (GROUP, PORT))
        for _ in range(50):
            nodes.poll(0.01)
            if nodes.plant.counters.received >= len(bad):
                break
        nodes.check(len(bad))
        for c in nodes.counters().values():
            assert c.undecodable == 3
        assert nodes.plant.counters.fd_frame == 1 and nodes.rec.frames == 1


# --- 100 000 frames a category ---------------------------------------------------------------

N = 100_000


def _random(rng: np.random.Generator) -> Iterator[can.Message]:
    for _ in range(N):
        ext = rng.random() < 0.1
        fid = int(rng.integers(0, 0x20000000 if ext else 0x800))
        fd = rng.random() < 0.05
        size = int(rng.choice([0, 1, 2, 5, 8, 12, 64])) if fd else int(rng.integers(0, 9))
        yield _frame(fid, rng.bytes(size), ext, rng.random() < 0.05, rng.random() < 0.02, fd)


def _garbage(rng: np.random.Generator) -> Iterator[can.Message]:
    ids = np.array(KNOWN)
    lengths = {m.frame_id: m.length for m in frames.database().messages}
    for _ in range(N):
        fid = int(rng.choice(ids))
        size = lengths[fid] if rng.random() < 0.8 else int(rng.integers(0, 9))
        yield can.Message(arbitration_id=fid, data=rng.bytes(size), is_extended_id=False)


def _replayed(rng: np.random.Generator, recording: list[can.Message]) -> Iterator[can.Message]:
    for k in range(N):
        m = recording[k % len(recording)]
        yield can.Message(arbitration_id=m.arbitration_id, data=m.data, is_extended_id=False)


def _nmt_flood(rng: np.random.Generator) -> Iterator[can.Message]:
    for k in range(N):  # CANopen NMT commands to all nodes (reset, stop, start)
        yield can.Message(arbitration_id=0x000, data=bytes([(0x01, 0x02, 0x80, 0x81,
                                                              0x82)[k % 5], 0]),
                          is_extended_id=False)


@pytest.fixture(scope="module")
def recording(leg, tmp_path_factory) -> list[can.Message]:
    """What crossed the bus in a lockstep run of the LEG (every kind of frame)."""
    import dataclasses

    log = tmp_path_factory.mktemp("rec") / "leg.blf"
    run_over_bus(dataclasses.replace(leg, duration_s=0.1), record=log)
    return list(can.LogReader(log))


@pytest.mark.parametrize("category", ["random", "garbage", "replayed", "nmt_flood"])
def test_a_hundred_thousand_frames_a_category_at_every_node(leg, tmp_path, recording, category):
    rng = np.random.default_rng(9)
    make = {"random": _random, "garbage": _garbage, "nmt_flood": _nmt_flood,
            "replayed": lambda r: _replayed(r, recording)}[category]
    with ExitStack() as stack:
        nodes = Nodes(stack, leg, f"virtual:flood-{uuid.uuid4().hex[:8]}",
                      tmp_path / f"{category}.log")
        for k, msg in enumerate(make(rng)):
            nodes.tx.send(msg)
            if k % 5000 == 4999:  # the loop goes on meanwhile: the plant's time advances
                nodes.poll()
                nodes.plant.advance()
        nodes.poll()
        nodes.check(N)
        c = nodes.counters()
        if category == "nmt_flood":
            assert all(x.unknown_id == N for x in c.values() if x is not nodes.rec.counters)
        if category == "replayed":  # replayed commands answer ticks long gone
            assert c["plant"].stale + c["plant"].repeated > 0
