"""The rules that measure a failed real-time test once more: in the session (support.py
measure_again_after_a_wave), only a test that made a real-time run, only when the idle
machine right after it is in a wave, only once, and the second attempt's failure stands; and
in a new session (tools/measure_again.py, .ci/run), only when every failure of the session
was a real-time one whose last attempt fell in a wave, nothing of the project left running."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import support

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import measure_again  # noqa: E402  (tools/ is no package)


class _Test:
    def __init__(self, outcomes: list, realtime: bool = True) -> None:
        self.outcomes, self.realtime, self.calls = list(outcomes), realtime, 0

    def __call__(self) -> None:
        self.calls += 1
        if self.realtime:
            support.realtime_runs[0] += 1  # as quiet_moment() counts a run
        got = self.outcomes.pop(0)
        if got is not None:
            raise got


@pytest.fixture
def machine(monkeypatch):
    state = {"wave": False, "left": []}
    monkeypatch.setattr(support, "machine_now", lambda window_s=0.8: {
        "wave": state["wave"], "worst_late_s": 0.004 if state["wave"] else 0.0003,
        "late_wakeups": 40 if state["wave"] else 0})
    monkeypatch.setattr(support, "lingering_nodes", lambda: state["left"])
    return state


def test_a_process_the_test_left_running_is_never_measured_away(machine):
    """A bug that forks a spinner or a writer which outlives the run would make the idle
    machine after it look like a wave: with anything left running the failure stands."""
    machine["wave"], machine["left"] = True, [4242]
    t = _Test([AssertionError("late"), None])
    with pytest.raises(AssertionError, match="late"):
        support.measure_again_after_a_wave(t)()
    assert t.calls == 1


def test_a_failure_in_a_wave_is_measured_once_more_and_a_pass_then_stands(machine):
    machine["wave"] = True
    t = _Test([AssertionError("late"), None])
    support.measure_again_after_a_wave(t)()
    assert t.calls == 2


def test_a_failed_runs_machine_is_looked_at_longer_than_one_quiet_window(monkeypatch):
    """One 0.8 s window right after two runs in a wave had called the machine quiet."""
    seen = []
    monkeypatch.setattr(support, "machine_now", lambda window_s=0.8: seen.append(window_s) or {
        "wave": False, "worst_late_s": 0.0003, "late_wakeups": 0})
    with pytest.raises(AssertionError):
        support.measure_again_after_a_wave(_Test([AssertionError("late")]))()
    assert seen == [support.AFTER_WINDOW_S] * support.AFTER_LOOKS
    assert support.AFTER_WINDOW_S > 2 * support.QUIET_WINDOW_S and support.AFTER_LOOKS >= 3


def test_a_wave_in_a_later_look_after_the_failure_counts_and_ends_the_look(monkeypatch):
    """2.4 s right after a run charged in a wave read 0.82 ms (CI 35): the machine is looked
    at again, and the first wave ends the look."""
    looks = iter([False, True, False])
    seen = []

    def now(window_s=0.8):
        seen.append(window_s)
        wave = next(looks)
        return {"wave": wave, "worst_late_s": 0.003 if wave else 0.0008, "late_wakeups": 9}

    monkeypatch.setattr(support, "machine_now", now)
    monkeypatch.setattr(support, "lingering_nodes", lambda: [])
    got = support.machine_after()
    assert got["wave"] and got["looks"] == 2 and len(seen) == 2 and got["lingering"] == []
    t = _Test([AssertionError("late"), None])
    looks = iter([False, False, True])
    support.measure_again_after_a_wave(t)()
    assert t.calls == 2


@pytest.mark.parametrize("outcome", [AssertionError("late"), pytest.fail.Exception("x")])
def test_the_last_attempts_failure_stands_and_there_is_no_more(machine, outcome):
    """ATTEMPTS in all (three since CI 36: a second attempt met the host's waves as often as
    not), each failure in a wave; the last one's failure stands."""
    machine["wave"] = True
    later = [AssertionError(f"still late {k}") for k in range(2, support.ATTEMPTS + 1)]
    t = _Test([outcome, *later, None])
    with pytest.raises(AssertionError, match=f"still late {support.ATTEMPTS}"):
        support.measure_again_after_a_wave(t)()
    assert t.calls == support.ATTEMPTS == 3


