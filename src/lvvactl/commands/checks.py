"""Argument types that refuse what cannot run, before anything runs.

Each is an argparse `type=`: a bad value ends the command at parse time with one line naming
the flag and the reason (exit 2), never a traceback or a silently empty run. Paths are only
checked here (folder there and writable, suffix known); files are written after the run.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

MAX_DURATION_S = 3600.0  # as a scenario's duration_s: longer runs are split
MAX_TRACE_BYTES = 2 << 30  # a trace larger than this needs --record-every (or no trace)
TRACE_SUFFIXES = (".npz", ".csv")


def _number(text: str, kind: type = float) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a{' whole' if kind is int else ''} "
                                         "number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


def seconds(lo: float = 0.0, hi: float = MAX_DURATION_S, zero: bool = False
            ) -> Callable[[str], float]:
    """Seconds in (lo, hi] ([lo, hi] with `zero`)."""
    def parse(text: str) -> float:
        value = _number(text)
        if not (lo <= value if zero else lo < value) or value > hi:
            raise argparse.ArgumentTypeError(
                f"{text} s is outside {'[' if zero else '('}{lo:g}, {hi:g}] s")
        return value
    parse.__name__ = "seconds"
    return parse


def positive(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return value


def count(lo: int = 1, hi: int = 10**9) -> Callable[[str], int]:
    """A whole number in [lo, hi]."""
    def parse(text: str) -> int:
        value = int(_number(text, int))
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text} is outside [{lo}, {hi}]")
        return value
    parse.__name__ = "count"
    return parse


def writable_file(suffixes: tuple[str, ...]) -> Callable[[str], Path]:
    """A path whose folder exists and is writable, with one of `suffixes`."""
    def parse(text: str) -> Path:
        p = Path(text)
        if p.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{text}: the suffix must be one of "
                                             f"{', '.join(suffixes)}")
        folder = p.parent
        if not folder.is_dir():
            raise argparse.ArgumentTypeError(f"{text}: folder {folder} does not exist")
        if not os.access(folder, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)) \
                or p.is_dir():
            raise argparse.ArgumentTypeError(f"{text}: not writable")
        return p
    parse.__name__ = "path"
    return parse


def valve_file(text: str) -> tuple[str, Path]:
    """VALVE=FILE: a valve's name and a file that exists (its content is checked later,
    against the scenario, with the line that is wrong)."""
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"{text!r}: give VALVE=FILE, e.g. exhaust=tuned.yaml")
    if not Path(path).is_file():
        raise argparse.ArgumentTypeError(f"{text}: no file {path}")
    return name, Path(path)


def trace_bytes(ticks: int, periods_per_tick: int, record_every: int, channels: int,
                valves: int) -> int:
    """Memory a plant trace takes (it is preallocated: samples × channels × 8 bytes)."""
    samples = -(-ticks * periods_per_tick // record_every)
    return samples * channels * 8 * valves
