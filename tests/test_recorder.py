"""Recorder: every format round-trips, sim-time stamps, clean files after SIGTERM/SIGINT; the
kernel's drop counter, files on disk while recording, cut files read as prefixes (the process
tests with a flood and kill -9 are in test_recorder_losses.py)."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from lvvactl.errors import ConfigError
from lvvactl.hil.bus import multicast_on_loopback, open_bus, socketcan_problem
from lvvactl.hil.log_writer import DEFAULT_SUFFIX, FLUSH_EVERY_FRAMES, FLUSH_EVERY_S
from lvvactl.hil.recorder import (
    DRAIN_LIMIT_S,
    IDS_COUNTED,
    READ_BATCH,
    DecodedLog,
    LogWriteError,
    Recorder,
)
from lvvactl.hil.socket_drops import socket_drops
from lvvactl.protocol import frames
from lvvactl.protocol.frames import FrameKind

GROUP = "239.74.163.2"


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    settings = f"virtual:rec-{uuid.uuid4().hex}"  # no bus state shared between tests
    with open_bus(settings) as tx, open_bus(settings) as rx:
        yield tx, rx


def _traffic(n: int) -> list[can.Message]:
    out = []
    for k in range(n):
        out.append(frames.encode_feedback(1, k, 10 * k, 0.001 * k))
        out.append(frames.encode_command(1, k, -0.002 * k, enable=True))
    return out


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".csv", ".trc", ".asc.gz"])
def test_every_format_round_trips_with_sim_time(buses, tmp_path: Path, suffix: str) -> None:
    tx, rx = buses
    path = tmp_path / f"run{suffix}"
    sim_k = [0]
    sent = _traffic(50)
    with Recorder(rx, path, clock=lambda: sim_k[0] / 3000) as rec:
        for k, msg in enumerate(sent):
            sim_k[0] = k
            tx.send(msg)
            assert rec.poll() == 1
    back = list(can.LogReader(path))
    assert len(back) == len(sent) == rec.frames
    for k, (a, b) in enumerate(zip(sent, back, strict=True)):
        assert (b.arbitration_id, bytes(b.data)) == (a.arbitration_id, bytes(a.data))
        assert b.timestamp == pytest.approx(k / 3000, abs=2e-6)  # sim time, not wall time


def test_a_channel_name_ending_in_digits_does_not_break_blf(tmp_path: Path) -> None:
    with open_bus("virtual:bench1234567") as tx, open_bus("virtual:bench1234567") as rx, \
            Recorder(rx, tmp_path / "digits.blf") as rec:
        tx.send(frames.encode_sync(3))
        assert rec.poll() == 1
    assert [bytes(m.data) for m in can.LogReader(tmp_path / "digits.blf")] == [b"\x03"]


def test_without_a_clock_frames_keep_wall_time(buses, tmp_path: Path) -> None:
    tx, rx = buses
    path = tmp_path / "wall.log"
    before = time.time()
    with Recorder(rx, path) as rec:
        for msg in _traffic(5):
            tx.send(msg)
        rec.poll()
    after = time.time()
    stamps = [m.timestamp for m in can.LogReader(path)]
    assert len(stamps) == 10 and all(before <= t <= after for t in stamps)


def test_stop_before_run_still_writes_what_was_queued(buses, tmp_path: Path) -> None:
    tx, rx = buses
    path = tmp_path / "drain.blf"
    with Recorder(rx, path) as rec:
        for msg in _traffic(100):
            tx.send(msg)
        rec.stop()  # as a signal handler would
        t0 = time.monotonic()
        assert rec.run() == 200
        assert time.monotonic() - t0 < 1.0
    assert len(list(can.LogReader(path))) == 200


def test_run_stops_at_its_deadline(buses, tmp_path: Path) -> None:
    _, rx = buses
    with Recorder(rx, tmp_path / "empty.log") as rec:
        t0 = time.monotonic()
        assert rec.run(duration_s=0.2, poll_s=0.05) == 0
        assert 0.15 < time.monotonic() - t0 < 1.0


def test_file_is_closed_when_the_block_raises(buses, tmp_path: Path) -> None:
    tx, rx = buses
    path = tmp_path / "crash.blf"
    with pytest.raises(RuntimeError), Recorder(rx, path) as rec:
        tx.send(frames.encode_sync(1))
        rec.poll()
        tx.send(frames.encode_sync(2))  # still queued: close() drains it
        raise RuntimeError("scenario failed")
    assert [bytes(m.data) for m in can.LogReader(path)] == [b"\x01", b"\x02"]


def test_unknown_suffix_is_a_config_error(buses, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nope"):
        Recorder(buses[1], tmp_path / "x.nope")


def test_decoded_log_counts_what_it_cannot_decode(tmp_path: Path, buses) -> None:
    path = tmp_path / "mixed.asc"
    junk = [can.Message(arbitration_id=0x123, data=bytes(2), is_extended_id=False),
            can.Message(arbitration_id=0x511, data=bytes(3), is_extended_id=False),
            can.Message(arbitration_id=0x781, data=bytes([9]), is_extended_id=False),
            can.Message(arbitration_id=0x511, data=bytes(8), is_extended_id=True)]
    with Recorder(buses[1], path) as rec:
        for msg in _traffic(3)[:3] + junk + _traffic(3)[3:]:
            rec.write(msg)
    log = DecodedLog(path)
    got = list(log)
    assert [d.kind for _, d in got] == [FrameKind.FEEDBACK, FrameKind.COMMAND] * 3
    assert [d.signals["seq"] for _, d in got] == [0, 0, 1, 1, 2, 2]
    assert log.total == 10 and log.undecodable == 4
    assert log.rejected == {"unknown_id": 1, "wrong_length": 1, "out_of_range": 1,
                            "extended_id": 1}


CHILD = textwrap.dedent("""
    import sys, threading, time, uuid
    from lvvactl.hil.bus import open_bus
    from lvvactl.hil.recorder import Recorder
    from lvvactl.protocol import frames
    settings = f"virtual:child-{uuid.uuid4().hex}"
    tx, rx = open_bus(settings), open_bus(settings)
    done, sent = threading.Event(), [0]

    def sender():  # traffic keeps coming until the recording has stopped
        while not done.is_set():
            tx.send(frames.encode_feedback(1, sent[0], sent[0], 0.0))
            sent[0] += 1
            if sent[0] == 200:
                print("busy", flush=True)
            time.sleep(0.0005)

    with Recorder(rx, sys.argv[1]) as rec:
        rec.install_signal_handlers()
        thread = threading.Thread(target=sender)
        thread.start()
        rec.run()
        done.set()
        thread.join()
    print("recorded", rec.frames, flush=True)
