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

    def pack(self, *values: float) -> can.Message:
        """Values in DBC signal order; raises FrameValueError outside the DBC range."""
        word = 0
        for f, v in zip(self.fields, values, strict=True):
            if not f.lo - 1e-6 * f.scale <= v <= f.hi + 1e-6 * f.scale:
                raise frames.FrameValueError(f"{f.name} = {v} outside [{f.lo}, {f.hi}]")
            raw = round((v - f.offset) / f.scale)
            word |= (raw & ((1 << f.length) - 1)) << f.start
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
        for f in self.fields:
            raw = (word >> f.start) & ((1 << f.length) - 1)
            if f.signed and raw >> (f.length - 1):
                raw -= 1 << f.length
            v = raw * f.scale + f.offset
            if not f.lo - 1e-6 * f.scale <= v <= f.hi + 1e-6 * f.scale:
                return None
            out.append(v)
        return tuple(out)


@cache
def layout(kind: frames.FrameKind, node: int = 0) -> Layout:
    return Layout(frames.frame_id(kind, node))