def test_a_pass_at_a_later_attempt_stands(machine):
    machine["wave"] = True
    t = _Test([AssertionError("late"), AssertionError("late again"), None])
    support.measure_again_after_a_wave(t)()
    assert t.calls == 3


# --- the host's steal over the runs (support.steal_during) ---------------------------------

class _Steal:
    """The host's steal counter as the test sets it, s (support.host_steal_s)."""

    def __init__(self, monkeypatch) -> None:
        self.s = 100.0
        monkeypatch.setattr(support, "host_steal_s", lambda: self.s)


class _Stolen(_Test):
    """A real-time test attempt during which the host takes `per_attempt` s of CPU."""

    def __init__(self, outcomes: list, steal: _Steal, per_attempt: list) -> None:
        super().__init__(outcomes)
        self.steal, self.per_attempt = steal, list(per_attempt)

    def __call__(self) -> None:
        support.quiet_moment()  # a run starts (the steal counts from here)
        support.realtime_runs[0] -= 1  # (quiet_moment counted it; _Test counts it again)
        self.steal.s += self.per_attempt.pop(0)
        super().__call__()


@pytest.fixture
def quiet_probes(machine, monkeypatch):
    """The idle probes quiet before and after every run: only the steal can tell a wave."""
    monkeypatch.setattr(support, "_quiet_waited", [0.0])
    return machine


def test_a_failure_while_the_host_took_the_cpu_is_measured_again_though_the_probes_were_quiet(
        quiet_probes, monkeypatch):
    """CI 35: the 2.4 s right after a replay charged in a wave read 0.82 ms, and the failure
    stood. The host's own counter of what it took during the runs says what the probes
    after could not (nothing in the guest raises it)."""
    steal = _Steal(monkeypatch)
    t = _Stolen([AssertionError("late"), None], steal, [0.2, 0.0])  # 200 ms taken, then none
    support.measure_again_after_a_wave(t)()
    assert t.calls == 2


def test_a_failure_with_neither_steal_nor_a_probe_wave_stands_at_once(quiet_probes,
                                                                      monkeypatch):
    """A bug that stalls in a system call, spins or sleeps raises no steal: judged as it is."""
    steal = _Steal(monkeypatch)
    t = _Stolen([AssertionError("late"), None], steal, [0.01, 0.0])  # one tick: no wave
    with pytest.raises(AssertionError, match="late"):
        support.measure_again_after_a_wave(t)()
    assert t.calls == 1


@pytest.mark.parametrize("span_s, steal_s, wave", [
    (4.0, 0.060, True),     # 15 ms/s, 6 ticks: a wave (32-66 ms/s measured in them)
    (4.0, 0.030, False),    # 7.5 ms/s: the idle machine's 0-3 ms/s with margin, no wave
    (40.0, 0.100, False),   # 2.5 ms/s over a long run: ten ticks, still no wave
    (0.1, 0.020, False),    # 200 ms/s but two ticks: one tick is any steal at all
    (0.2, 0.030, True),     # three ticks: over 20 ms taken in 0.2 s
    (0.0, 0.0, False),      # no run: no figures
    (4.0, -0.2, False),     # a counter gone back: no figures
    (4.0, float("nan"), False),
])
def test_the_hosts_steal_is_a_wave_by_its_rate_over_the_runs_and_never_by_one_tick(
        span_s, steal_s, wave):
    got = support.steal_during([(span_s, steal_s)])
    assert got["wave"] is wave
    if span_s > 0 and steal_s >= 0:
        assert got["steal_s"] == pytest.approx(steal_s)
    else:
        assert got["steal_s"] is None and got["s_per_s"] is None


def test_the_steal_of_a_module_fixtures_runs_counts_with_the_tests_own():
    got = support.steal_during([(2.0, 0.01), (2.0, 0.05)])  # the test's, the fixture's
    assert got["wave"] and got["span_s"] == 4.0 and got["s_per_s"] == pytest.approx(0.015)


def test_the_hosts_steal_is_read_from_the_real_counter():
    a = support.host_steal_s()
    time.sleep(0.05)
    b = support.host_steal_s()
    assert a == a and 0.0 <= a <= b  # a counter of this machine's, never going back


def test_a_failure_on_a_quiet_machine_is_judged_as_it_is(machine):
    t = _Test([AssertionError("late"), None])
    with pytest.raises(AssertionError, match="late"):
        support.measure_again_after_a_wave(t)()
    assert t.calls == 1


