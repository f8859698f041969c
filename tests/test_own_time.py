"""The loops' own time (lvvactl.own_time) and the deliberate test bug of the controller's
answer path (controller/deliberate_bug.py): the first witness of the real-time judgement."""

from __future__ import annotations

import doctest
import time

import pytest

from lvvactl import own_time
from lvvactl.controller.deliberate_bug import ENV, AnswerBug
from lvvactl.own_time import CallRing, WorkLog, own_use, stamp


def test_the_docstring_example_holds():
    assert doctest.testmod(own_time).failed == 0


def test_a_stamp_sees_cpu_spent_and_a_sleep_as_a_voluntary_switch():
    a = stamp()
    end = time.thread_time() + 0.003
    while time.thread_time() < end:  # 3 ms of the thread's own CPU (however long it takes
        pass  # on a busy machine)
    b = stamp()
    time.sleep(0.003)  # 3 ms off the CPU of its own accord
    c = stamp()
    assert b[1] - a[1] > 0.002  # the spin is the thread's CPU
    assert c[1] - b[1] < 0.001 and c[2] - b[2] >= 1  # the sleep is not, and it blocked
    assert own_use(b[0] - a[0], b[1] - a[1], b[2] - a[2], 0.0009)
    assert own_use(c[0] - b[0], c[1] - b[1], c[2] - b[2], 0.0009)
    # off the CPU without blocking (descheduled): not the loop's
    assert not own_use(0.004, 0.0001, 0, 0.0009)


def test_a_work_log_keeps_the_slow_stretches_and_the_cpu_distribution():
    log = WorkLog(slow_s=0.001)
    log.add((0.0, 0.0, 0), (0.0002, 0.0001, 0))  # quick: counted, not kept
    log.add((1.0, 0.0, 0), (1.004, 0.0035, 0))  # slow: kept
    log.add((2.0, 0.0, 0), (2.0001, 0.00005, 1))  # quick, but it blocked: kept
    d = log.as_dict()
    assert d["count"] == 3 and d["slow"] == 2 and d["voluntary"] == 1
    assert [s[0] for s in d["spans"]] == [1.0, 2.0]
    assert d["cpu_max_s"] == pytest.approx(0.0035)
    assert log.cpu_quantile(0.5) == pytest.approx(0.00011, abs=1e-5)  # to a 10 µs bin


def _returned(t: float, vol: int) -> tuple[float, float, int]:
    return (t, 10.0 * t, vol)  # the CPU column says which call's stamp came back


def test_a_frame_counts_its_own_time_from_the_last_wait_that_could_have_ended_with_it():
    ring = CallRing()
    ring.add(1.0, _returned(1.0004, 5))  # waited from 1.0, returned at 1.0004
    ring.add(1.0006, _returned(1.009, 6))  # waited from 1.0006; held till 1.009
    ring.add(1.0091, _returned(1.0092, 6))  # a backlog: returned at once
    # arrived while the second call waited (the thread runnable, not run: the machine's)
    assert ring.since(1.002)[1] == pytest.approx(10.09)
    # arrived while the loop was busy after the first call (no wait until its answer)
    assert ring.since(1.0005)[1] == pytest.approx(10.004)
    assert ring.last()[1] == pytest.approx(10.092)
    # older than every call kept: one switch short, so no excuse rests on it
    assert ring.since(0.5)[2] == 4
    assert CallRing().since(1.0)[2] < stamp()[2]


@pytest.mark.parametrize("spec, kind, every, amount", [
    ("sleep:300:0.004", "sleep", 300, 0.004), ("spin:300:0.004", "spin", 300, 0.004),
    ("drop:200", "drop", 200, 0.0), ("write:1500:1000", "write", 1500, 1000.0),
    ("prevseq:600", "prevseq", 600, 0.0), ("spin:300:0.004:between", "spin", 300, 0.004)])
def test_the_deliberate_bug_reads_its_variant(monkeypatch, spec, kind, every, amount):
    monkeypatch.setenv(ENV, spec)
    bug = AnswerBug.from_env()
    assert bug is not None and (bug.kind, bug.every, bug.amount) == (kind, every, amount)


@pytest.mark.parametrize("spec", ["sleep:300", "drop", "nap:3:1", "drop:0", "drop:x",
                                  "spin:3:0.1:waiting", "drop:3:between", "spin:3:0.1:x:y"])
def test_a_malformed_bug_is_an_error_not_a_clean_controller(monkeypatch, spec):
    monkeypatch.setenv(ENV, spec)
    with pytest.raises(ValueError):
        AnswerBug.from_env()