""")


@pytest.mark.parametrize(("suffix", "signum"), [(".blf", signal.SIGTERM), (".asc", signal.SIGTERM),
                                                (".log", signal.SIGINT), (".csv", signal.SIGINT)])
def test_a_signal_leaves_a_complete_readable_file(tmp_path: Path, suffix: str,
                                                  signum: int) -> None:
    path = tmp_path / f"signal{suffix}"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "busy"
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    recorded = int(out.split()[-1])
    counts = [frames.decode(m).signals["encoder_counts"] for m in can.LogReader(path)]
    assert recorded >= 200 and counts == list(range(recorded))  # every frame, in order


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason=f"multicast to {GROUP} does not route via lo: run under "
                    "tools/netns-run.sh")
def test_recorder_command_on_udp_multicast(tmp_path: Path) -> None:
    path = tmp_path / "bus.blf"
    proc = subprocess.Popen([sys.executable, "-m", "lvvactl.hil.recorder", "--bus", "udp_multicast",
                             str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().startswith("recording")
        sent = _traffic(100)
        with open_bus("udp_multicast") as bus:
            for msg in sent:
                bus.send(msg)
            time.sleep(0.3)  # loopback delivery is immediate; leave margin for the reader
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0 and "recorded 200 frames" in out
    back = list(DecodedLog(path))
    assert [bytes(m.data) for m, _ in back] == [bytes(m.data) for m in sent]


# --- what the recorder loses, and what a cut file still holds ----------------------------------

def test_the_socket_drop_counter_is_what_the_kernel_did_not_deliver() -> None:
    # a plain UDP socket on 127.0.0.1 with the smallest buffer, sent far more than it holds:
    # the counter must equal what was sent and never received
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with rx, tx:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        rx.bind(("127.0.0.1", 0))
        assert socket_drops(rx) == 0
        for k in range(2000):
            tx.sendto(k.to_bytes(4, "little"), rx.getsockname())
        received = []
        rx.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            while True:
                received.append(int.from_bytes(rx.recv(64), "little"))
        assert 0 < len(received) < 2000
        assert socket_drops(rx) == 2000 - len(received)


def test_a_virtual_bus_loses_nothing_and_says_so(buses, tmp_path: Path) -> None:
    tx, rx = buses
    with Recorder(rx, tmp_path / "v.log") as rec:
        for msg in _traffic(20):
            tx.send(msg)
        rec.poll()
    s = rec.summary()
    assert (s["frames"], s["lost"], s["missing"], s["complete"]) == (40, 0, 0, True)
    assert rec.incomplete_line() is None


def test_a_bounded_virtual_queue_makes_the_loss_unknown_not_zero(tmp_path: Path) -> None:
    channel = f"rec-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel, rx_queue_size=10) as rx, \
            Recorder(rx, tmp_path / "q.log") as rec:
        s = rec.summary()
    assert s["lost"] is None and s["complete"] is None and "rx_queue_size" in s["lost_how"]
    assert "may miss frames" in rec.incomplete_line()


def test_a_channel_name_cannot_forge_a_line_in_a_text_log(buses, tmp_path: Path) -> None:
    # a udp_multicast datagram carries whatever channel its sender packed; written as is, a
    # line break in it would add a frame to a .log, a space would make the line unreadable
    path = tmp_path / "forged.log"
    with Recorder(buses[1], path) as rec:
        for channel in ("x\n(0.000000) vcan0 123#DEADBEEF R", "two words", "can7", 5, 70000):
            rec.write(can.Message(arbitration_id=0x080, data=b"\x01", is_extended_id=False,
                                  channel=channel))
    back = list(can.LogReader(path))
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(0x080, b"\x01")] * 5
    assert [m.channel for m in back] == ["vcan0", "vcan0", "can7", "can5", "vcan0"]
    assert rec.channel_replaced == 3


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".csv", ".trc", ".log.gz"])
def test_every_frame_is_on_disk_after_a_flush_while_recording(buses, tmp_path: Path,
                                                              suffix: str) -> None:
    # read while the recorder is open, never stopped: what a kill -9 would leave
    tx, rx = buses
    path = tmp_path / f"open{suffix}"
    with Recorder(rx, path) as rec:
        for k in range(FLUSH_EVERY_FRAMES):  # the count alone triggers the flush
            rec.write(frames.encode_feedback(1, k & 0xFFFF, k, 0.0))
        counts = []
        with contextlib.suppress(EOFError):  # gzip: the stream is not finished
            for m in can.LogReader(path):
                counts.append(frames.decode(m).signals["encoder_counts"])
        assert counts == list(range(FLUSH_EVERY_FRAMES))
        tx.send(frames.encode_sync(1))
        assert rec.poll() == 1
        time.sleep(FLUSH_EVERY_S)
        assert rec.poll() == 0  # the interval has passed: the sync frame is flushed
        with contextlib.suppress(EOFError):
            assert len(list(can.LogReader(path))) == FLUSH_EVERY_FRAMES + 1


def _cut_copies(path: Path, cuts: range) -> Iterator[Path]:
    data = path.read_bytes()
    for n in cuts:
        cut = path.with_name(f"cut{n}{''.join(path.suffixes)}")
        cut.write_bytes(data[:n])
        yield cut


def test_a_text_log_cut_anywhere_reads_up_to_its_last_whole_line(buses, tmp_path: Path) -> None:
    path = tmp_path / "whole.log"
    with Recorder(buses[1], path) as rec:
        for k in range(3):
            rec.write(frames.encode_feedback(1, k, k, 0.0))
    lines = path.read_bytes().splitlines(keepends=True)
    whole = len(lines[0]) + len(lines[1])
    for cut in _cut_copies(path, range(whole + 1, whole + len(lines[2]))):  # inside line 3
        log = DecodedLog(cut)
        got = [d.signals["encoder_counts"] for _, d in log]
        assert got == [0, 1] and log.cut_short, cut.read_bytes()[whole:]
    cut = next(_cut_copies(path, range(whole, whole + 1)))  # between lines: nothing cut
    log = DecodedLog(cut)
    assert len(list(log)) == 2 and not log.cut_short
    log = DecodedLog(path)
    assert len(list(log)) == 3 and not log.cut_short


@pytest.mark.parametrize("suffix", [".blf", ".asc.gz"])
def test_a_compressed_log_cut_short_reads_as_a_prefix(buses, tmp_path: Path, suffix) -> None:
    path = tmp_path / f"whole{suffix}"
    with Recorder(buses[1], path) as rec:
        for k in range(1000):
            rec.write(frames.encode_feedback(1, k, k, 0.0))
            if k % 200 == 199:
                rec.flush()  # several containers / sync points
    size = path.stat().st_size
    seen = set()
    for cut in _cut_copies(path, range(size // 10, size, max(1, size // 29))):
        log = DecodedLog(cut)
        got = [d.signals["encoder_counts"] for _, d in log]
        assert got == list(range(len(got))), cut  # whole frames, in order: a prefix
        assert log.cut_short or len(got) % 200 == 0, cut  # said, unless cut at a flush
        seen.add(len(got))
    assert len(seen) > 3  # the cuts fell in different places


def test_stopping_under_a_flood_ends_at_the_frames_from_before_the_stop(tmp_path: Path) -> None:
    settings = f"virtual:rec-{uuid.uuid4().hex}"
    done = threading.Event()
    with open_bus(settings) as tx, open_bus(settings) as rx, \
            Recorder(rx, tmp_path / "flood.log") as rec:
        def flood() -> None:
            while not done.is_set():
                tx.send(can.Message(arbitration_id=0, data=bytes(2), is_extended_id=False))

        thread = threading.Thread(target=flood)
        thread.start()
        try:
            time.sleep(0.2)
            rec.stop()
            t0 = time.monotonic()
            rec.run()  # drains what came before the stop; the flood goes on meanwhile
            assert time.monotonic() - t0 < DRAIN_LIMIT_S
        finally:
            done.set()
            thread.join()
        stop = rec._stop_wall
    late = [m for m in can.LogReader(tmp_path / "flood.log") if m.timestamp > stop]
    assert rec.frames > 0 and len(late) <= READ_BATCH  # at most the batch that passed it


def test_record_without_a_suffix_writes_the_streaming_default(tmp_path: Path, capsys) -> None:
    from lvvactl.cli import main

    assert main(["record", str(tmp_path / "bus"), "--check"]) == 0
    assert f"-> {tmp_path / 'bus'}{DEFAULT_SUFFIX}:" in capsys.readouterr().err
    assert DEFAULT_SUFFIX == ".log"
    assert main(["record", str(tmp_path), "--check"]) == 2  # a folder: refused, not a file
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.vcan
@pytest.mark.skipif(socketcan_problem("vcan0") is not None,
                    reason=str(socketcan_problem("vcan0")))
def test_vcan0_frames_the_kernel_dropped_are_counted_lost(tmp_path: Path) -> None:
    # python-can reads socketcan itself; the count is the CAN_RAW socket's own drop counter.
    # The smallest buffer the kernel grants, 3000 frames sent before the recorder reads
    with open_bus("socketcan:vcan0") as tx, open_bus("socketcan:vcan0") as rx, \
            Recorder(rx, tmp_path / "vcan.log", receive_buffer_bytes=4096) as rec:
        for k in range(3000):
            tx.send(frames.encode_feedback(2, k, k, 0.0))
        rec.poll()
    s = rec.summary()
    got = [frames.decode(m).signals["encoder_counts"] for m in can.LogReader(rec.path)]
    assert got == sorted(set(got)) and 0 < len(got) < 3000
    assert s["lost"] == 3000 - len(got) and s["complete"] is False


def test_a_flood_of_random_ids_is_counted_in_bounded_memory(buses, tmp_path: Path) -> None:
    with Recorder(buses[1], tmp_path / "ids.log") as rec:
        for k in range(IDS_COUNTED + 500):
            rec.write(can.Message(timestamp=k * 1e-3, arbitration_id=k, data=b"\x00",
                                  is_extended_id=True))
    s = rec.summary()
    assert s["bus_load_1Mbit_pct"] > 0
    assert len(s["frames_by_id"]) == IDS_COUNTED + 1 and s["frames_by_id"]["other"] == 500
    assert sum(s["frames_by_id"].values()) == s["frames"] == IDS_COUNTED + 500


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (Linux)")
def test_a_full_disk_ends_the_recording_with_one_line(buses, tmp_path: Path, capsys) -> None:
    from lvvactl.cli import main

    path = tmp_path / "full.log"
    path.symlink_to("/dev/full")  # every write: ENOSPC
    tx, rx = buses
    with pytest.raises(LogWriteError, match="No space left on device; the log holds"), \
            Recorder(rx, path) as rec:
        tx.send(frames.encode_sync(1))
        rec.poll()
        rec.flush()
    # the command line refuses a device before it records (one line, exit 2): a disk that
    # fills while it records is the Recorder's case above, and tests/test_output_checks.py's
    # small tmpfs
    asc = tmp_path / "full.asc"
    asc.symlink_to("/dev/full")
    capsys.readouterr()
    assert main(["record", str(asc), "--duration", "0.2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a regular file" in err[0], err
