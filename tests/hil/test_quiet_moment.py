"""support.quiet_moment, the gate every real-time test's run passes first, against the stall
maker's made waves (tools/stall_maker.py). Alone in CI (.ci/run): its spells at SCHED_FIFO 90
would stall whatever runs beside it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[2] / "tools" / "stall_maker.py"


def test_the_quiet_moment_a_real_time_run_waits_for_sees_the_stalls_made(monkeypatch):
    """Beside the stall maker's 2 ms spells every 20 ms on each CPU (a host's wave, made)
    no window is quiet, and the gate gives up once the session's waiting budget is spent,
    saying so."""
    import support

    if subprocess.run(["chrt", "-f", "1", "true"], capture_output=True).returncode != 0:
        pytest.skip("SCHED_FIFO refused here (needs root or CAP_SYS_NICE)")
    monkeypatch.setattr(support, "QUIET_WAIT_S", 3.0)
    monkeypatch.setattr(support, "_quiet_waited", [0.0])
    maker = subprocess.Popen([sys.executable, str(TOOL), "--seconds", "8", "--every-ms", "20",
                              "--spins-ms", "2"], stdout=subprocess.PIPE, text=True)
    try:
        got = support.quiet_moment()
    finally:
        maker.terminate()
        maker.communicate(timeout=30)
    assert not got["quiet"] and got["worst_late_s"] >= 1.5e-3, got
    assert got["waited_s"] >= 3.0 and got["windows"] >= 2, got
