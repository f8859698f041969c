"""What a node counts about the frames it receives: nothing bad passes silently."""

from __future__ import annotations

from collections.abc import Set
from dataclasses import asdict, dataclass

import can


@dataclass
class FrameCounters:
    received: int = 0
    accepted: int = 0
    ignored: int = 0  # valid frames for someone else
    unknown_id: int = 0
    wrong_length: int = 0
    out_of_range: int = 0
    lost: int = 0  # missing sequence numbers
    repeated: int = 0
    stale: int = 0  # older than the last accepted (out of order)
    late: int = 0  # arrived after the tick it was for

    @property
    def rejected(self) -> int:
        return self.unknown_id + self.wrong_length + self.out_of_range + self.repeated + self.stale

    def as_dict(self) -> dict[str, int]:
        return {**asdict(self), "rejected": self.rejected}

    def screen(self, msg: can.Message, known: Set[int]) -> bool:
        """Count a received frame; False (counted unknown) unless it is a data frame of ours."""
        self.received += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or \
                msg.arbitration_id not in known:
            self.unknown_id += 1
            return False
        return True

    def count_stale(self, verdict: str) -> None:
        """A sequence number that is not fresh: repeated, or older than the last (stale)."""
        if verdict == "repeated":
            self.repeated += 1
        else:
            self.stale += 1