def test_a_test_with_no_real_time_run_is_never_measured_again(machine):
    machine["wave"] = True
    t = _Test([AssertionError("wrong"), None], realtime=False)
    with pytest.raises(AssertionError, match="wrong"):
        support.measure_again_after_a_wave(t)()
    assert t.calls == 1


def test_an_expected_failure_and_a_skip_pass_through_untouched(machine):
    machine["wave"] = True
    for outcome in (pytest.xfail.Exception("known"), pytest.skip.Exception("no premise")):
        t = _Test([outcome, None])
        with pytest.raises(type(outcome)):
            support.measure_again_after_a_wave(t)()
        assert t.calls == 1


def test_the_machine_is_measured_by_the_real_probes():
    got = support.machine_now()  # one window of the idle probes, one per CPU
    assert set(got) == {"wave", "worst_late_s", "late_wakeups"}
    assert got["worst_late_s"] > 0 and got["wave"] == (not got["worst_late_s"] < 1e-3)


class _Item:
    """What pytest's item offers the rule: its report sections and its fixtures."""

    def __init__(self, tmp_path) -> None:
        self.sections: list = []
        self.funcargs = {"tmp_path": tmp_path}

    def add_report_section(self, when: str, key: str, text: str) -> None:
        self.sections.append((when, key, text))


def test_the_first_failure_is_kept_whole_and_the_second_attempt_gets_a_fresh_folder(
        machine, tmp_path):
    """helper-42: a 5003-character failure had been cut at 2000 in the report."""
    machine["wave"] = True
    item, seen = _Item(tmp_path), []
    long = "x" * 5000 + "END"

    class Bound(_Test):
        def __call__(self) -> None:
            seen.append(item.funcargs["tmp_path"])
            super().__call__()

    t = Bound([AssertionError(long), None])
    t.__self__ = item  # as a bound item.runtest carries its item
    support.measure_again_after_a_wave(t)()
    (when, key, text), = item.sections
    assert key == "measured again (1)" and long in text and "4.0 ms late" in text
    assert seen[0] == tmp_path and seen[1] == tmp_path / "measured-again-1"
    assert seen[1].is_dir()


# --- the later pass: a new session for the real-time failures that fell in a wave ---------

_WAVE = {"wave": True, "probe_wave": True, "worst_late_s": 0.004, "late_wakeups": 40}
_QUIET = {"wave": False, "probe_wave": False, "worst_late_s": 0.0003, "late_wakeups": 0}


def _lines(*recs: dict, code: int | None = 1) -> list[str]:
    tail = [] if code is None else [{"session_exit": code}]
    return [json.dumps(r) for r in (*recs, *tail)]


def _rt(nodeid: str, after: dict = _WAVE, lingering: tuple = ()) -> dict:
    return {"nodeid": nodeid, "realtime": True, "after": {**after, "lingering": list(lingering)},
            "lingering": list(lingering), "wave": after["wave"] and not lingering}


_STOLEN = {"wave": True, "probe_wave": False, "worst_late_s": 0.0004, "late_wakeups": 0,
           "lingering": [],
           "steal": {"span_s": 4.0, "steal_s": 0.2, "s_per_s": 0.05, "wave": True}}


def test_the_later_pass_measures_again_a_failure_the_hosts_steal_shows_in_a_wave():
    assert measure_again.decide(_lines(_rt("tests/t.py::a", _STOLEN))) == (["tests/t.py::a"],
                                                                            [])


@pytest.mark.parametrize("steal", [
    {"span_s": 4.0, "steal_s": 0.02, "s_per_s": 0.005, "wave": True},  # a rate under the bar
    {"span_s": 4.0, "steal_s": 0.2, "s_per_s": "0.05", "wave": True},  # not a number
    {"span_s": 4.0, "steal_s": 0.2, "s_per_s": 0.05, "wave": 1},
    None,
])
def test_a_record_whose_steal_figures_do_not_show_a_wave_is_not_measured_again(steal):
    rec = _rt("tests/t.py::a", {**_STOLEN, "steal": steal})
    again, why = measure_again.decide(_lines(rec))
    assert again == [] and "steal" in why[0] and "quiet" in why[0]


def test_the_later_pass_measures_again_only_real_time_failures_in_a_wave():
    a, b = "tests/t.py::a", "tests/t.py::b"
    again, why = measure_again.decide(_lines(_rt(a), _rt(b), _rt(a)))
    assert again == ["tests/t.py::a", "tests/t.py::b"] and why == []


