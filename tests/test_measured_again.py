"""The rule that measures a failed real-time test once more (support.py
measure_again_after_a_wave): only a test that made a real-time run, only when the idle
machine right after it is in a wave, only once, and the second attempt's failure stands."""

from __future__ import annotations

import pytest
import support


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
    state = {"wave": False}
    monkeypatch.setattr(support, "machine_now", lambda: {
        "wave": state["wave"], "worst_late_s": 0.004 if state["wave"] else 0.0003,
        "late_wakeups": 40 if state["wave"] else 0})
    return state


def test_a_failure_in_a_wave_is_measured_once_more_and_a_pass_then_stands(machine):
    machine["wave"] = True
    t = _Test([AssertionError("late"), None])
    support.measure_again_after_a_wave(t)()
    assert t.calls == 2


@pytest.mark.parametrize("outcome", [AssertionError("late"), pytest.fail.Exception("x")])
def test_the_second_failure_stands_and_there_is_no_third(machine, outcome):
    machine["wave"] = True
    t = _Test([outcome, AssertionError("still late"), None])
    with pytest.raises(AssertionError, match="still late"):
        support.measure_again_after_a_wave(t)()
    assert t.calls == 2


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
    assert key == "measured again" and long in text and "4.0 ms late" in text
    assert seen[0] == tmp_path and seen[1] == tmp_path / "measured-again"
    assert seen[1].is_dir()
