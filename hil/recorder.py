"""Record a bus to a log file, and read one back decoded.

The writer is python-can's, chosen by suffix (`can.Logger`: .blf .asc .log .csv .trc, +.gz).
Frames are stamped with a supplied clock (simulated time in lockstep) or keep the interface's
receive stamp (wall time). In a scheduler, call `poll()` each tick; standalone, `run()` blocks
until `stop()`, a deadline, or SIGINT/SIGTERM (`install_signal_handlers()`). Stopping drains
what the bus already holds and closes the writer, so the file ends with every frame received
before the stop. Note .blf and .asc readers give times relative to the first frame.

Nothing received is lost silently: a datagram the interface cannot decode is counted
(`undecodable`), a frame the format cannot hold is counted (`unwritable`), and `summary()`
gives the counts per id, the time span and the bus load for any traffic, one frame included.

    python -m lvvactl.hil.recorder --bus udp_multicast out.blf     # stops on SIGINT or SIGTERM
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

import can

from lvvactl.errors import ConfigError
from lvvactl.hil.bus import open_bus
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.frames import Decoded, Rejected, decode
from lvvactl.protocol.receive import Receiver

Clock = Callable[[], float]
_SIGNALS = (signal.SIGINT, signal.SIGTERM)
WRITE_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc")  # each also with .gz
READ_SUFFIXES = (*WRITE_SUFFIXES, ".db")


def log_suffix(path: Path) -> str:
    """The format suffix of a log path (`.asc` for run.asc.gz)."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes.pop()
    return suffixes[-1] if suffixes else ""


