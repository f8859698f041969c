"""`lvvactl record` as a real process on udp_multicast (inside tools/netns-run.sh): every frame
sent is in the log or counted lost, nothing unaccounted; a kill -9 leaves a log that
python-can reads, holding every frame up to the last flush, in order, none cut or made up."""

from __future__ import annotations

import json
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from importlib.resources import files
from pathlib import Path

import can
import cantools
import pytest

from lvvactl.hil.bus import open_bus
from lvvactl.hil.recorder import EXIT_INCOMPLETE
from lvvactl.protocol import frames
from tests.support import need_multicast

GROUP = "239.74.163.2"
DBC = cantools.database.load_string(
    files("lvvactl.protocol").joinpath("lvva.dbc").read_text(encoding="utf-8"))

FLOODER = r"""
import struct, sys, time, can
from lvvactl.hil.bus import open_bus
first, seconds = int(sys.argv[1]), float(sys.argv[2])
msg = can.Message(arbitration_id=0x000, data=bytes(8), is_extended_id=False)
n = first
with open_bus("udp_multicast") as bus:
    print("ready", flush=True)
    sys.stdin.readline()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for _ in range(100):
            struct.pack_into("<I", msg.data, 0, n)
            bus.send(msg)
            n += 1
print(n - first, flush=True)
"""


@pytest.fixture(autouse=True)
def _multicast() -> None:
    need_multicast(GROUP)


def _record(log: Path, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "lvvactl.cli", "record", str(log), "--bus",
                             "udp_multicast", "--json", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    line = proc.stderr.readline()
    assert line.startswith("lvvactl record:"), line + proc.stderr.read()
    return proc


def _stop(proc: subprocess.Popen) -> tuple[int, dict, str]:
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, json.loads(out), err


def _numbers(log: Path) -> list[int]:
    """The number each 0x000 frame in the log carries (its first four bytes)."""
    return [struct.unpack_from("<I", m.data)[0] for m in can.LogReader(log)
            if m.arbitration_id == 0x000]


def _numbered(bus: can.BusABC, first: int, n: int, pause_s: float = 0.0) -> None:
    msg = can.Message(arbitration_id=0x000, data=bytes(8), is_extended_id=False)
    for k in range(first, first + n):
        struct.pack_into("<I", msg.data, 0, k)
        bus.send(msg)
        if pause_s:
            time.sleep(pause_s)


def test_frames_a_stalled_recorder_could_not_take_are_counted_and_located(tmp_path):
    # a 64 KiB buffer (the kernel doubles it: about 150 frames on lo) and the recorder held
    # by SIGSTOP while 3000 frames go by: the kernel must drop most of them
    log = tmp_path / "stalled.log"
    proc = _record(log, "--receive-buffer", "65536")
    try:
        with open_bus("udp_multicast") as bus:
            proc.send_signal(signal.SIGSTOP)
            while Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] \
                    != "T":  # stopped for sure before the first frame goes out
                time.sleep(0.001)
            _numbered(bus, 0, 3000)
            time.sleep(0.1)
            proc.send_signal(signal.SIGCONT)
            time.sleep(0.3)
            _numbered(bus, 3000, 100, pause_s=0.001)  # a buffer's worth, paced: all kept
            time.sleep(0.3)
        rc, summary, err = _stop(proc)
    finally:
        proc.kill()
    got = _numbers(log)
    assert got == sorted(set(got)) and set(got) <= set(range(3100))  # sent ones, in order
    assert got[-100:] == list(range(3000, 3100))
    assert summary["frames"] == len(got)
    assert 0 < summary["lost"] == 3100 - len(got)  # every frame: logged or counted lost
    # the kernel stamped the first frame after the hole with the count: located exactly
    assert summary["gaps"] == 1 and summary["first_gaps"][0][1] == summary["lost"]
    assert summary["complete"] is False and summary["missing"] == summary["lost"]
    assert rc == EXIT_INCOMPLETE
    assert f"the log is incomplete: {summary['lost']} frame(s) lost" in err


