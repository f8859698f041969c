"""TEST ONLY: a deliberate firmware bug in the controller's loop (or the plant's), so that the
real-time tests can be seen to fail on a loop that is late of its own doing
(tests/hil/test_realtime_bugs.py). Never set it outside a test.

`LVVACTL_TEST_CONTROLLER_BUG` (read once, when the controller node is built) names one:

- `sleep:N:S`  every N-th answer sleeps S seconds before it is sent (time.sleep: the loop
  blocks of its own accord);
- `spin:N:S`   every N-th answer busy-waits S seconds first (the loop's own user CPU);
- `drop:N`     every N-th answer is not sent at all;
- `prevseq:N`  every N-th answer goes out on time stamped with the tick before's sequence
  number (an outside tester's: 6 late commands in 3500 that no one's time explained);
- `lose:N`     every N-th answer is counted sent but never reaches the bus (a send path
  that drops: an outside tester's every 500th passed 3 of 4 runs);
- `write:N:B`  every N-th answer first writes B bytes to a scratch file with one blocking
  os.write (a system call that holds the CPU: ≈ 2-4 ms for 20 MB here, and on this
  PREEMPT_NONE kernel it also holds an idle probe's wake-up on the same CPU, which is how the
  old judgement excused it as the machine's).

A fourth field says where it strikes (default `answer`, as above):

- `between` (controller): after an answer went out, before the loop reads again: outside
  every answer's own stretch, so only the loop's timing of all its work between reads
  (`Receiver.gaps`) sees it (issue 23: a 4 ms spin there every 300 cycles was never the
  loop's; an 8 MB write every 700 passed);
- `waiting` (the plant, `LVVACTL_TEST_PLANT_BUG`): after the feedback went out, while the
  plant waits for the command (a stall there made the commands late and its own ticks
  clean, and the faults it caused were called the machine's);
- `receive` (either, on udp_multicast): inside the bus's read, after a datagram came, on
  every N-th datagram read (an outside tester's: counted as waiting, it passed 2 of 2);
- `thread` (controller): a second thread of the node strikes every N milliseconds, from
  0.5 s on (a logger's flush: with the loop thread's CPU alone, an outside tester's 20 MB
  write every 0.3 s passed 4 of 4 runs, all excused as the machine's).

Unset or empty: no bug, and no cost beyond one attribute test per answer.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field

from lvvactl.errors import ConfigError


class BugSpecError(ConfigError, ValueError):
    """A malformed test bug variable: one line naming the variable, exit 2 (not a traceback)."""


ENV = "LVVACTL_TEST_CONTROLLER_BUG"
PLANT_ENV = "LVVACTL_TEST_PLANT_BUG"
KINDS = ("sleep", "spin", "drop", "write", "prevseq", "lose")
UNTIMED = ("drop", "prevseq", "lose")  # the kinds with no amount: in the answer only
WHERE = {ENV: ("answer", "between", "receive", "thread"),  # the first: the default
         PLANT_ENV: ("waiting", "receive")}


@dataclass
class AnswerBug:
    kind: str
    every: int
    amount: float = 0.0  # seconds (sleep, spin) or bytes (write)
    where: str = "answer"
    answers: int = 0
    strikes: int = 0
    _fd: int = -1
    _buf: bytes = field(default=b"", repr=False)

    @classmethod
    def from_env(cls, env: str = ENV) -> AnswerBug | None:
        """The bug the variable `env` names, or None. A malformed value is an error at once:
        a test that meant a bug and got none would pass for the wrong reason."""
        spec = os.environ.get(env, "").strip()
        if not spec:
            return None
        parts = spec.split(":")
        wheres = WHERE[env]
        n = 2 if parts[0] in UNTIMED else 3
        where = parts[n] if len(parts) == n + 1 else wheres[0]
        if (parts[0] not in KINDS or len(parts) not in (n, n + 1) or where not in wheres
                or parts[0] in UNTIMED and where != "answer"):
            raise BugSpecError(env, f"{spec!r}: want sleep:N:S, spin:N:S, drop:N, prevseq:N, "
                               f"lose:N or write:N:B, then where: one of {', '.join(wheres)} "
                               "(drop, prevseq, lose: answer only)")
        try:
            bug = cls(parts[0], int(parts[1]), float(parts[2]) if n > 2 else 0.0, where=where)
        except ValueError:
            raise BugSpecError(env, f"{spec!r}: N an integer, S or B a number") from None
        if bug.every < 1:
            raise BugSpecError(env, f"{spec!r}: N must be at least 1")
        if bug.kind == "write":  # allocated now, not in the answer: the stall is the write
            bug._buf = bytes(int(bug.amount))
            fd, path = tempfile.mkstemp(prefix="lvvactl-bug-")
            os.unlink(path)
            bug._fd = fd
        return bug

    def before_answer(self) -> bool:
        """In the answer (`where` answer): run the bug if this answer is one it strikes;
        False: the answer is dropped."""
        if self.where != "answer" or self.kind in ("prevseq", "lose"):
            return True
        return self.strike()

    def loses(self) -> bool:
        """`lose`: whether this answer is counted sent and kept off the bus."""
        if self.kind != "lose":
            return False
        self.answers += 1
        if self.answers % self.every:
            return False
        self.strikes += 1
        return True

    def seq_shift(self) -> int:
        """The shift of this answer's sequence number (`prevseq`: -1 on the answers it
        strikes, else 0)."""
        if self.kind != "prevseq":
            return 0
        self.answers += 1
        if self.answers % self.every:
            return 0
        self.strikes += 1
        return -1

    def after_answer(self) -> None:
        """After an answer went out (`where` between): run the bug if it strikes this one."""
        if self.where == "between":
            self.strike()

    def start_thread(self) -> None:
        """`where` thread: strike from a daemon thread every `every` ms, from 0.5 s on."""
        import threading

        def loop() -> None:
            time.sleep(0.5)
            while True:
                time.sleep(self.every / 1000.0)
                self.answers = self.every - 1  # the next count strikes
                self.strike()

        threading.Thread(target=loop, name="lvvactl-test-bug", daemon=True).start()

    def strike(self) -> bool:
        """Count one occasion; every `every`-th, the bug: False if it drops what it struck."""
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