def check_log_path(path: str | Path, write: bool) -> Path:
    """A log path fit to write (its folder exists and is writable, its suffix a format) or to
    read (a file, of a format python-can reads); ConfigError with the reason otherwise."""
    import os

    p = Path(path)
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

    def __init__(self, bus: can.BusABC, path: str | Path, clock: Clock | None = None) -> None:
        self.bus = bus
        self.path = check_log_path(path, write=True)
        self.clock = clock
        self.frames = 0
        self.unwritable = 0  # frames the format refused (counted, not written)
        self.counts: Counter[int] = Counter()  # frames per identifier, for the bus budget
        self.dlc: dict[int, int] = {}  # the largest dlc seen per identifier
        self.span: tuple[float, float] | None = None  # first and last time stamp
        self.counters = FrameCounters()  # received: written, unwritable or undecodable
        self.rx = Receiver(bus, self.counters)
        self._stop_requested = False
        self._old_handlers: dict[int, Any] = {}
        try:
            self._writer = can.Logger(self.path)
        except (ValueError, NotImplementedError, ImportError) as exc:  # a format not here
            raise ConfigError(str(self.path), str(exc)) from exc
        except OSError as exc:
            raise ConfigError(str(self.path), exc.strerror or str(exc)) from exc
        self._closed = False

    def write(self, msg: can.Message) -> None:
        """Stamp and write one frame (for frames not taken from `bus`, e.g. own sends)."""
        if self.clock is not None:
            msg.timestamp = self.clock()
        number = can.util.channel2int(msg.channel)
        if number is not None and not 0 <= number < 0xFFFF:
            msg.channel = None  # BLF takes trailing digits as a 16-bit channel number
        self.counters.received += 1
        try:
            self._writer.on_message_received(msg)
        except OSError:
            raise  # the disk, not the frame: the recording cannot go on
        except Exception:  # a frame this format cannot hold: count it, go on
            self.unwritable += 1
            self.counters.out_of_range += 1
            return
        self.counters.accepted += 1
        self.frames += 1
        fid = msg.arbitration_id
        self.counts[fid] += 1
        self.dlc[fid] = max(self.dlc.get(fid, 0), min(msg.dlc, 8))
        ts = float(msg.timestamp)
        self.span = (ts, ts) if self.span is None else (min(self.span[0], ts),
                                                         max(self.span[1], ts))

    def summary(self) -> dict[str, Any]:
        """Frames written per id, what was not written and why, the time span, and the load
        the traffic puts on a classic 1 Mbit/s bus (over the whole span)."""
        from lvvactl.hil.budget import bus_load

        span_s = self.span[1] - self.span[0] if self.span else 0.0
        out: dict[str, Any] = {
            "frames": self.frames, "log": str(self.path),
            "undecodable": self.counters.undecodable, "unwritable": self.unwritable,
            "span_s": span_s,
            "frames_by_id": {f"0x{k:03X}": v for k, v in sorted(self.counts.items())}}
        if span_s > 0:
            schedule = {fid: (self.dlc[fid], n / span_s) for fid, n in self.counts.items()}
            out["bus_load_1Mbit_pct"] = round(100 * bus_load(schedule, 1e6).load, 2)
        return out

    def poll(self) -> int:
        """Write every frame waiting on the bus, without blocking; returns how many."""
        n = 0
        while (msg := self.rx.recv(0)) is not None:
            self.write(msg)
            n += 1
        return n

    def run(self, duration_s: float | None = None, poll_s: float = 0.05) -> int:
        """Record until stopped or `duration_s` of wall time has passed; returns frame count.

        `poll_s` bounds how long a stop request waits: recv() is retried after a signal.
        """
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop_requested:
            timeout = poll_s if deadline is None else min(poll_s, deadline - time.monotonic())
            if timeout <= 0:
                break
            msg = self.rx.recv(timeout)
            if msg is not None:
                self.write(msg)
        self.poll()  # frames that arrived before the stop are still in the queue
        return self.frames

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
        """Drain the bus, flush and close the file, restore signal handlers. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self.poll()
        finally:
            self._writer.stop()
            for sig, handler in self._old_handlers.items():
                signal.signal(sig, handler)
            self._old_handlers.clear()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class DecodedLog:
    """Iterate a log file as (message, Decoded); undecodable frames are counted by reason."""

    def __init__(self, path: str | Path) -> None:
        self.path = check_log_path(path, write=False)
        self.total = 0
        self.rejected: Counter[str] = Counter()

    def __iter__(self) -> Iterator[tuple[can.Message, Decoded]]:
        reader = self._reader()
        while True:
            try:
                msg = next(reader)
            except StopIteration:
                return
            except Exception as exc:  # whatever a reader raises on a bad file
                raise ConfigError(str(self.path), f"not a readable {log_suffix(self.path)} log "
                                  f"after {self.total} frame(s): {type(exc).__name__}: "
                                  f"{exc}") from exc
            self.total += 1
            result = decode(msg)
            if isinstance(result, Rejected):
                self.rejected[result.reason] += 1
                continue
            yield msg, result

    def _reader(self) -> Iterator[can.Message]:
        try:
            return iter(can.LogReader(self.path))
        except Exception as exc:  # whatever the reader raises
            raise ConfigError(str(self.path), f"cannot read as a {log_suffix(self.path)} log: "
                              f"{type(exc).__name__}: {exc}") from exc

    @property
    def undecodable(self) -> int:
        return sum(self.rejected.values())


def main(argv: list[str] | None = None) -> int:
    """`python -m lvvactl.hil.recorder [--bus S] [--duration S] PATH`: record until a signal."""
    parser = argparse.ArgumentParser(prog="python -m lvvactl.hil.recorder", description=__doc__)
    parser.add_argument("path", help="log file; the suffix picks the format")
    parser.add_argument("--bus", default="virtual", help="bus settings (see hil.bus)")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    args = parser.parse_args(argv)
    with open_bus(args.bus) as bus, Recorder(bus, args.path) as rec:
        rec.install_signal_handlers()
        print(f"recording {args.bus} -> {args.path}", flush=True)  # tells a parent: ready
        rec.run(args.duration)
    print(f"recorded {rec.frames} frames", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
