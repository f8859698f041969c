"""Record a bus to a log file, and read one back decoded.

The writer is python-can's, chosen by suffix (.log .asc .blf .csv .trc, +.gz; `lvvactl record`
takes .log when the path has none), on a file flushed every `FLUSH_EVERY_S` (0.1 s) or
`FLUSH_EVERY_FRAMES`, whole frames only (`hil.log_writer`): a kill -9 leaves every frame up to
the last flush readable. Frames are stamped with a supplied clock (simulated time in lockstep)
or keep the interface's receive stamp (wall time). In a scheduler, call `poll()` each tick;
standalone, `run()` blocks until `stop()`, a deadline, or SIGINT/SIGTERM
(`install_signal_handlers()`). Stopping writes every frame received before the stop (what the
bus still holds, up to the first frame stamped after it) and closes the writer. Note .blf and
.asc readers give times relative to the first frame.

Nothing received is lost silently, and what could not be received is counted:
- frames the kernel dropped because the socket's receive queue was full (udp_multicast,
  socketcan: the socket's own drop counter, `hil.socket_drops`), read at the stop: `lost`;
  on udp_multicast also where each hole lies (`gaps`). python-can's virtual bus has an
  unbounded queue (with `rx_queue_size` a full queue fails the sender's `send`); for other
  interfaces python-can gives no count, and the summary says the loss is unknown (None);
- a datagram the interface cannot decode is counted (`undecodable`), a frame the format cannot
  hold (`unwritable`); a channel name that would break a text log's line (a stranger's
  udp_multicast datagram may carry any) is written as the default channel (`channel_replaced`).
`summary()` says whether the log is complete (`complete`: False when frames were lost or not
written, None when losses cannot be measured), the counts per id, the time span and the bus
load for any traffic, one frame included.

To keep up with a flooding node the recorder reads a udp_multicast socket itself
(`hil.udp_reader`) and asks for a receive buffer of `RECEIVE_BUFFER_BYTES`.

    python -m lvvactl.hil.recorder --bus udp_multicast out.log     # stops on SIGINT or SIGTERM
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from lvvactl.errors import ConfigError, FaultError
from lvvactl.hil.bus import bus_socket, enlarge_receive_buffer, open_bus
from lvvactl.hil.log_writer import (
    DEFAULT_SUFFIX,
    FLUSH_EVERY_FRAMES,
    FLUSH_EVERY_S,
    FlushingLogWriter,
)
from lvvactl.hil.socket_drops import socket_drops
from lvvactl.hil.udp_reader import UdpFrameReader
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.frames import Decoded, Rejected, decode
from lvvactl.protocol.receive import Receiver

Clock = Callable[[], float]
_SIGNALS = (signal.SIGINT, signal.SIGTERM)
WRITE_SUFFIXES = (".log", ".asc", ".blf", ".csv", ".trc")  # each but .blf also with .gz
READ_SUFFIXES = (*WRITE_SUFFIXES, ".db")
# The recorder's socket buffer, as root past net.core.rmem_max (the kernel doubles it): on lo
# about 160 000 udp_multicast frames, 1.2 s of a python-can node flooding at full speed here.
# It is memory only while frames wait; the control nodes keep hil.bus's smaller default.
RECEIVE_BUFFER_BYTES = 64 << 20
READ_BATCH = 256  # frames read between two looks at the clock (flush, deadline)
POLL_LIMIT = 1 << 16  # poll() returns after this many, so a flood cannot hold it forever
DRAIN_LIMIT_S = 10.0  # at the stop, for interfaces whose stamps are not wall time
# a channel name a text log's line can carry (.log splits on spaces; a newline would forge one)
_CHANNEL_NAME = re.compile(r"[A-Za-z0-9_.:-]{1,64}")
_CHANNELS_REMEMBERED = 1024
IDS_COUNTED = 4096  # (id, dlc) pairs counted one by one; beyond, together as "other"
OTHER_IDS = (-1, 8)  # 8 bytes: the worst case for the bus load
EXIT_INCOMPLETE = 3  # `lvvactl record`: the log was written, but frames are missing from it


class LogWriteError(FaultError):
    """The log file cannot be written any more (a full disk, a failed device): the recording
    ends, the file holds the frames up to its last flush."""


def log_suffix(path: Path) -> str:
    """The format suffix of a log path (`.asc` for run.asc.gz)."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes.pop()
    return suffixes[-1] if suffixes else ""


