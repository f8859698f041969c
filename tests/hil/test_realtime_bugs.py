"""The real-time judgement against a firmware bug (issue 23): the controller process is made
late of its own doing (controller/deliberate_bug.py, TEST ONLY, set through its environment)
and each real-time judgement must fail, with no retry; the same run without the bug passes.
Kept in the suite so that the excuses (a probe held at the same moment, a run measured again)
can never grow to hide a bug.

Before the loops timed themselves (hil/stalls.py with the probes alone, 2.5 % late, up to
four attempts), every one of these passed here: a 4 ms sleep or spin every 300 answers made
1.36 % of the commands late (under 2.5 %); one answer in 200 dropped 0.52 %; a blocking 20 MB
os.write every 1500 answers held the probes too, so 18 of its 19 late commands "fell at a
probe stall" (0.02 % left). These need what test_python_can_tools.py needs: IPv4 multicast on
lo (tools/netns-run.sh) and SCHED_FIFO.
"""

from __future__ import annotations

import os

import pytest
from rt_rig import judgement, leg_run, multicast, realtime_args  # the real-time tests' rig

from lvvactl.controller.deliberate_bug import ENV, PLANT_ENV
from lvvactl.hil.stalls import judged, retry_allowed

# 3.5 s at 1 kHz: the write (every 1500 answers) strikes twice, the others 11-17 times
RUN_S = 3.5
BUGS = {
    "sleep": "sleep:300:0.004",  # 4 ms late once every 300 cycles, blocked in time.sleep
    "spin": "spin:300:0.004",  # the same, busy in user space
    "drop": "drop:200",  # one answer in 200 not sent
    "write": "write:1500:20000000",  # a blocking 20 MB os.write every 1500 cycles
    # outside every answer's stretch, between an answer and the next read: before the
    # loops timed all their work between waits these passed (outside tester helper-30: a
    # 4 ms spin every 300 cycles made 1.00 % late with nothing of the loop's own; an 8 MB
    # write every 700 passed 2 of 2)
    # on time but stamped with the tick before's number every 600th: the plant counts a
    # second command for a tick it already had (RealtimeReport.wrong_commands)
    "prevseq": "prevseq:600",
    # counted sent, never on the bus (a send path that drops): its echo never comes back
    # (helper-33: every 500th passed 3 of 4 runs)
    "lose": "lose:500",
    "spin-between": "spin:300:0.004:between",
    "sleep-between": "sleep:300:0.004:between",  # blocked of its own accord (a mutant
    # judging the gaps by their CPU alone survived every test before: helper-33)
    # inside the bus's read, after the datagram came: counted as waiting, these passed
    # (helper-33: a 1.2 ms sleep every 600th read 2 of 2, a spin 2 of 2)
    "sleep-receive": "sleep:600:0.0015:receive",
    "spin-receive": "spin:600:0.0015:receive",
    # a second thread of the controller writing 20 MB every 300 ms (a logger's flush): the
    # node's CPU, not the machine's (helper-33: passed 4 of 4 with the loop thread's alone)
    "write-thread": "write:300:20000000:thread",
    "write-between": "write:700:8000000:between",
}
# the plant stalled while it waits for the command: its ticks' own stretches stayed clean,
# so the late commands were nobody's and the faults the machine's (helper-30: a 3 ms sleep
# every 500 ticks passed; a 20 MB write every 300 was measured again as spoiled)
PLANT_BUGS = {
    "spin-waiting": "spin:300:0.004:waiting",
    "write-waiting": "write:300:20000000:waiting",
    "sleep-receive": "sleep:600:0.0015:receive",  # inside its read (helper-33: passed 2/2)
}


@pytest.fixture(scope="module", autouse=True)
def _multicast():
    multicast()


@pytest.fixture(scope="module")
def rt() -> list[str]:
    return realtime_args()


def _env(var: str, bug: str | None) -> dict:
    env = dict(os.environ)
    env.pop(ENV, None)
    env.pop(PLANT_ENV, None)
    if bug is not None:
        env[var] = bug
    return env


def _leg(tmp_path, rt: list[str], bug: str | None, plant_bug: str | None = None) -> dict:
    return leg_run(tmp_path, "bug", rt, RUN_S, ["--repeat"], controller_env=_env(ENV, bug),
                   plant_env=_env(PLANT_ENV, plant_bug))


def _fails_with_no_retry(u: dict, what: str, rep: dict) -> None:
    missed = judged(u)
    assert any("own doing" in m for m in missed), (what, u, rep["stall"]["max_s"])
    assert u["late"]["own"] > 0, u
    # and the run is never measured again in the hope of a clean one
    assert not retry_allowed(u) and not retry_allowed(u, comparable=False)


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(BUGS))
def test_a_controller_late_of_its_own_doing_fails_the_judgement(tmp_path, rt, kind):
    rep = _leg(tmp_path, rt, BUGS[kind])
    _fails_with_no_retry(judgement(rep), kind, rep)
    if kind == "drop":  # the controller's own account names what it did not answer
        assert rep["controller"]["own_time"]["unanswered"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(PLANT_BUGS))
def test_a_plant_stalled_of_its_own_doing_while_it_waits_fails_the_judgement(tmp_path, rt,
                                                                              kind):
    rep = _leg(tmp_path, rt, None, PLANT_BUGS[kind])
    _fails_with_no_retry(judgement(rep), kind, rep)
    assert rep["plant"]["realtime"]["own_gaps"]["slow"] > 0


@pytest.mark.slow
def test_the_same_run_without_the_bug_passes(tmp_path, rt):
    """The judgement that failed each bug holds on the clean controller (its bounds: faults
    the machine made are the safe reaction, which the LEG's own tests measure again). Judged
    again once only if the rule allows it: nothing of the loops' own doing."""
    rep = _leg(tmp_path, rt, None)
    u = judgement(rep)
    if judged(u) and retry_allowed(u):
        rep = _leg(tmp_path, rt, None)
        u = judgement(rep)
    for node in ("plant", "controller", "sequencer"):  # a cold cache cannot reach the loop
        assert rep[node]["compiled_after_ready"] == [], node
    # memory locked as it is touched: a plant holds what it uses (176.8 MB measured; 532.7
    # when every mapping was locked at once, issue 24), flat over the run
    p = rep["plant"]
    assert p["rss_start_MB"] < 300 and abs(p["rss_end_MB"] - p["rss_start_MB"]) < 10, p
    assert judged(u) == [], (u, rep["stall"]["max_s"])