@pytest.mark.parametrize("rec, said", [
    ({"nodeid": "tests/t.py::x", "realtime": False, "wave": False}, "no real-time run"),
    (_rt("tests/t.py::x", _QUIET), "quiet"),
    (_rt("tests/t.py::x", _WAVE, (4242,)), "left running"),
])
def test_one_failure_not_in_a_wave_makes_every_failure_stand(rec, said):
    again, why = measure_again.decide(_lines(_rt("tests/t.py::a"), rec))
    assert again == [] and len(why) == 1 and said in why[0] and "tests/t.py::x" in why[0]


@pytest.mark.parametrize("lines, said", [
    # helper-43's crafted files: each had been acted on, or had crashed the tool
    (_lines(_rt("--collect-only")), "not a test's node id"),
    (_lines(_rt("tests/t.py")), "not a test's node id"),
    (_lines(_rt("tests/t.py::a"), code=True), "not one whole number"),
    (_lines(_rt("tests/t.py::a"), code=1.0), "not one whole number"),
    ([*_lines(_rt("tests/t.py::a"), code=0), '{"session_exit": 1}'], "not one whole number"),
    (_lines({**_rt("tests/t.py::a"), "wave": "no"}), "quiet"),
    (_lines({**_rt("tests/t.py::a"), "realtime": 1}), "no real-time run"),
    (_lines({"nodeid": "tests/t.py::a", "realtime": True, "wave": True, "lingering": []}),
     "quiet"),  # no figures of the machine
    (_lines({"realtime": True, "wave": True}), "not a test's node id"),
    (_lines({**_rt("tests/t.py::a"), "lingering": None}), "left running"),
    (_lines(_rt("tests/t.py::a"), code=None), "did not end"),  # an interrupted session
    (_lines(_rt("tests/t.py::a"), code=2), "exit status 2"),   # interrupted, a usage error
    (_lines(code=1), "no failure written"),
    (["{not json"], "not JSON"),
    (["[1, 2]", '{"session_exit": 1}'], "not a record"),
])
def test_a_session_the_pass_cannot_read_is_never_measured_again(lines, said):
    again, why = measure_again.decide(lines)
    assert again == [] and len(why) == 1 and said in why[0]


def test_a_session_measuring_again_makes_no_second_attempt_inside(machine, monkeypatch):
    """helper-43: "once more" had been up to four runs (twice in each session)."""
    machine["wave"] = True
    monkeypatch.setenv(support.MEASURED_AGAIN_ENV, "1")
    t = _Test([AssertionError("late"), None])
    with pytest.raises(AssertionError, match="late"):
        support.measure_again_after_a_wave(t)()
    assert t.calls == 1


def test_a_session_that_passed_needs_nothing():
    assert measure_again.decide(_lines(code=0)) == ([], [])
    assert measure_again.main(["/nonexistent/failures", "--", "true"]) == 1
    assert measure_again.main(["only-one"]) == 2


_PROJECT_CONFTEST = Path(__file__).resolve().parent / "conftest.py"
# a session's conftest.py: the project's hooks, then what the test sets
_PROJECT_HOOKS = '''
import importlib.util, os, sys
sys.path.insert(0, {tests!r})
import support
spec = importlib.util.spec_from_file_location("lvva_conftest", {conftest!r})
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
globals().update({{k: v for k, v in vars(mod).items() if k.startswith("pytest_")}})
'''
_SESSION = _PROJECT_HOOKS + '''
def _wave():  # a wave after each attempt before the WAVE_UNTIL-th
    count = os.environ["COUNT"]
    n = int(open(count).read()) if os.path.exists(count) else 0
    return os.environ["WAVE"] == "1" and n < int(os.environ["WAVE_UNTIL"])
support.machine_now = lambda window_s=0.8: {{"wave": _wave(),
                                            "worst_late_s": 0.004 if _wave() else 0.0004,
                                            "late_wakeups": 40}}
support.quiet_moment = lambda: support.realtime_runs.__setitem__(0, support.realtime_runs[0] + 1)
'''
_TESTS = '''
import os, pathlib, pytest, support

COUNT = pathlib.Path(os.environ["COUNT"])

def _attempt():
    n = int(COUNT.read_text()) + 1 if COUNT.exists() else 1
    COUNT.write_text(str(n))
    return n

@pytest.fixture(scope="module")
def first():
    support.quiet_moment()  # a real-time run made once for the module's tests
    return _attempt()

def test_on_the_fixtures_run(first):
    assert "LVVA_FAILURES_FILE" not in os.environ  # no node a test starts can reach it
    # the first session's fixture run fails, a new one (the PASS_AT-th attempt) passes
    assert first >= int(os.environ.get("PASS_AT", "2")), "late"

def test_no_real_time_run():
    assert os.environ.get("PLAIN_OK") == "1", "wrong"
'''


