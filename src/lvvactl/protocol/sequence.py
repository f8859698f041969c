"""Classify received sequence counters: ok, lost (a gap), repeated, or stale.

A counter runs modulo `modulo` (256 for the 8-bit `seq`). The distance d = (s - last) mod M
from the last accepted value decides: d == 1 ok, 1 < d <= window lost (d - 1 frames missing,
the frame itself is new and is accepted), d == 0 repeated, anything else stale (behind the last
accepted one: late or out of order). Gaps longer than `window` cannot be told from staleness
with a modular counter; the default window of M/2 splits the circle evenly. A sender that
restarts its counter shows up as a stream of stale frames that follow each other: after
`resync_after` of them in a row, each one after the other, the tracker accepts the newest as
ok and as its new reference (counted in `resyncs`). Scattered stale frames (a replay, a
forger mixing old frames in) never resync it: any fresh frame of the real stream breaks the
run, and so does a stale frame that does not follow the one before. A boot-up heartbeat
(`reset()`) is the sure way.

>>> t = SequenceTracker()
>>> [t.classify(s).verdict.value for s in (254, 255, 0, 0, 3, 1)]
['ok', 'ok', 'ok', 'repeated', 'lost', 'stale']
>>> t.missing
2
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import NamedTuple


class SeqVerdict(StrEnum):
    OK = "ok"
    LOST = "lost"
    REPEATED = "repeated"
    STALE = "stale"


class SeqResult(NamedTuple):
    verdict: SeqVerdict
    missing: int = 0  # frames skipped before this one (LOST only)

    @property
    def fresh(self) -> bool:
        """True if the frame is new and should be used (OK or LOST)."""
        return self.verdict in (SeqVerdict.OK, SeqVerdict.LOST)


@dataclass
class SequenceTracker:
    """Per-stream counter bookkeeping; one tracker per (sender, frame id)."""

    modulo: int = 256
    window: int | None = None  # largest gap taken as loss; None: modulo // 2
    resync_after: int = 4  # consecutive stale frames, one after the other: a restarted sender
    last: int | None = None
    received: int = 0
    ok: int = 0
    lost_events: int = 0
    missing: int = 0
    repeated: int = 0
    stale: int = 0
    resyncs: int = 0
    _stale_run: int = field(default=0, repr=False)
    _stale_last: int = field(default=-1, repr=False)

    def __post_init__(self) -> None:
        if self.modulo < 2:
            raise ValueError(f"modulo must be at least 2, got {self.modulo}")
        if self.window is None:
            self.window = self.modulo // 2
        if not 1 <= self.window < self.modulo:
            raise ValueError(f"window must be in [1, {self.modulo - 1}], got {self.window}")

    def classify(self, seq: int) -> SeqResult:
        """Classify one received counter value and update the counts."""
        if not 0 <= seq < self.modulo:
            raise ValueError(f"seq {seq} outside [0, {self.modulo})")
        self.received += 1
        if self.last is None:
            return self._accept(seq, SeqResult(SeqVerdict.OK))
        d = (seq - self.last) % self.modulo
        if d == 1:
            return self._accept(seq, SeqResult(SeqVerdict.OK))
        assert self.window is not None
        if 1 < d <= self.window:
            self.lost_events += 1
            self.missing += d - 1
            return self._accept(seq, SeqResult(SeqVerdict.LOST, d - 1))
        if d == 0:
            self.repeated += 1
            return SeqResult(SeqVerdict.REPEATED)
        follows = self._stale_run and (seq - self._stale_last) % self.modulo == 1
        self._stale_run = self._stale_run + 1 if follows else 1
        self._stale_last = seq
        if self._stale_run >= self.resync_after:
            # a run of stale frames means the sender restarted: trust it again from here on
            self.resyncs += 1
            return self._accept(seq, SeqResult(SeqVerdict.OK))
        self.stale += 1
        return SeqResult(SeqVerdict.STALE)

    def reset(self) -> None:
        """Forget the reference (e.g. on the sender's boot-up heartbeat); counts are kept."""
        self.last = None
        self._stale_run = 0

    def _accept(self, seq: int, result: SeqResult) -> SeqResult:
        if result.verdict is SeqVerdict.OK:
            self.ok += 1
        self.last = seq
        self._stale_run = 0
        return result
