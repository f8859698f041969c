"""Wall-clock pacing and latency statistics for real-time runs.

Pacing sleeps while a deadline is far and busy-waits the last stretch, `spin_s`. Under the
default scheduler a sleep wakes up to milliseconds late, so the stretch is long (1.5 ms: at
1 kHz the plant never sleeps); under SCHED_FIFO a sleep wakes within ≈ 70 µs (p99), and a
0.2 ms stretch leaves the core to others (see hil/realtime.py). Latencies go into a fixed
histogram (1 µs bins), so a ten-minute run's memory stays flat while p50/p99 stay exact to a
bin.
"""

from __future__ import annotations

import time

import numpy as np

SPIN_S = 0.0015  # busy-wait this close to a deadline (default scheduler)
SPIN_RT_S = 0.0002  # the same under SCHED_FIFO


def wait_until(deadline: float, spin_s: float = SPIN_S) -> float:
    """Wait for perf_counter() to reach deadline; returns the lateness [s] (≥ 0)."""
    while True:
        now = time.perf_counter()
        left = deadline - now
        if left <= 0:
            return -left
        if left > spin_s:
            time.sleep(left - spin_s)


class LatencyStats:
    """Histogram of durations up to 100 ms, 1 µs bins; longer ones are counted apart."""

    def __init__(self, max_s: float = 0.1, bin_s: float = 1e-6) -> None:
        self.bin = bin_s
        self.hist = np.zeros(int(max_s / bin_s) + 1, np.int64)
        self.count = 0
        self.overflow = 0
        self.max = 0.0
        self.total = 0.0

    def add(self, value_s: float) -> None:
        k = int(value_s / self.bin)
        if k < self.hist.size:
            self.hist[k] += 1
        else:
            self.overflow += 1
        self.count += 1
        self.total += value_s
        self.max = max(self.max, value_s)

    def quantile(self, q: float) -> float:
        if not self.count:
            return float("nan")
        target = q * self.count
        k = int(np.searchsorted(np.cumsum(self.hist), target))
        return min((k + 0.5) * self.bin, self.max)

    def summary(self) -> dict[str, float]:
        return {"n": self.count, "median_s": self.quantile(0.5), "p99_s": self.quantile(0.99),
                "max_s": self.max, "mean_s": self.total / self.count if self.count else 0.0}