def _session(tmp_path, wave: bool, plain_ok: bool, pass_at: int = 2,
             rounds: int = 3, wave_until: int = 99) -> tuple[int, list[str], dict]:
    (tmp_path / "tests").mkdir()  # node ids as the project's: tests/…::name
    (tmp_path / "tests" / "conftest.py").write_text(_SESSION.format(
        tests=str(_PROJECT_CONFTEST.parent), conftest=str(_PROJECT_CONFTEST)))
    (tmp_path / "tests" / "test_tiny.py").write_text(_TESTS)
    failures = tmp_path / "failures.jsonl"
    env = {**os.environ, "LVVA_NO_NETNS": "1", "WAVE": "1" if wave else "0",
           "PLAIN_OK": "1" if plain_ok else "0", "COUNT": str(tmp_path / "count"),
           "LVVA_FAILURES_FILE": str(failures), "LVVA_MEASURE_AGAIN_WAIT_S": "0",
           "PASS_AT": str(pass_at), "LVVA_MEASURE_AGAIN_ROUNDS": str(rounds),
           "WAVE_UNTIL": str(wave_until)}
    env.pop("CI", None)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly"]
    first = subprocess.run([*cmd, "--rootdir", str(tmp_path), "tests"], cwd=tmp_path, env=env,
                           capture_output=True, text=True)
    assert first.returncode == 1, first.stdout + first.stderr
    lines = failures.read_text().splitlines()
    again = subprocess.run([sys.executable, measure_again.__file__, str(failures), "--", *cmd,
                            "--rootdir", str(tmp_path)],
                           cwd=tmp_path, env=env, capture_output=True, text=True)
    return again.returncode, lines, {"out": again.stdout, "err": again.stderr}


def test_a_module_fixtures_run_in_a_wave_is_measured_again_in_a_new_session(tmp_path):
    """The whole chain, real sessions: the conftest's records, the pass, the new session."""
    code, lines, out = _session(tmp_path, wave=True, plain_ok=True)
    recs = [json.loads(x) for x in lines]
    assert recs[0]["nodeid"].endswith("test_on_the_fixtures_run") and recs[0]["realtime"]
    assert recs[0]["wave"] and recs[-1] == {"session_exit": 1}
    assert code == 0, out  # measured again, and the new session's fixture run passed
    assert "measured again in a new session" in out["out"] and "1 passed" in out["out"]
    assert (tmp_path / "count").read_text() == "2"


@pytest.mark.parametrize("rounds, code, attempts", [(3, 0, 3), (2, 0, 3), (1, 1, 2)])
def test_a_new_sessions_failure_in_a_wave_is_measured_again_at_most_rounds_times(
        tmp_path, rounds, code, attempts):
    """A run that fails in the first new session too, in a wave again, gets the next round
    (CI 34: one new session met the wave again); never more than ROUNDS new sessions."""
    got, _, out = _session(tmp_path, wave=True, plain_ok=True, pass_at=3, rounds=rounds)
    assert got == code, out
    assert (tmp_path / "count").read_text() == str(attempts)
    if code:
        assert f"{rounds} new sessions failed" in out["out"], out


def test_a_new_sessions_failure_on_a_quiet_machine_ends_the_rounds(tmp_path):
    """The round after judges the new session's failures afresh: one with the machine quiet
    right after it stands, and nothing runs a third time."""
    code, _, out = _session(tmp_path, wave=True, plain_ok=True, pass_at=3, wave_until=2)
    assert code == 1 and "stands" in out["out"] and "quiet" in out["out"], out
    assert (tmp_path / "count").read_text() == "2"


@pytest.mark.parametrize("wave, plain_ok", [(False, True), (True, False)])
def test_nothing_is_measured_again_unless_every_failure_fell_in_a_wave(tmp_path, wave,
                                                                       plain_ok):
    code, lines, out = _session(tmp_path, wave=wave, plain_ok=plain_ok)
    assert code == 1 and "stands" in out["out"], out
    assert (tmp_path / "count").read_text() == "1"  # nothing ran again


