"""What the machine does to a real-time task that does nothing: sleep 0.5 ms at a time under
the scheduler it is started with (e.g. `chrt -f 50`), note how late each wake-up is, until
SIGTERM; then one JSON line: the worst, the 99.9th percentile, how many over 2 ms and 5 ms.

A real-time run's stalls that this saw too are the host's (other processes, the
hypervisor), not the loops' own. Used by tools/bench_realtime.sh and the real-time tests.
"""

from __future__ import annotations

import json
import signal
import time

import numpy as np


def main() -> None:
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    hist = np.zeros(100_001, np.int64)  # 1 µs bins up to 100 ms
    worst, n = 0.0, 0
    while not stop:
        t = time.perf_counter() + 0.0005
        time.sleep(0.0005)
        late = time.perf_counter() - t
        hist[min(int(late * 1e6), hist.size - 1)] += 1
        worst, n = max(worst, late), n + 1
    p999 = float(np.searchsorted(np.cumsum(hist), 0.999 * n)) * 1e-6 if n else float("nan")
    print(json.dumps({"n": n, "max_s": worst, "p999_s": p999,
                      "over_2ms": int(hist[2000:].sum()), "over_5ms": int(hist[5000:].sum())}))


if __name__ == "__main__":
    main()
