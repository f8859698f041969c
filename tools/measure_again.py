"""Measure again, in a new session, the real-time tests whose last failure fell in one of the
host's waves; every other failure stands.

    python tools/measure_again.py FAILURES_FILE -- COMMAND...

FAILURES_FILE is what a pytest session wrote with LVVA_FAILURES_FILE set (tests/support.py,
failure_record: one JSON line per failure, and the session's exit status last). The failed
tests are run once more by COMMAND (a pytest command line, the node ids appended) only if the
session ended with failed tests and every one of them made a real-time run, the idle machine
right after its last failure was in a wave and none of the project's processes were left
running; the new session's failures are judged by the same rule, at most ROUNDS times, and
the last session's exit status is this tool's. Otherwise nothing runs again and
the exit status is 1, each failure that stands on one line.

Why a new session: this VM's host waves come in spells of minutes (an idle SCHED_FIFO task
woke over 0.9 ms late 0-245 times in the 5 s windows of two minutes), a real-time run in one is
charged CPU no judgement can tell from a bug's, and a run a module fixture makes once for its
tests cannot be measured again inside the session (tests/support.py). A bug that shows in every
run fails the new session too: it is judged as the first was, by the same tests.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

TESTS_FAILED = 1  # pytest.ExitCode.TESTS_FAILED
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # support: the rules the sessions' judgements share
# Before the new session, the idle machine must be quiet for QUIET_LOOKS looks in a row
# (support.machine_now over AFTER_WINDOW_S each), waiting at most WAIT_S: CI's first new
# session, started right after its stage, met the same wave (4 of 5 failed again, each at
# 1.0-3.4 ms wake-ups just before: CI 33, 2026-12-25).
QUIET_LOOKS = 3
WAIT_ENV, ROUNDS_ENV = "LVVA_MEASURE_AGAIN_WAIT_S", "LVVA_MEASURE_AGAIN_ROUNDS"
# At most ROUNDS new sessions, each one only for the failures of the one before that fell in a
# wave again (the same rule as the first): CI 34's one new session met a wave again after its
# quiet looks (3 of 3 failed again, the idle machine right after woke its probes 2.9 ms late,
# 252 listed in 2.4 s, 2026-12-25). A bug that shows in every run fails every round; each
# round's failures are judged by the rule afresh, so one failure on a quiet machine ends it.


def _setting(name: str, default: str, kind: type, low: float) -> float:
    """An environment setting of this tool, or exit 2 with one line naming it."""
    raw = os.environ.get(name, default)
    try:
        value = kind(raw)
    except ValueError:
        value = None
    if value is None or not value >= low or value != value or value == float("inf"):
        print(f"measure_again: {name}={raw!r}: give a finite number >= {low:g}",
              file=sys.stderr)
        raise SystemExit(2)
    return value


WAIT_S = _setting(WAIT_ENV, "300", float, 0.0)
ROUNDS = _setting(ROUNDS_ENV, "3", int, 1)


def wait_for_quiet(machine_now: Callable[[float], dict], window_s: float,
                   looks: int = QUIET_LOOKS, wait_s: float = WAIT_S) -> dict:
    """Look at the idle machine until `looks` windows in a row are quiet, at most `wait_s`:
    {"quiet", "waited_s", "looks"} (then the new session starts as it is)."""
    t0, row, n = time.monotonic(), 0, 0
    while True:
        now = machine_now(window_s)
        n += 1
        row = 0 if now["wave"] else row + 1
        waited = time.monotonic() - t0
        if row >= looks or waited >= wait_s:
            return {"quiet": row >= looks, "waited_s": round(waited, 1), "looks": n}


def _test_id(nodeid: object) -> bool:
    """A pytest node id of a test under tests/ (never an option: a record's `--collect-only`
    would have made the new session pass with nothing run: helper-43)."""
    return (isinstance(nodeid, str) and nodeid.startswith("tests/") and "::" in nodeid
            and nodeid.split("::", 1)[0].endswith(".py") and not any(c in nodeid for c in "\n\0"))


def _number(x: object) -> bool:
    """A finite, non-negative number of a record (never a bool, a string, NaN or inf)."""
    return type(x) in (int, float) and math.isfinite(x) and x >= 0


def _machine(after: object) -> bool:
    """The machine's figures as support.machine_after writes them, a wave among them and each
    figure consistent with it (helper-45 forged records whose wave the figures did not show:
    an infinite rate over no time, a rate its steal and span did not give, NaN wake-ups, a
    process left running named in the figures only): the idle probes' right after (a
    wake-up over support.QUIET_LATE_S, at least one listed) or the host's steal over the runs
    (support.is_steal_wave of its steal and span, the rate they give)."""
    import support

    if not (isinstance(after, dict) and after.get("wave") is True
            and after.get("lingering") == [] and _number(after.get("worst_late_s"))
            and type(after.get("late_wakeups")) is int and after["late_wakeups"] >= 0):
        return False
    probes = (after.get("probe_wave") is True and after["late_wakeups"] > 0
              and not after["worst_late_s"] < support.QUIET_LATE_S)
    st = after.get("steal")
    stolen = (isinstance(st, dict) and st.get("wave") is True
              and all(_number(st.get(k)) for k in ("span_s", "steal_s", "s_per_s"))
              and st["span_s"] > 0
              and math.isclose(st["s_per_s"], st["steal_s"] / st["span_s"], rel_tol=0.01,
                               abs_tol=1e-4)
              and support.is_steal_wave(st["steal_s"], st["span_s"]))
    return probes or stolen


def decide(lines: list[str]) -> tuple[list[str], list[str]]:
    """(node ids to measure again, reasons nothing is): exactly one of the two is empty,
    unless there was nothing to do (both empty: the session passed)."""
    records, exits, why = [], [], []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            return [], [f"line {n}: not JSON ({e.msg}): nothing measured again"]
        if not isinstance(rec, dict):
            return [], [f"line {n}: not a record: nothing measured again"]
        (exits if "session_exit" in rec else records).append(rec)
    if not exits:
        return [], ["the session did not end (no exit status written): nothing measured again"]
    code = exits[-1]["session_exit"]
    if type(code) is not int or len(exits) > 1:  # 1.0, true, "1", or two sessions' ends
        return [], [f"the session's exit status {code!r} is not one whole number: nothing "
                    "measured again"]
    if code == 0 and not records:
        return [], []
    if code != TESTS_FAILED:
        return [], [f"the session ended with exit status {code}, not failed tests: "
                    "nothing measured again"]
    if not records:
        return [], ["the session failed with no failure written: nothing measured again"]
    for rec in records:
        nodeid = rec.get("nodeid", "?")
        if not _test_id(nodeid):
            why.append(f"{nodeid!r}: not a test's node id (tests/…::name)")
        elif rec.get("realtime") is not True:
            why.append(f"{nodeid}: failed with no real-time run of its own")
        elif rec.get("lingering") != []:
            why.append(f"{nodeid}: failed with processes it started left running "
                       f"({rec.get('lingering')!r})")
        elif rec.get("wave") is not True or not _machine(rec.get("after")):
            after = rec.get("after") if isinstance(rec.get("after"), dict) else {}
            late = after.get("worst_late_s")
            late = f"{1e3 * late:.2f} ms" if isinstance(late, float) else repr(late)
            steal = after.get("steal") if isinstance(after.get("steal"), dict) else {}
            rate = steal.get("s_per_s")
            rate = f"{1e3 * rate:.1f} ms/s" if isinstance(rate, float) else repr(rate)
            why.append(f"{nodeid}: failed with the host's steal over its runs low ({rate}) "
                       f"and the idle machine right after it quiet (worst wake-up {late})")
    if why:
        return [], why
    return list(dict.fromkeys(rec["nodeid"] for rec in records)), []


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 3 or argv[1] != "--":
        print("usage: python tools/measure_again.py FAILURES_FILE -- COMMAND...",
              file=sys.stderr)
        return 2
    path, command = Path(argv[0]), argv[2:]
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        print(f"measure_again: {path}: cannot read ({e.strerror})", file=sys.stderr)
        return 1
    import support

    code = 1
    for n in range(1, ROUNDS + 1):
        again, why = decide(lines)
        for line in why:
            print(f"measure_again: stands: {line}", flush=True)
        if not again:
            return code if why or n > 1 else 0
        _say_why(lines, again, n)
        print(f"measure_again: waiting for {QUIET_LOOKS} quiet looks at the idle machine in a "
              f"row (at most {WAIT_S:.0f} s)", flush=True)
        got = wait_for_quiet(support.machine_now, support.AFTER_WINDOW_S)
        print(f"measure_again: {'quiet' if got['quiet'] else 'still in its waves'} after "
              f"{got['waited_s']} s ({got['looks']} looks): new session {n} of at most "
              f"{ROUNDS} starts", flush=True)
        # no second attempt inside the new session; its failures written for the next round
        fd, name = tempfile.mkstemp(prefix="lvva-measured-again-", suffix=".jsonl")
        os.close(fd)
        env = {**os.environ, "LVVA_MEASURED_AGAIN": "1", "LVVA_FAILURES_FILE": name}
        try:
            code = subprocess.call([*command, "--", *again], env=env)
            lines = Path(name).read_text().splitlines()
        finally:
            os.unlink(name)
        if code == 0:
            return 0
    print(f"measure_again: {ROUNDS} new sessions failed: the failures stand", flush=True)
    return code


def _say_why(lines: list[str], again: list[str], round_: int) -> None:
    import support

    for rec in (json.loads(x) for x in lines if x.strip()):
        if rec.get("nodeid") in again:
            print(f"measure_again: {rec['nodeid']}: its last failure fell in a wave "
                  f"({support.wave_said(rec['after'])}): measured again in a new session "
                  f"(round {round_})", flush=True)


if __name__ == "__main__":
    sys.exit(main())