def test_anything_the_session_started_and_left_running_is_seen_whenever_it_started():
    """Whatever its name or its start (a daemon forked in an earlier test: helper-43)."""
    p = subprocess.Popen(["sleep", "30"])
    try:
        assert p.pid in support.lingering_nodes()
    finally:
        p.kill()
        p.wait()
    assert p.pid not in support.lingering_nodes()  # reaped: gone


def test_a_process_whose_leader_exited_while_a_thread_runs_on_is_alive():
    """helper-43's hole A: the leader calls the exit system call (a zombie with no command
    line) while a thread of it spins on."""
    code = ("import ctypes, threading, time\n"
            "threading.Thread(target=lambda: time.sleep(30), daemon=True).start()\n"
            "time.sleep(0.2)\n"
            "ctypes.CDLL(None).syscall(60, 0)\n")  # SYS_exit: this thread only
    p = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with open(f"/proc/{p.pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    break
            time.sleep(0.05)
        else:
            pytest.fail("the leader never exited")
        assert p.pid in support.lingering_nodes()
    finally:
        p.kill()
        p.wait()


def test_a_process_a_test_abandoned_is_still_found():
    """A double fork (a daemon): its parent exits at once, the orphan is this session's."""
    out = subprocess.run(["sh", "-c", "sleep 30 >/dev/null 2>&1 & echo $!"],
                         capture_output=True, text=True, check=True)
    orphan = int(out.stdout)
    try:
        assert orphan in support.lingering_nodes()
    finally:
        os.kill(orphan, 9)
        os.waitpid(orphan, 0)  # ours now (adopt_orphans): reaped here


def test_a_process_gone_by_the_end_of_the_look_was_still_left_running(monkeypatch):
    """helper-43's hole C: a spinner waits for the probes, spins in their window and exits
    before a look after it: it is looked for before the window too."""
    p = subprocess.Popen(["sleep", "30"])

    def window(window_s=0.8):
        p.kill()
        p.wait()
        return {"wave": True, "worst_late_s": 0.004, "late_wakeups": 40}

    monkeypatch.setattr(support, "machine_now", window)
    got = support.machine_after()
    assert got["wave"] and p.pid in got["lingering"]


def test_the_new_session_waits_for_the_machine_quiet_several_looks_in_a_row():
    waves = iter([True, False, False, True, False, False, False, True])
    seen = []

    def now(window_s):
        seen.append(window_s)
        return {"wave": next(waves)}

    got = measure_again.wait_for_quiet(now, 2.4, looks=3, wait_s=60)
    assert got["quiet"] and got["looks"] == 7 and seen == [2.4] * 7
    always = measure_again.wait_for_quiet(lambda w: {"wave": True}, 2.4, looks=3, wait_s=0.0)
    assert not always["quiet"] and always["looks"] == 1  # the wait is bounded


@pytest.mark.parametrize("name, value", [("LVVA_MEASURE_AGAIN_ROUNDS", "x"),
                                         ("LVVA_MEASURE_AGAIN_ROUNDS", "0"),
                                         ("LVVA_MEASURE_AGAIN_WAIT_S", "nan"),
                                         ("LVVA_MEASURE_AGAIN_WAIT_S", "-1")])
def test_a_bad_setting_of_the_tool_is_one_line_and_exit_2(tmp_path, name, value):
    got = subprocess.run([sys.executable, measure_again.__file__, str(tmp_path / "f"), "--",
                          "true"], env={**os.environ, name: value}, capture_output=True,
                         text=True)
    assert got.returncode == 2 and got.stdout == "", got
    assert got.stderr.strip().splitlines() == [
        f"measure_again: {name}={value!r}: give a finite number >= {0 if 'WAIT' in name else 1}"]


# --- helper-45's holes in whose runs a steal is counted: real sessions, the project's
# conftest, a steal counter and idle probes the tests set (each had been measured again) ---
_HOLES_CONFTEST = _PROJECT_HOOKS + '''
support.FAKE_STEAL = [100.0]
support.MACHINE_SCRIPT = []  # (wave, steal s taken in that window), one per machine_now
support.host_steal_s = lambda: support.FAKE_STEAL[0]
def machine_now(window_s=0.8):
    wave, taken = support.MACHINE_SCRIPT.pop(0) if support.MACHINE_SCRIPT else (False, 0.0)
    support.FAKE_STEAL[0] += taken
    return {{"wave": wave, "worst_late_s": 0.004 if wave else 0.0003,
            "late_wakeups": 40 if wave else 0}}
support.machine_now = machine_now
support.lingering_nodes = lambda: []
'''
_HOLES = '''
import time, pytest, support

ATTEMPTS = {}
def attempt(name):
    ATTEMPTS[name] = ATTEMPTS.get(name, 0) + 1
    return ATTEMPTS[name]

def test_a_run_in_a_wave_passes():
    support.quiet_moment()
    support.FAKE_STEAL[0] += 0.5  # the host took 500 ms over this test's run

@pytest.fixture(scope="module")
def rig_with_bug():
    support.quiet_moment()  # the module's one run: quiet, no steal
    time.sleep(0.1)
    raise AssertionError("a bug in the fixture's run")

def test_b_h1_the_test_befores_steal(rig_with_bug):
    pass

def test_c_h5_steal_while_waiting_between_runs():
    bug = attempt("c") == 1
    support.quiet_moment(); time.sleep(0.1)  # run 1: the bug shows here
    support.MACHINE_SCRIPT[:] = [(True, 0.03), (False, 0.0)]  # 30 ms taken in the wait
    support.quiet_moment(); time.sleep(0.1)  # run 2
    assert not bug, "a bug in run 1"

@pytest.fixture(scope="module")
def rig_in_wave():
    support.quiet_moment(); support.FAKE_STEAL[0] += 0.5; time.sleep(0.1)

def test_d_h2_a_fixtures_wave_for_the_tests_own_quiet_run(rig_in_wave):
    bug = attempt("d") <= 2
    support.quiet_moment(); time.sleep(0.1)  # its own run: quiet
    assert not bug, "a bug in the test's own run"

@pytest.fixture(params=["rt", "sim"])
def mode(request):
    if request.param == "rt":
        support.quiet_moment(); support.FAKE_STEAL[0] += 0.5; time.sleep(0.1)
    return request.param

def test_e_h3_another_parameters_run(mode):
    assert mode == "rt", "a simulation's plain failure"
'''
_OVERRIDDEN = '''
import time, pytest, support

@pytest.fixture(scope="module")
def rig():
    support.quiet_moment(); support.FAKE_STEAL[0] += 0.5; time.sleep(0.1)
    return "real-time"

def test_one(rig):
    assert rig == "real-time"
'''
_OVERRIDING = '''
import pytest

@pytest.fixture
def rig():  # this module's own rig: a simulation
    return "sim"

def test_two_h4_an_overridden_fixtures_run(rig):
    assert rig == "real-time", "a simulation's plain failure"
'''


def test_no_run_but_the_failed_tests_own_counts_for_its_steal(tmp_path):
    tests = tmp_path / "tests"
    (tests / "sub").mkdir(parents=True)
    (tests / "conftest.py").write_text(_HOLES_CONFTEST.format(
        tests=str(_PROJECT_CONFTEST.parent), conftest=str(_PROJECT_CONFTEST)))
    (tests / "test_holes.py").write_text(_HOLES)
    (tests / "sub" / "conftest.py").write_text(_OVERRIDDEN.replace("def test_one", "def _no"))
    (tests / "sub" / "test_one.py").write_text("def test_one(rig):\n    assert rig\n")
    (tests / "sub" / "test_two.py").write_text(_OVERRIDING)
    failures = tmp_path / "failures.jsonl"
    env = {**os.environ, "LVVA_NO_NETNS": "1", "LVVA_FAILURES_FILE": str(failures)}
    env.pop("CI", None)
    got = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "-p", "no:randomly", "--rootdir", str(tmp_path), "tests", "-rA"],
                         cwd=tmp_path, env=env, capture_output=True, text=True)
    out = got.stdout + got.stderr
    assert got.returncode == 1, out
    recs = {json.loads(x).get("nodeid", "").split("::")[-1]: json.loads(x)
            for x in failures.read_text().splitlines()}
    failed = {k for k in recs if k}
    assert failed == {"test_b_h1_the_test_befores_steal",
                      "test_c_h5_steal_while_waiting_between_runs",
                      "test_d_h2_a_fixtures_wave_for_the_tests_own_quiet_run",
                      "test_e_h3_another_parameters_run[sim]",
                      "test_two_h4_an_overridden_fixtures_run"}, out
    for name in failed:
        assert recs[name]["wave"] is False, (name, recs[name])
    assert recs["test_b_h1_the_test_befores_steal"]["realtime"] is True  # its fixture's run
    assert recs["test_e_h3_another_parameters_run[sim]"]["realtime"] is False
    assert recs["test_two_h4_an_overridden_fixtures_run"]["realtime"] is False
    assert "measured again" not in out  # no attempt made again inside, either
    again, why = measure_again.decide(failures.read_text().splitlines())
    assert again == [] and len(why) == 5, why