def with_default_suffix(path: Path) -> Path:
    """`path` itself if it names a format by suffix, else with the streaming default (.log)."""
    return path if path.suffixes or path.is_dir() else path.with_name(path.name + DEFAULT_SUFFIX)


def check_log_path(path: str | Path, write: bool) -> Path:
    """A log path fit to write (its folder exists and is writable, its suffix a format) or to
    read (a file, of a format python-can reads); ConfigError with the reason otherwise."""
    import os

    p = Path(path)
    if write and p.is_dir():
        raise ConfigError(str(p), "is a folder; give a file name")
    formats = WRITE_SUFFIXES if write else READ_SUFFIXES
    if log_suffix(p) not in formats:
        raise ConfigError(str(p), f"unknown log format {log_suffix(p) or '(no suffix)'!r}; "
                          f"use one of {', '.join(formats)} (optionally .gz)")
    if write:
        folder = p.parent if str(p.parent) else Path(".")
        if not folder.is_dir():
            raise ConfigError(str(p), f"folder {folder} does not exist")
        if not os.access(folder, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
            raise ConfigError(str(p), "not writable")
    elif not p.is_file():
        raise ConfigError(str(p), "no such file" if not p.exists() else "not a file")
    return p


class Recorder:
    """Write every frame `bus` receives to `path`; a context manager that closes the file."""

    def __init__(self, bus: can.BusABC, path: str | Path, clock: Clock | None = None,
                 receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES,
                 stamp: Callable[[can.Message], float] | None = None) -> None:
        self.bus = bus
        self.path = check_log_path(path, write=True)
        self.clock = clock
        self.stamp = stamp  # a frame's time from the frames themselves (hil.feedback_clock)
        self.unwritable = 0  # frames the format refused (counted, not written)
        self.channel_replaced = 0  # channel names a line could not carry: the default written
        self.counters = FrameCounters()  # received: written, unwritable or undecodable
        self.rx = Receiver(bus, self.counters)
        self._by_id_dlc: dict[tuple[int, int], int] = {}
        self._first, self._last = math.inf, -math.inf  # time stamps written
        self._channel_ok: dict[str, bool] = {}
        self._sock = bus_socket(bus)
        self.receive_buffer_bytes = (None if self._sock is None else  # what the kernel granted
                                     enlarge_receive_buffer(self._sock, receive_buffer_bytes))
        self._udp = UdpFrameReader(bus, self.counters) if UdpFrameReader.usable(bus) else None
        self.kernel_dropped: int | None = None  # read at the stop
        self._stop_wall: float | None = None
        self._stop_requested = False
        self._old_handlers: dict[int, Any] = {}
        try:
            self._writer = FlushingLogWriter(self.path)
        except (ValueError, NotImplementedError, ImportError) as exc:  # a format not here
            raise ConfigError(str(self.path), str(exc)) from exc
        except OSError as exc:
            raise ConfigError(str(self.path), exc.strerror or str(exc)) from exc
        self._write = self._writer.on_message_received
        self._flushed_frames = 0
        self._flushed_at = time.monotonic()
        self._closed = False

    @property
    def frames(self) -> int:
        """Frames written to the log."""
        return self.counters.accepted

    @property
    def counts(self) -> Counter[int]:
        """Frames written per identifier, for the bus budget."""
        out: Counter[int] = Counter()
        for (fid, _), n in self._by_id_dlc.items():
            out[fid] += n
        return out

    @property
    def dlc(self) -> dict[int, int]:
        """The largest dlc written per identifier (8 at most: a classic frame's)."""
        out: dict[int, int] = {}
        for fid, dlc in self._by_id_dlc:
            out[fid] = max(out.get(fid, 0), min(dlc, 8))
        return out

    @property
    def span(self) -> tuple[float, float] | None:
        """First and last time stamp written."""
        return None if self._first > self._last else (self._first, self._last)

    def write(self, msg: can.Message) -> None:
        """Stamp and write one frame (for frames not taken from `bus`, e.g. own sends)."""
        if self.stamp is not None:
            msg.timestamp = self.stamp(msg)
        elif self.clock is not None:
            msg.timestamp = self.clock()
        channel = msg.channel
        if channel is not None and not self._channel_fits(channel):
            msg.channel = None
            self.channel_replaced += 1
        counters = self.counters
        counters.received += 1
        try:
            self._write(msg)
        except OSError as exc:  # the disk, not the frame: the recording cannot go on
            raise self._write_error(exc) from exc
        except Exception:  # a frame this format cannot hold: count it, go on
            self.unwritable += 1
            counters.out_of_range += 1
            return
        counters.accepted += 1
        key = (msg.arbitration_id, msg.dlc)
        by_id_dlc = self._by_id_dlc
        if key not in by_id_dlc and len(by_id_dlc) >= IDS_COUNTED:
            key = OTHER_IDS  # a flood of random ids must not grow this without bound
        by_id_dlc[key] = by_id_dlc.get(key, 0) + 1
        ts = msg.timestamp
        if ts is not None:
            if ts < self._first:
                self._first = ts
            if ts > self._last:
                self._last = ts
        if counters.accepted - self._flushed_frames >= FLUSH_EVERY_FRAMES:
            self.flush()

    def _channel_fits(self, channel: object) -> bool:
        """A channel every format writes as itself: a number BLF keeps in 16 bits (it takes a
        name's trailing digits for one), a name without spaces or line breaks."""
        if isinstance(channel, int):
            return 0 <= channel < 0xFFFF
        if not isinstance(channel, str):
            return False
        fits = self._channel_ok.get(channel)
        if fits is None:
            number = can.util.channel2int(channel)
            fits = bool(_CHANNEL_NAME.fullmatch(channel)) and (number is None
                                                               or 0 <= number < 0xFFFF)
            if len(self._channel_ok) < _CHANNELS_REMEMBERED:
                self._channel_ok[channel] = fits
        return fits

    def _write_error(self, exc: OSError) -> LogWriteError:
        return LogWriteError(f"{self.path}: {exc.strerror or exc}; the log holds the frames up "
                             f"to its last flush ({self._flushed_frames} of {self.frames})")

    def flush(self) -> None:
        """Hand every frame written so far to the operating system (whole frames)."""
        try:
            self._writer.flush()
        except OSError as exc:
            raise self._write_error(exc) from exc
        self._flushed_frames = self.counters.accepted
        self._flushed_at = time.monotonic()

    def _flush_if_due(self) -> None:
        if (self.counters.accepted != self._flushed_frames
                and time.monotonic() - self._flushed_at >= FLUSH_EVERY_S):
            self.flush()

    def _read(self, limit: int, until: float | None = None) -> tuple[int, bool]:
        """Write up to `limit` waiting frames; how many, and whether one was stamped after
        `until` (it is written all the same: it was received)."""
        if self._udp is not None:
            batch = self._udp.read(limit)
        else:
            batch = []
            recv = self.rx.recv
            while len(batch) < limit and (msg := recv(0)) is not None:
                batch.append(msg)
        past = until is not None and any(m.timestamp > until for m in batch)
        write = self.write
        for msg in batch:
            write(msg)
        return len(batch), past

    def _wait(self, timeout: float) -> None:
        """Until a frame is waiting (python-can's receive path: until one is written)."""
        if self._udp is not None:
            self._udp.wait(timeout)
        elif (msg := self.rx.recv(timeout)) is not None:
            self.write(msg)

    def poll(self) -> int:
        """Write every frame waiting on the bus (up to POLL_LIMIT), without blocking; returns
        how many. Flushes the file when FLUSH_EVERY_S has passed since the last flush."""
        total = 0
        while total < POLL_LIMIT:
            n, _ = self._read(READ_BATCH)
            total += n
            if n < READ_BATCH:
                break
        self._flush_if_due()
        return total

    def run(self, duration_s: float | None = None, poll_s: float = 0.05) -> int:
        """Record until stopped or `duration_s` of wall time has passed; returns frame count.

        `poll_s` bounds how long a stop request waits: the wait is retried after a signal.
        """
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop_requested:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            n, _ = self._read(READ_BATCH)
            self._flush_if_due()
            if n == 0:
                self._wait(poll_s if deadline is None else min(poll_s, deadline - now))
        self._finish()
        self.flush()
        return self.frames

    def _finish(self) -> None:
        """The stop: read the kernel's drop count at this instant, then write what the bus
        still holds from before it (a flood that goes on cannot hold the stop)."""
        if self._stop_wall is not None:
            return  # stopped once: what comes later is not part of the recording
        self._stop_wall = time.time()
        self.kernel_dropped = None if self._sock is None else socket_drops(self._sock)
        limit = time.monotonic() + DRAIN_LIMIT_S
        while time.monotonic() < limit:
            n, past = self._read(READ_BATCH, until=self._stop_wall)
            if n < READ_BATCH or past:
                break

    def stop(self) -> None:
        """Ask `run()` to finish. Only sets a flag, so it is safe in a signal handler."""
        self._stop_requested = True

    def install_signal_handlers(self) -> None:
        """Make SIGINT and SIGTERM stop the recording (main thread only); undone by close()."""
        for sig in _SIGNALS:
            self._old_handlers[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.stop()

    def close(self) -> None:
        """Write what the bus holds from before now, close the file, restore signal handlers.
        Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._finish()
        finally:
            try:
                self._writer.stop()
            except OSError as exc:
                raise self._write_error(exc) from exc
            finally:
                for sig, handler in self._old_handlers.items():
                    signal.signal(sig, handler)
                self._old_handlers.clear()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def losses(self) -> tuple[int | None, str]:
        """Frames the recording lost before they reached it (None: not measurable here), and
        how that is known."""
        if self._sock is not None:
            dropped = self.kernel_dropped
            if self._stop_wall is None:  # still recording: so far
                dropped = socket_drops(self._sock)
            if dropped is None:
                return None, "unknown: this kernel gives no socket drop count (SO_MEMINFO)"
            return dropped, "kernel receive queue full (the socket's drop counter)"
        queue = getattr(self.bus, "queue", None)
        if isinstance(self.bus, VirtualBus) and queue is not None:
            if queue.maxsize == 0:
                return 0, "none: python-can's virtual bus queue is unbounded"
            return None, ("unknown: with rx_queue_size a full virtual queue fails the "
                          "sender's send, not counted here")
        return None, f"unknown: python-can gives no receive drop count for {self.bus}"

    def summary(self) -> dict[str, Any]:
        """Whether the log is complete and what is missing from it, the frames written per
        id, the time span, and the load the traffic puts on a classic 1 Mbit/s bus (over the
        whole span)."""
        from lvvactl.hil.budget import bus_load

        lost, how = self.losses()
        missing = None if lost is None else lost + self.unwritable
        complete = (False if self.unwritable or lost else None if lost is None else True)
        span = self.span
        span_s = span[1] - span[0] if span else 0.0
        out: dict[str, Any] = {
            "frames": self.frames, "log": str(self.path), "complete": complete,
            "missing": missing, "lost": lost, "lost_how": how,
            "undecodable": self.counters.undecodable, "unwritable": self.unwritable,
            "channel_replaced": self.channel_replaced, "span_s": span_s}
        if self._udp is not None:
            out["gaps"] = self._udp.gap_count  # holes located by the kernel's stamps
            out["first_gaps"] = [[round(t, 6), n] for t, n in self._udp.gaps]
        if self.receive_buffer_bytes is not None:
            out["receive_buffer_bytes"] = self.receive_buffer_bytes
        counts = self.counts
        out["frames_by_id"] = {("other" if k < 0 else f"0x{k:03X}"): v
                               for k, v in sorted(counts.items())}
        if span_s > 0:
            dlc = self.dlc
            # "other" as one 29-bit id past them all: the longest frame, the worst case
            schedule = {(fid if fid >= 0 else 1 << 29): (dlc[fid], n / span_s)
                        for fid, n in counts.items()}
            out["bus_load_1Mbit_pct"] = round(100 * bus_load(schedule, 1e6).load, 2)
        return out

    def incomplete_line(self) -> str | None:
        """One line saying what the log is missing, or that losses are unknown; None when it
        is complete."""
        s = self.summary()
        if s["complete"]:
            return None
        if s["complete"] is None:
            return f"{s['lost_how']}: the log may miss frames"
        parts = []
        if s["lost"]:
            parts.append(f"{s['lost']} frame(s) lost before the recorder ({s['lost_how']})")
        if s["unwritable"]:
            parts.append(f"{s['unwritable']} the {log_suffix(self.path)} format cannot hold")
        return f"the log is incomplete: {'; '.join(parts)}"


def _blf_ends_inside_an_object(path: Path) -> bool:
    """True if the last object (a container) of a .blf runs past the end of the file: the file
    was cut. Walks the object headers only (signature, header size and version, size, type)."""
    import struct

    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(8)
        if len(head) < 8:
            return True
        pos = struct.unpack_from("<I", head, 4)[0]  # the file header's own size
        while pos < size:
            f.seek(pos)
            obj = f.read(16)
            if len(obj) < 16:
                return True
            signature, _, _, obj_size, _ = struct.unpack("<4sHHII", obj)
            if signature != b"LOBJ" or obj_size < 16:
                return False  # not a cut: something else, which the reader has judged
            pos += obj_size + obj_size % 4  # python-can's padding
        return pos > size


class _WholeLines:
    """A text log's lines, each with its line break. A last line without one (a write that a
    kill cut) is left out, as is the unfinished end of a .gz stream; `on_cut` is told."""

    def __init__(self, file: Any, on_cut: Callable[[], None]) -> None:
        self.file = file
        self._on_cut = on_cut

    def __iter__(self) -> _WholeLines:
        return self

    def __next__(self) -> str:
        try:
            line = next(self.file)
        except EOFError:  # gzip: the compressed stream ends before its end marker
            self._on_cut()
            raise StopIteration from None
        if not line.endswith("\n"):
            self._on_cut()
            raise StopIteration
        return str(line)

    def close(self) -> None:
        self.file.close()


class DecodedLog:
    """Iterate a log file as (message, Decoded); undecodable frames are counted by reason.

    A log cut short (a kill -9 inside the recorder's write, a full disk) is read up to its last
    whole frame, and `cut_short` says so; a file broken before its end is a ConfigError.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = check_log_path(path, write=False)
        self.total = 0
        self.rejected: Counter[str] = Counter()
        self.cut_short = False

    def __iter__(self) -> Iterator[tuple[can.Message, Decoded]]:
        reader = self._reader()
        frames = iter(reader)
        while True:
            try:
                msg = next(frames)
            except StopIteration:
                if log_suffix(self.path) == ".blf" and _blf_ends_inside_an_object(self.path):
                    self.cut_short = True  # python-can reads the cut container's prefix
                return
            except Exception as exc:  # whatever a reader raises on a bad file
                if self._cut_at_end(reader):
                    self.cut_short = True
                    return
                raise ConfigError(str(self.path), f"not a readable {log_suffix(self.path)} log "
                                  f"after {self.total} frame(s): {type(exc).__name__}: "
                                  f"{exc}") from exc
            self.total += 1
            result = decode(msg)
            if isinstance(result, Rejected):
                self.rejected[result.reason] += 1
                continue
            yield msg, result

    def _cut_at_end(self, reader: Any) -> bool:
        """A .blf whose reader failed with nothing left to read: its last object is cut."""
        file = getattr(reader, "file", None)
        if log_suffix(self.path) != ".blf" or file is None or file.closed:
            return False
        return bool(file.tell() >= self.path.stat().st_size)

    def _cut(self) -> None:
        self.cut_short = True

    def _reader(self) -> Iterable[can.Message]:
        import gzip
        import locale

        from lvvactl.hil.log_writer import TEXT_WRITERS

        suffix = log_suffix(self.path)
        try:
            if suffix in TEXT_WRITERS:  # the text formats, read line by line
                encoding = locale.getpreferredencoding(False)
                gz = self.path.suffix.lower() == ".gz"
                file = (gzip.open(self.path, "rt", encoding=encoding) if gz  # noqa: SIM115
                        else self.path.open("r", encoding=encoding))  # the reader closes it
                return can.io.player.MESSAGE_READERS[suffix](_WholeLines(file, self._cut))
            return can.LogReader(self.path)
        except Exception as exc:  # whatever the reader raises
            raise ConfigError(str(self.path), f"cannot read as a {suffix} log: "
                              f"{type(exc).__name__}: {exc}") from exc

    @property
    def undecodable(self) -> int:
        return sum(self.rejected.values())


def main(argv: list[str] | None = None) -> int:
    """`python -m lvvactl.hil.recorder [--bus S] [--duration S] PATH`: record until a signal.
    Exit 0, or EXIT_INCOMPLETE (3) when frames are missing from the log (said on stderr)."""
    parser = argparse.ArgumentParser(prog="python -m lvvactl.hil.recorder", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path,
                        help=f"log file; the suffix picks the format ({DEFAULT_SUFFIX} if none)")
    parser.add_argument("--bus", default="virtual", help="bus settings (see hil.bus)")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    args = parser.parse_args(argv)
    path = with_default_suffix(args.path)
    with open_bus(args.bus) as bus, Recorder(bus, path) as rec:
        rec.install_signal_handlers()
        print(f"recording {args.bus} -> {path}", flush=True)  # tells a parent: ready
        rec.run(args.duration)
    print(f"recorded {rec.frames} frames", flush=True)
    line = rec.incomplete_line()
    if line is not None:
        print(f"recorder: {line}", file=sys.stderr, flush=True)
    return EXIT_INCOMPLETE if rec.summary()["complete"] is False else 0


if __name__ == "__main__":
    sys.exit(main())
