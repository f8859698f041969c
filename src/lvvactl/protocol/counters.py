"""What a node counts about the frames it receives: nothing bad passes silently."""

from __future__ import annotations

from dataclasses import asdict, dataclass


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
