"""Linear encoder: position quantised to whole counts (resolution assumed 1 µm)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from lvvactl.schema import bounded


@dataclass(frozen=True)
class Encoder:
    resolution_m: float = bounded(gt=0.0, le=1e-3)


@njit(cache=True, inline="always")
def encoder_counts(x: float, resolution: float) -> int:
    """Counts of an incremental encoder zeroed on the seat (floor, as a counter does)."""
    return int(math.floor(x / resolution + 1e-9))
