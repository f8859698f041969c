"""tools/stall_maker.py: stalls made on each CPU for as long as asked, told in JSON; bad flags
refused in one line with exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "stall_maker.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.parametrize("args", [["--seconds", "0"], ["--every-ms", "-5"],
                                  ["--spins-ms", "2000"]])
def test_a_bad_flag_is_one_line_and_exit_2(args):
    done = _run(*args)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert args[0] in done.stderr


def test_it_makes_stalls_on_every_cpu_and_says_how_many():
    import os

    done = _run("--seconds", "0.5", "--every-ms", "20", "--spins-ms", "1")
    if done.returncode == 2 and "SCHED_FIFO refused" in done.stderr:
        pytest.skip("SCHED_FIFO refused here (needs root or CAP_SYS_NICE)")
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines()]
    assert sorted(x["cpu"] for x in lines) == sorted(os.sched_getaffinity(0))
    for x in lines:  # ~25 gaps of 20 ms in 0.5 s, each spell 1 ms
        assert 5 <= x["stalls"] <= 60 and x["stalled_s"] == pytest.approx(x["stalls"] * 1e-3)