def test_a_probe_that_said_nothing_is_no_wave_after_a_failure(monkeypatch):
    """helper-45's H6: a probe that died (or was refused SCHED_FIFO at a desk) gives nan;
    before a run that is no quiet moment, after a failure it had been a wave."""
    monkeypatch.setattr(support, "machine_now", lambda window_s=0.8: {
        "wave": True, "worst_late_s": float("nan"), "late_wakeups": 0})
    monkeypatch.setattr(support, "lingering_nodes", lambda: [])
    got = support.machine_after([(5.0, 0.0)])
    assert got["wave"] is False and got["probe_wave"] is False


def test_a_probe_silent_on_any_cpu_gives_nan_whichever_cpu():
    mon = support.StallMonitor.__new__(support.StallMonitor)
    for order in ([b"", b'{"max_s": 0.0003, "over_2ms": 0}'],
                  [b'{"max_s": 0.0003, "over_2ms": 0}', b""]):
        mon.probes = [subprocess.Popen([sys.executable, "-c",
                                        f"import sys; sys.stdout.write({o.decode()!r})"],
                                       stdout=subprocess.PIPE, text=True) for o in order]
        got = mon.stop()
        assert got["max_s"] != got["max_s"], order  # nan: max(nan, x) and max(x, nan) differ


