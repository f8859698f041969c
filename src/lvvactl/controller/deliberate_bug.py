"""TEST ONLY: a deliberate firmware bug in the controller's answer path, so that the
real-time tests can be seen to fail on a controller that is late of its own doing
(tests/hil/test_realtime_bugs.py). Never set it outside a test.

`LVVACTL_TEST_CONTROLLER_BUG` (read once, when the controller node is built) names one:

- `sleep:N:S`  every N-th answer sleeps S seconds before it is sent (time.sleep: the loop
  blocks of its own accord);
- `spin:N:S`   every N-th answer busy-waits S seconds first (the loop's own user CPU);
- `drop:N`     every N-th answer is not sent at all;
- `write:N:B`  every N-th answer first writes B bytes to a scratch file with one blocking
  os.write (a system call that holds the CPU: ≈ 2-4 ms for 20 MB here, and on this
  PREEMPT_NONE kernel it also holds an idle probe's wake-up on the same CPU, which is how the
  old judgement excused it as the machine's).

Unset or empty: no bug, and no cost beyond one attribute test per answer.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field

ENV = "LVVACTL_TEST_CONTROLLER_BUG"
KINDS = ("sleep", "spin", "drop", "write")


@dataclass
class AnswerBug:
    kind: str
    every: int
    amount: float = 0.0  # seconds (sleep, spin) or bytes (write)
    answers: int = 0
    strikes: int = 0
    _fd: int = -1
    _buf: bytes = field(default=b"", repr=False)

    @classmethod
    def from_env(cls) -> AnswerBug | None:
        """The bug `LVVACTL_TEST_CONTROLLER_BUG` names, or None. A malformed value is an
        error at once: a test that meant a bug and got none would pass for the wrong
        reason."""
        spec = os.environ.get(ENV, "").strip()
        if not spec:
            return None
        parts = spec.split(":")
        if parts[0] not in KINDS or len(parts) != (2 if parts[0] == "drop" else 3):
            raise ValueError(f"{ENV}={spec!r}: want sleep:N:S, spin:N:S, drop:N or write:N:B")
        bug = cls(parts[0], int(parts[1]), float(parts[2]) if len(parts) > 2 else 0.0)
        if bug.every < 1:
            raise ValueError(f"{ENV}={spec!r}: N must be at least 1")
        if bug.kind == "write":  # allocated now, not in the answer: the stall is the write
            bug._buf = bytes(int(bug.amount))
            fd, path = tempfile.mkstemp(prefix="lvvactl-bug-")
            os.unlink(path)
            bug._fd = fd
        return bug

    def before_answer(self) -> bool:
        """Run the bug if this answer is one it strikes; False: the answer is dropped."""
        self.answers += 1
        if self.answers % self.every:
            return True
        self.strikes += 1
        if self.kind == "sleep":
            time.sleep(self.amount)
        elif self.kind == "spin":
            end = time.perf_counter() + self.amount
            while time.perf_counter() < end:
                pass
        elif self.kind == "write":
            os.ftruncate(self._fd, 0)  # fresh pages each time, as a log that grows would take
            os.lseek(self._fd, 0, os.SEEK_SET)
            os.write(self._fd, self._buf)
        else:
            return False
        return True
