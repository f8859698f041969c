"""Per-message pack/unpack compiled from the DBC's own signal layout, for the cyclic frames.

cantools costs 13-24 µs a frame; the lockstep loop exchanges two frames every control period,
so the hot path packs integers with shifts instead. The layout (start bit, length, sign, scale,
offset, range) is read from the DBC at first use: there is no second copy of it, and a test
checks every message against cantools.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import can

from lvvactl.protocol import frames


@dataclass(frozen=True)
class _Field:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    lo: float
    hi: float


class Layout:
    """One DBC message (little-endian integer signals) as fast pack/unpack of its values."""

    def __init__(self, frame_id: int) -> None:
        msg = frames.database().get_message_by_frame_id(frame_id)
        self.frame_id = frame_id
        self.length = msg.length
        self.names = tuple(s.name for s in msg.signals)
        self.fields = tuple(
            _Field(s.name, s.start, s.length, s.is_signed, float(s.scale), float(s.offset),
                   float(s.minimum), float(s.maximum)) for s in msg.signals)
        if any(s.byte_order != "little_endian" or s.is_float for s in msg.signals):
            raise ValueError(f"{msg.name}: only little-endian integer signals are supported")
        self.used = 0  # bits some signal owns; a frame setting any other is refused
        for f in self.fields:
            self.used |= ((1 << f.length) - 1) << f.start
        # the per-frame work as plain tuples, worked out once: the lockstep loop packs and
        # unpacks two frames a control period (attribute look-ups and masks were a sixth of
        # its time)
        self._rows = tuple(
            (f.start, (1 << f.length) - 1, (1 << (f.length - 1)) if f.signed else 0,
             1 << f.length, f.scale, f.offset, f.lo - 1e-6 * f.scale, f.hi + 1e-6 * f.scale,
             f.name, f.lo, f.hi) for f in self.fields)

    def pack(self, *values: float) -> can.Message:
        """Values in DBC signal order; raises FrameValueError outside the DBC range."""
        if len(values) != len(self._rows):
            raise ValueError(f"{len(values)} values for {len(self._rows)} signals")
        word = 0
        rows = zip(self._rows, values, strict=False)  # the counts checked just above
        for (start, mask, _, _, scale, offset, lo, hi, name, lo0, hi0), v in rows:
            if not lo <= v <= hi:
                raise frames.FrameValueError(f"{name} = {v} outside [{lo0}, {hi0}]")
            word |= (round((v - offset) / scale) & mask) << start
        return can.Message(arbitration_id=self.frame_id, is_extended_id=False,
                           data=word.to_bytes(self.length, "little"))

    def unpack(self, data: bytes | bytearray) -> tuple[float, ...] | None:
        """Scaled values in signal order, or None if the length, a reserved bit or a range is
        wrong."""
        if len(data) != self.length:
            return None
        word = int.from_bytes(data, "little")
        if word & ~self.used:
            return None
        out = []
        for start, mask, sign, span, scale, offset, lo, hi, _, _, _ in self._rows:
            raw = (word >> start) & mask
            if raw & sign:
                raw -= span
            v = raw * scale + offset
            if not lo <= v <= hi:
                return None
            out.append(v)
        return tuple(out)


@cache
def layout(kind: frames.FrameKind, node: int = 0) -> Layout:
    return Layout(frames.frame_id(kind, node))