_SAID = {"wave": True, "probe_wave": False, "worst_late_s": 0.0004, "late_wakeups": 0,
         "lingering": []}


@pytest.mark.parametrize("after", [
    # helper-45's forged records (cases A-M), each had been measured again or crashed the tool
    {**_SAID, "steal": {"span_s": 0.0, "steal_s": 0.0, "s_per_s": float("inf"), "wave": True}},
    {**_SAID, "steal": {"span_s": 4.0, "steal_s": 0.0, "s_per_s": 0.5, "wave": True}},
    {**_SAID, "steal": {"span_s": -4.0, "steal_s": -0.2, "s_per_s": 0.05, "wave": True}},
    {**_SAID, "steal": {"span_s": 4.0, "steal_s": 0.0004, "s_per_s": 0.02, "wave": True}},
    {**_SAID, "steal": {"span_s": 4.0, "steal_s": "0.2", "s_per_s": 0.05, "wave": True}},
    {**_SAID, "steal": {"span_s": 4.0, "s_per_s": 0.05, "wave": True}},
    {**_SAID, "steal": {"span_s": 4.0, "steal_s": True, "s_per_s": 0.25, "wave": True}},
    {**_SAID, "probe_wave": True, "worst_late_s": float("nan"), "late_wakeups": 40},
    {**_SAID, "probe_wave": True, "worst_late_s": float("inf"), "late_wakeups": 40},
    {**_SAID, "probe_wave": True, "worst_late_s": 0.002, "late_wakeups": -7},
    {**_SAID, "probe_wave": True, "worst_late_s": 0.002, "late_wakeups": 0},
    {**_SAID, "probe_wave": True, "worst_late_s": 0.002, "late_wakeups": 9,
     "lingering": [4242]},
    {k: v for k, v in _SAID.items() if k != "probe_wave"} | {"worst_late_s": 0.004,
                                                             "late_wakeups": 40},
])
def test_a_forged_record_whose_figures_do_not_show_its_wave_stands_on_one_line(after,
                                                                              tmp_path):
    rec = {"nodeid": "tests/t.py::a", "realtime": True, "wave": True, "after": after,
           "lingering": []}
    f = tmp_path / "failures.jsonl"
    f.write_text("\n".join(_lines(rec)) + "\n")
    again, why = measure_again.decide(f.read_text().splitlines())
    assert again == [] and len(why) == 1
    assert measure_again.main([str(f), "--", "true"]) == 1  # stands: nothing ran, no crash