def test_no_bug_without_the_variable_and_the_bug_strikes_every_nth_answer(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    assert AnswerBug.from_env() is None
    monkeypatch.setenv(ENV, "drop:3")
    bug = AnswerBug.from_env()
    assert bug is not None
    assert [bug.before_answer() for _ in range(7)] == [True, True, False] * 2 + [True]
    monkeypatch.setenv(ENV, "write:2:100000")
    bug = AnswerBug.from_env()
    assert bug is not None and bug.before_answer() and bug.before_answer()
    assert bug.strikes == 1 and __import__("os").fstat(bug._fd).st_size == 100000


def test_a_stretch_whose_switches_are_not_known_cannot_be_excused():
    """voluntary < 0: the count is not known (a frame older than every call kept): no excuse
    rests on a wait that is not known (a mutant reading only > 0 survived: helper-30)."""
    assert own_use(2e-3, 0.0, -1, 0.9e-3)
    assert not own_use(0.5e-3, 0.0, -1, 0.9e-3)  # in time: nothing to excuse


def test_the_receiver_logs_the_work_between_its_waits_and_not_the_waits():
    """A 3 ms spin between two reads is a stretch of 3 ms of the loop's own CPU; a 3 ms
    sleep bracketed as a wait (the plant's sleep until its deadline) is none."""
    import can

    from lvvactl.protocol.counters import FrameCounters
    from lvvactl.protocol.receive import Receiver

    with can.Bus(interface="virtual", channel="gaps-test") as bus:
        rx = Receiver(bus, FrameCounters())
        gaps = rx.time_gaps(1e-3)
        rx.recv(0)
        end = time.thread_time() + 0.003  # 3 ms of the thread's own CPU, however long
        while time.thread_time() < end:
            pass
        rx.recv(0)
        assert gaps.count == 1 and gaps.slow == 1 and gaps.spans[0][2] >= 0.0025
        rx.wait_begins()
        time.sleep(0.003)
        rx.wait_ends()
        rx.recv(0)
        assert gaps.count == 3 and gaps.slow == 1  # two short stretches, the sleep in none
        rx.recv(0)
        time.sleep(0.003)  # a sleep of the loop's own (no wait it said it was in)
        rx.recv(0)
        assert gaps.slow == 2 and gaps.spans[1][3] >= 1
        assert own_use(gaps.spans[1][1] - gaps.spans[1][0], gaps.spans[1][2],
                       int(gaps.spans[1][3]), 0.9e-3)


def test_the_plant_bug_strikes_only_while_it_waits_and_prevseq_shifts_one_answer(monkeypatch):
    from lvvactl.controller.deliberate_bug import PLANT_ENV
    monkeypatch.setenv(PLANT_ENV, "spin:300:0.004")
    bug = AnswerBug.from_env(PLANT_ENV)
    assert bug is not None and bug.where == "waiting"
    monkeypatch.setenv(PLANT_ENV, "spin:300:0.004:between")
    with pytest.raises(ValueError):
        AnswerBug.from_env(PLANT_ENV)
    monkeypatch.setenv(ENV, "prevseq:3")
    bug = AnswerBug.from_env()
    assert bug is not None
    assert [bug.seq_shift() for _ in range(6)] == [0, 0, -1] * 2
    assert bug.before_answer()  # never drops


def test_a_stretch_is_charged_the_cpu_it_used_between_its_stamps():
    """From stamps that do not start at zero: the CPU used is the difference (a sum survived
    a mutation run: every earlier stamp here began at 0)."""
    log = WorkLog(slow_s=0.001)
    log.add((5.0, 10.0, 3), (5.004, 10.0035, 3))
    assert log.spans[0][2] == pytest.approx(0.0035) and log.cpu_max_s == pytest.approx(0.0035)
    assert log.voluntary == 0


def test_the_cpu_distribution_has_upper_bin_edges_a_last_bin_and_nothing_when_empty():
    assert WorkLog(0.001).cpu_quantile(0.99) == 0.0  # no stretch: no CPU
    log = WorkLog(slow_s=1.0)
    for k in range(1, 101):  # 10, 20, ... 1000 µs: one stretch each, in the middle of a bin
        log.add((0.0, 0.0, 0), (0.002, (k - 0.5) * 1e-5, 0))
    assert log.cpu_quantile(0.5) == pytest.approx(5e-4)  # the 50th: bin 49, its upper edge
    d = log.as_dict()
    assert d["cpu_p99_s"] == pytest.approx(9.9e-4) and d["cpu_p9999_s"] == pytest.approx(
        log.cpu_max_s)
    log.add((0.0, 0.0, 0), (0.05, 0.025, 0))  # past the histogram's 20 ms: its last bin
    assert log.cpu_max_s == pytest.approx(0.025) and sum(log.cpu_hist) == 101
    assert log.cpu_quantile(1.0) == pytest.approx(0.025)


def test_a_work_log_keeps_its_first_spans_only(monkeypatch):
    monkeypatch.setattr(own_time, "SPANS_KEPT", 3)
    log = WorkLog(slow_s=0.001)
    for k in range(5):
        log.add((float(k), 0.0, 0), (k + 0.002, 0.0001, 0))
    assert [s[0] for s in log.spans] == [0.0, 1.0, 2.0] and log.slow == 5


def test_a_call_begun_as_the_frame_arrived_is_the_wait_it_ended():
    """And a frame older than every call kept counts its CPU from the oldest return."""
    ring = CallRing()
    ring.add(1.0, _returned(1.0004, 5))
    ring.add(1.0006, _returned(1.009, 6))
    assert ring.since(1.0006)[1] == pytest.approx(10.09)  # begun at the arrival itself
    assert ring.since(0.5) == (0.5, pytest.approx(10.004), 4)  # older than every call
    assert not own_use(0.0009, 0.0, 1, 0.0009)  # took exactly the budget: still clear


def test_a_stretch_of_exactly_the_slow_mark_is_kept():
    log = WorkLog(slow_s=0.001)
    log.add((0.0, 0.0, 0), (0.001, 0.0, 0))
    assert log.slow == 1 and len(log.spans) == 1


def test_the_ring_keeps_a_backlog_of_a_feedback_timeout_and_the_receiver_every_read():
    """A 20 ms backlog at 1 kHz is about 30 frames with their calls: a frame that arrived
    40 calls back still finds the call that was waiting for it (a ring of 4 survived:
    helper-33); the receiver keeps every read, the empty ones too (a wait that ended with
    nothing is still a wait a later frame's time starts after)."""
    ring = CallRing()
    for k in range(60):
        ring.add(1.0 + k * 1e-3, _returned(1.0 + k * 1e-3 + 5e-4, k))
    assert ring.since(1.0 + 20 * 1e-3 + 1e-4)[2] == 20
    import can

    from lvvactl.protocol.counters import FrameCounters
    from lvvactl.protocol.receive import Receiver

    with can.Bus(interface="virtual", channel="ring-test") as bus:
        rx = Receiver(bus, FrameCounters())
        rx.calls = CallRing()
        assert rx.recv(0.002) is None
        assert len(rx.calls.calls) == 1


def test_a_stamp_charges_the_cpu_of_the_nodes_other_threads_too():
    """A second thread of the node (a logger's flush, a helper at a higher priority) spending
    3 ms of CPU while the loop waits is the node's own doing (the loop thread's CPU alone
    let an outside tester's threads pass 12 of 12 runs: helper-33)."""
    import threading

    def burn() -> None:
        end = time.thread_time() + 0.003
        while time.thread_time() < end:
            pass

    a = stamp()
    t = threading.Thread(target=burn)
    t.start()
    t.join()
    b = stamp()
    assert b[1] - a[1] >= 0.0025


def test_a_frame_that_came_during_a_wait_is_charged_the_processes_cpu_from_the_waits_start():
    ring = CallRing()
    ring.add(1.0, _returned(1.004, 5), called_cpu=9.0)  # waited from 1.0 to 1.004
    ring.add(1.0041, _returned(1.0042, 5), called_cpu=10.0411)  # returned at once
    assert ring.wait_cpu(1.002) == 9.0  # it came during the first wait
    assert ring.wait_cpu(1.00415) == 10.0411  # during the second call (it returned after)
    assert ring.wait_cpu(1.005) is None  # after every return: the loop was busy
    assert CallRing().wait_cpu(1.0) is None


def test_a_malformed_bug_variable_is_one_line_and_exit_2_from_the_command(tmp_path):
    import os
    import subprocess
    import sys

    from lvvactl.controller.deliberate_bug import PLANT_ENV
    r = subprocess.run([sys.executable, "-m", "lvvactl.cli", "plant", "--bus", "virtual",
                        "--scenario", "exhaust-1khz", "--duration", "0.1"], cwd=tmp_path,
                       env={**os.environ, PLANT_ENV: "spin:x:1"}, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(f"lvvactl plant: {PLANT_ENV}:")