def test_under_a_flood_every_frame_sent_is_logged_or_counted_lost(tmp_path):
    # the attack: a node flooding 0x000 at full speed (python-can's send, its own
    # process) while another sends the 3 kHz feedback; the recorder's buffer kept small
    # (512 KiB granted) so that a flood on a fast machine can overflow it too
    log = tmp_path / "flood.blf"
    proc = _record(log, "--receive-buffer", str(256 << 10))
    flooder = subprocess.Popen([sys.executable, "-c", FLOODER, "0", "1.0"],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert flooder.stdout is not None and flooder.stdout.readline().strip() == "ready"
        with open_bus("udp_multicast") as bus:
            assert flooder.stdin is not None
            flooder.stdin.write("\n")
            flooder.stdin.flush()
            t0 = time.perf_counter()
            for k in range(3000):  # 1 s of feedback at 3 kHz
                while time.perf_counter() < t0 + k / 3000:
                    pass
                bus.send(frames.encode_feedback(1, k, k, 0.0))
            flooded = int(flooder.communicate(timeout=60)[0].split()[-1])
        time.sleep(0.3)
        rc, summary, err = _stop(proc)
    finally:
        flooder.kill()
        proc.kill()
    flood = _numbers(log)
    feedback = [DBC.decode_message(m.arbitration_id, m.data)["encoder_counts"]
                for m in can.LogReader(log) if m.arbitration_id == 0x511]
    assert flood == sorted(set(flood)) and set(flood) <= set(range(flooded))
    assert feedback == sorted(set(feedback)) and set(feedback) <= set(range(3000))
    assert summary["frames"] == len(flood) + len(feedback)
    sent = flooded + 3000
    assert len(flood) + len(feedback) + summary["lost"] == sent, summary  # none unaccounted
    assert summary["complete"] is (summary["lost"] == 0)
    assert rc == (EXIT_INCOMPLETE if summary["lost"] else 0), err


def _feedback(log: Path, cut_at_end: bool) -> list[int]:
    """python-can's LogReader over the log, each frame decoded by cantools with the DBC. A
    reader may fail only at the very end of a killed compressed file (gzip: the stream ends
    before its end marker) and only if `cut_at_end`."""
    out = []
    reader = iter(can.LogReader(log))
    while True:
        try:
            msg = next(reader)
        except StopIteration:
            return out
        except EOFError:
            assert cut_at_end
            return out
        assert msg.arbitration_id == 0x511 and msg.dlc == 8
        out.append(DBC.decode_message(msg.arbitration_id, msg.data)["encoder_counts"])


def _readable_now(path: Path) -> int:
    """Frames python-can reads from the log at this moment (0 before the first flush: the
    file may not have its header yet)."""
    try:
        return len(_feedback(path, cut_at_end=True))
    except Exception:
        return 0


@pytest.mark.parametrize("suffix", ["", ".blf", ".asc", ".csv.gz"])
def test_a_kill_9_leaves_every_frame_up_to_the_last_flush_readable(tmp_path, suffix):
    # no suffix: the default format (.log). 1000 frames, then the file is read while the
    # recorder runs, not stopped: all of them must be there within a few flush intervals
    # (before: a .blf held them in memory, a .log up to its last 8 KiB). Then frames go on
    # at 5 kHz and a SIGKILL comes at a random moment: the log must still be what was sent,
    # in order, a prefix, with no frame cut or made up
    seed = random.randrange(1 << 30)
    rng = random.Random(seed)
    log = tmp_path / f"killed{suffix}"
    proc = _record(log)
    path = log if suffix else log.with_name(log.name + ".log")
    sent = [0]
    try:
        with open_bus("udp_multicast") as bus:
            for k in range(1000):
                bus.send(frames.encode_feedback(1, k, k, 0.0))
            sent[0] = 1000
            deadline = time.monotonic() + 5.0  # 50 flush intervals: a loaded machine too
            while time.monotonic() < deadline and _readable_now(path) < 1000:
                time.sleep(0.02)
            assert _feedback(path, True) == list(range(1000)), "not flushed while running"
            done = threading.Event()

            def more() -> None:
                t0 = time.perf_counter()
                while not done.is_set() and sent[0] < 1 << 22:
                    k = sent[0]
                    while time.perf_counter() < t0 + (k - 1000) / 5000:
                        pass
                    bus.send(frames.encode_feedback(1, k & 0xFFFF, k, 0.0))
                    sent[0] = k + 1

            thread = threading.Thread(target=more)
            thread.start()
            time.sleep(rng.uniform(0.05, 0.6))
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
            done.set()
            thread.join()
    finally:
        proc.kill()
    assert proc.returncode == -signal.SIGKILL
    got = _feedback(path, cut_at_end=suffix.endswith(".gz"))
    assert got == list(range(len(got))), f"seed {seed}"  # a prefix of what was sent
    assert 1000 <= len(got) <= sent[0], f"seed {seed}"
