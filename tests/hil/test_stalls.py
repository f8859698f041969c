"""A run's misses held against the idle probes' stalls (hil/stalls.py): a miss is the
machine's only where a probe was held at the same moment; everything else is the code's."""

from __future__ import annotations

import doctest

import pytest

from lvvactl.hil import stalls
from lvvactl.hil.stalls import (
    OWN_CPU_PERIODS,
    OwnTime,
    attribute,
    chance,
    judged,
    measured,
    retry_allowed,
    spoiled,
    stalled_between,
)

DT = 1e-3


def test_the_docstring_example_holds():
    assert doctest.testmod(stalls).failed == 0


def test_a_span_is_stalled_only_where_a_probe_was_held():
    s = [(1.0, 0.0003), (5.0, 0.021)]  # held 0.3 ms at 1 s, 21 ms at 5 s
    assert stalled_between(s, 1.0001, 1.0002)
    assert stalled_between(s, 0.9996, 0.9996)  # inside the sleep before it was due
    assert not stalled_between(s, 1.0004, 1.5)
    assert stalled_between(s, 5.02, 5.03)  # the long one reaches past its due time
    assert not stalled_between(s, 5.0211, 6.0)
    assert not stalled_between([], 0.0, 10.0)


def test_attribute_counts_as_the_codes_what_no_stall_explains():
    rt = {"ticks": 1000, "missed_deadlines": 3, "missed_at": [(2.0, 0.0006), (3.0, 0.0007)],
          "late_commands": 2, "late_at": [2.0005, 4.0], "span_s": [0.0, 10.0]}
    s = [(2.0002, 0.0004)]  # one stall at 2 s
    got = attribute(rt, fault_at=[2.015, 7.0], counted_faults=3, stalls=s, dt=DT,
                    feedback_timeout_s=0.01)
    # missed: 3.0 unexplained, and the one beyond the timed list; late: 4.0; faults: 7.0 and
    # the one beyond the timed list (2.015 is 15 ms after the stall: within two timeouts)
    assert got["missed"] == {"all": 3, "own": 0, "unexplained": 2}
    assert got["late"] == {"all": 2, "own": 0, "unexplained": 1}
    assert got["faults"] == {"all": 3, "own": 0, "unexplained": 2}
    # blind, a late command is excused in [1.9997 - 1 ms, 2.0006 + 1 ms]: 2.9 ms of 10 s
    assert got["chance"] == pytest.approx(0.0029 / 10)
    assert attribute(rt, [2.015], 1, [], DT, 0.01)["faults"]["unexplained"] == 1


def test_the_chance_level_counts_overlapping_stalls_once_and_only_inside_the_run():
    s = [(1.0, 0.002), (1.001, 0.002), (9.9995, 0.01)]  # two overlapping; one past the end
    # held 0.9995-1.002 and 1.0005-1.003: one span 0.9995-1.003 (3.5 ms); the last one is
    # cut at the run's end (9.999-10.0: 1 ms); no widening
    assert chance(s, 0.0, 10.0, 0.0, 0.0) == pytest.approx(0.0045 / 10)
    assert chance(s, 0.0, 10.0, 0.001, 0.001) == pytest.approx((0.0055 + 0.002) / 10)
    assert chance([], 0.0, 10.0, 0.001, 0.001) == 0.0
    # a machine held all the time excuses everything: the level says so
    busy = [(k * 0.001, 0.0008) for k in range(10_000)]
    assert chance(busy, 0.0, 10.0, 0.001, 0.001) > 0.99


# The loops' own time (lvvactl.own_time): the first witness. A run of 10 s: late commands at
# 2.0 and 4.0 s, a missed deadline at 6.0 s, faults at 2.015 and 8.0 s; a probe was held at
# each of them (1.5 ms), so the probes alone excuse everything.
RT = {"ticks": 10_000, "missed_deadlines": 1, "missed_at": [(6.0, 0.0008)],
      "late_commands": 2, "late_at": [2.0, 4.0], "span_s": [0.0, 10.0]}
HELD = [(2.0, 0.0015), (4.0, 0.0015), (6.0, 0.0015), (7.99, 0.0015)]
FAULTS = [2.015, 8.0]


def _own(answers=(), unanswered_at=(), unanswered=None, plant=()) -> OwnTime:
    n = len(unanswered_at) if unanswered is None else unanswered
    return OwnTime(list(answers), list(unanswered_at), n, list(plant), DT)


def test_the_probes_alone_excuse_what_the_loops_own_time_clears():
    # the controller's answer at 2.0 s took 1.5 ms off the CPU (0.1 ms its own, no sleep):
    # descheduled, so the probe held then may speak for the machine
    got = attribute(RT, FAULTS, 2, HELD, DT, 0.01, _own([[2.0, 2.0015, 1e-4, 0]]))
    assert all(got[k]["own"] == got[k]["unexplained"] == 0 for k in ("late", "missed", "faults"))
    assert judged(got) == [] and spoiled(got)  # the faults were the machine's: it spoiled it
    assert retry_allowed(got)  # so it may be measured again


@pytest.mark.parametrize("why, own", [
    # the answer at 4.0 s used 2 ms of its own CPU (a spin, a 20 MB write): the loop's,
    # whatever the probe held at 4.0 s says
    ("own CPU", _own([[4.0, 4.002, 0.002, 0]])),
    ("a sleep", _own([[4.0, 4.004, 2e-5, 1]])),  # 4 ms, one voluntary switch
    ("a backlog behind it", _own([[3.9995, 4.0012, 1e-4, 1]])),
    ("not answered", _own(unanswered_at=[4.0003])),  # a feedback stepped on, no command
    ("the plant's own work", _own(plant=[[3.9995, 4.0015, 0.0019, 0]])),
])
def test_a_late_command_near_the_loops_own_doing_is_theirs_whatever_a_probe_saw(why, own):
    got = attribute(RT, FAULTS, 2, HELD, DT, 0.01, own)
    assert got["late"] == {"all": 2, "own": 1, "unexplained": 1}, why
    assert any("own doing" in m for m in judged(got)), why
    assert not retry_allowed(got), why  # never measured again until a clean one comes


def test_the_budget_is_a_share_of_the_period_and_exactly_it_is_still_clear():
    budget = OWN_CPU_PERIODS * DT
    at_budget = _own([[4.0, 4.002, budget, 0]])
    over = _own([[4.0, 4.002, budget + 1e-6, 0]])
    assert attribute(RT, [], 0, HELD, DT, 0.01, at_budget)["late"]["own"] == 0
    assert attribute(RT, [], 0, HELD, DT, 0.01, over)["late"]["own"] == 1


def test_a_stretch_that_used_a_whole_period_of_its_own_cpu_is_the_loops():
    """An answer is due 0.9 periods after the plant's deadline: a stretch whose own CPU alone
    was a full period could not have come in time, whatever the budget's margin (a budget
    raised to 1.5 periods survived every other test: outside tester helper-30)."""
    got = attribute(RT, [], 0, HELD, DT, 0.01, _own([[4.0, 4.0011, 1.0 * DT, 0]]))
    assert got["late"]["own"] == 1


def test_a_late_command_is_excused_only_by_a_stall_within_a_period_of_it():
    """Its feedback went out at the deadline and its answer was due 0.9 periods after: a
    stall two periods away held neither (a window of three periods survived: helper-30)."""
    rt = {**RT, "late_at": [4.0], "late_commands": 1}
    for at, excused in ((4.0 - 2.2 * DT, False), (4.0 + 2.0 * DT, False), (4.0 + 0.5 * DT, True)):
        got = attribute(rt, [], 0, [(at, 0.0002)], DT, 0.01, _own())
        assert got["late"]["unexplained"] == (0 if excused else 1), at


def test_a_command_no_loop_sends_is_the_loops_whatever_the_clocks_say():
    """A second command for a tick already answered, or one for a feedback not yet sent: the
    tick's own command did not come (the plant's `wrong_commands`)."""
    got = attribute({**RT, "wrong_commands": 2}, [], 0, HELD, DT, 0.01, _own())
    assert got["late"]["own"] == 2 and not retry_allowed(got)
    assert any("own doing" in m for m in judged(got))


def test_a_fault_no_stall_explains_fails_the_run():
    got = attribute(RT, [9.0], 1, HELD, DT, 0.01, _own())  # no probe held near 9.0 s
    assert got["faults"] == {"all": 1, "own": 0, "unexplained": 1}
    assert "1 fault(s) latched not the machine's" in judged(got)


def test_stretches_between_the_loops_waits_are_read_from_both_reports():
    """The work outside every answer and tick (between an answer and the next read, while
    the plant waits for a command): a 4 ms spin there is the loop's (issue 23)."""
    spin = [[3.9995, 4.0035, 0.004, 0]]
    empty = {"spans": []}
    ctrl = {"own_time": {"answers": empty, "unanswered_at": [], "unanswered": 0,
                         "gaps": {"spans": spin}}}
    plant = {"realtime": {"own_time": empty, "own_gaps": empty}}
    for c, p in ((ctrl, plant),
                 ({"own_time": {**ctrl["own_time"], "gaps": empty}},
                  {"realtime": {"own_time": empty, "own_gaps": {"spans": spin}}})):
        got = attribute(RT, [], 0, HELD, DT, 0.01, OwnTime.of_reports(p, c, DT))
        assert got["late"]["own"] == 1


def test_a_fault_is_judged_by_the_same_rule_over_its_window():
    # a 3 ms write 12 ms before the fault at 8.0 s: within two feedback timeouts (20 ms)
    got = attribute(RT, FAULTS, 2, HELD, DT, 0.01, _own([[7.988, 7.991, 0.003, 0]]))
    assert got["faults"] == {"all": 2, "own": 1, "unexplained": 1}
    assert "1 fault(s) of the loops' own doing" in " ".join(judged(got))
    assert not retry_allowed(got)
    # 25 ms before: outside the window, the probe's excuse stands
    far = attribute(RT, FAULTS, 2, HELD, DT, 0.01, _own([[7.972, 7.975, 0.003, 0]]))
    assert far["faults"]["own"] == 0 and far["faults"]["unexplained"] == 0


def test_unanswered_feedback_beyond_those_timed_counts_as_the_loops():
    got = attribute(RT, [], 0, HELD, DT, 0.01, _own(unanswered_at=[], unanswered=3))
    assert got["late"]["own"] == 3 and not retry_allowed(got)


def test_the_fault_window_has_its_own_chance_level():
    # one 1 ms stall in 10 s: a late command's window (1 ms each side) is excused blind in
    # 3.5 ms of it, a fault's (20 ms before) in 21.5 ms: the guard measures both
    got = attribute(RT, [], 0, [(5.0, 0.001)], DT, 0.01)
    assert got["chance"] == pytest.approx(0.0035 / 10)
    assert got["fault_chance"] == pytest.approx(0.0215 / 10)
    busy = [(k * 0.02, 0.001) for k in range(500)]  # a 1 ms stall every 20 ms
    got = attribute(RT, [], 0, busy, DT, 0.01)
    assert got["chance"] < 0.2 < got["fault_chance"] and spoiled(got)


def _counted(verdicts: list[bool]):
    """A run that records its calls, and a rule that answers from `verdicts` in turn."""
    calls: list[str] = []

    def run(name: str) -> dict:
        calls.append(name)
        return {"name": name}

    return calls, run, lambda rep: verdicts[len(calls) - 1]


def test_a_run_is_measured_again_at_most_once_and_only_when_allowed():
    calls, run, rule = _counted([False])
    rep, before = measured(run, rule, "rt")
    assert calls == ["rt"] and before == [] and rep["name"] == "rt"
    calls, run, rule = _counted([True, True, True])  # spoiled every time: still only once
    rep, before = measured(run, rule, "rt")
    assert calls == ["rt", "rt-again"] and [b["name"] for b in before] == ["rt"]


def test_a_clean_run_and_a_run_of_the_loops_own_doing_are_not_measured_again():
    """The retry rule itself: a mutant that always retries fails here."""
    clean = attribute(RT, [], 0, [], DT, 0.01, _own())
    assert not spoiled(clean) and not retry_allowed(clean)
    assert retry_allowed(clean, comparable=False)  # too few openings to compare, nothing own
    mine = attribute(RT, FAULTS, 2, HELD, DT, 0.01, _own([[4.0, 4.004, 2e-5, 1]]))
    assert spoiled(mine) and not retry_allowed(mine) and not retry_allowed(mine, False)
    calls = []
    measured(lambda n: calls.append(n) or {}, lambda rep: retry_allowed(mine), "rt")
    assert calls == ["rt"]


def test_a_voluntary_switch_in_an_answer_that_still_came_in_time_costs_nothing():
    quick = _own([[4.0, 4.00008, 4e-5, 1]])  # 0.08 ms, one switch (once in 60 000 clean)
    assert attribute(RT, [], 0, HELD, DT, 0.01, quick)["late"]["own"] == 0


def test_the_bounds_catch_a_bug_the_loops_own_time_does_not_see():
    """A bug the loops' own time does not see (a stall outside every timed stretch: before
    the stretches between waits were timed, an outside tester's 4 ms spun every 300 cycles
    in the controller's loop between answers made 1.00 % late; the plant spinning 4 ms every
    300 ticks, 0.31 % missed and 0.63 % late; both are the loops' own now) is left to the
    bounds. Raised to 2.5 % they let both through, and the rest of the suite passed (a
    surviving mutant): held here, at the stated figures."""
    from lvvactl.hil.stalls import LATE_PCT_MAX, MISSED_PCT_MAX, judged

    def run(late: int, missed: int) -> dict:
        return {"ticks": 3500, "late": {"unexplained": late, "own": 0},
                "missed": {"unexplained": missed, "own": 0},
                "faults": {"unexplained": 0, "own": 0, "all": 0}}

    assert LATE_PCT_MAX <= 0.5 and MISSED_PCT_MAX <= 0.3   # below each bug's rate
    loop_spin = judged(run(late=35, missed=0))             # 1.00 % late
    plant_spin = judged(run(late=22, missed=11))           # 0.63 % late, 0.31 % missed
    assert any(m.startswith("late 1.00 %") for m in loop_spin), loop_spin
    assert any(m.startswith("missed 0.31 %") for m in plant_spin), plant_spin
    assert judged(run(late=3, missed=1)) == []             # a clean run's 0.09 %, 0.03 %


def test_chance_counts_a_stall_inside_another_once_and_an_empty_span_as_none():
    """The union of the widened stalls, each moment once: a stall held inside a longer one
    adds nothing; a run of no length (or one whose end is before its start) has no share
    (mutants of the union and of the guard survived the sample: tools/mutate.py)."""
    from lvvactl.hil.stalls import PROBE_SLEEP_S
    nested = [(1.0, 0.010), (1.002, 0.001)]
    alone = [(1.0, 0.010)]
    assert chance(nested, 0.0, 2.0, 0.0, 0.0) == chance(alone, 0.0, 2.0, 0.0, 0.0)
    assert chance(alone, 0.0, 2.0, 0.0, 0.0) == pytest.approx((0.010 + PROBE_SLEEP_S) / 2)
    for t_from, t_to in ((1.0, 1.0), (2.0, 0.0)):
        assert chance(alone, t_from, t_to, 0.001, 0.001) == 0.0


def test_a_missed_deadline_is_excused_only_by_a_stall_up_to_its_own_lateness():
    """Its window runs from a period before the deadline to the moment the plant woke
    (deadline + its lateness): a stall 10 ms later held nothing of it."""
    rt = {**RT, "missed_at": [(6.0, 0.0008)], "missed_deadlines": 1}
    near = attribute(rt, [], 0, [(6.0005, 0.0002)], DT, 0.01, _own())
    far = attribute(rt, [], 0, [(6.010, 0.0002)], DT, 0.01, _own())
    assert near["missed"]["unexplained"] == 0 and far["missed"]["unexplained"] == 1


def test_a_stretch_of_the_loops_own_ending_where_a_window_starts_still_counts():
    own = _own([[3.0, 4.0 - DT, 0.002, 0]])  # ends exactly as the late command's window opens
    assert attribute(RT, [], 0, HELD, DT, 0.01, own)["late"]["own"] == 1


def test_the_shares_printed_are_percent_of_the_ticks_judged():
    def run(late: int, missed: int, ticks: int = 3500) -> dict:
        return {"ticks": ticks, "late": {"unexplained": late, "own": 0},
                "missed": {"unexplained": missed, "own": 0},
                "faults": {"unexplained": 0, "own": 0, "all": 0}}

    got = " ".join(judged(run(late=35, missed=35)))
    assert "missed 1.00 %" in got and "late 1.00 %" in got, got
    assert attribute({**RT, "ticks": 1}, [], 0, [], DT, 0.01)["ticks"] == 1
    assert attribute({**RT, "ticks": 0}, [], 0, [], DT, 0.01)["ticks"] == 1


def test_a_stretch_that_slept_through_its_answers_time_is_the_loops_and_unknown_switches_too():
    """1.3 ms of wall, nearly no CPU, one voluntary switch: it slept past the 0.9 periods an
    answer has (a threshold of 1.8 budgets survived: helper-33); with the count of switches
    not known (-1) no excuse rests on it either."""
    assert attribute(RT, [], 0, HELD, DT, 0.01, _own([[3.9995, 4.0008, 2e-5, 1]]))[
        "late"]["own"] == 1
    assert attribute(RT, [], 0, HELD, DT, 0.01, _own([[3.9995, 4.0015, 0.0, -1]]))[
        "late"]["own"] == 1


def test_a_missed_deadline_is_the_plants_if_its_own_work_ran_into_it():
    """The plant's own 1.5 ms spin ending 0.3 ms before a deadline it then missed (the
    window runs from a period before: one starting at the deadline survived: helper-33)."""
    rt = {**RT, "missed_at": [(6.0, 0.0008)], "missed_deadlines": 1}
    got = attribute(rt, [], 0, HELD, DT, 0.01, _own(plant=[[5.9982, 5.9997, 0.0015, 0]]))
    assert got["missed"]["own"] == 1


def test_stretches_counted_and_not_kept_leave_the_run_unjudged():
    """A log that counted more slow stretches than it kept (past own_time.SPANS_KEPT) cannot
    clear anything after its last kept span: the run is not judged, nor measured again (an
    outside tester filled the controller's log at start-up and its bug then passed 8 of 10
    runs, helper-33)."""
    empty = {"spans": [], "slow": 0}
    ctrl = {"own_time": {"answers": empty, "unanswered_at": [], "unanswered": 0,
                         "gaps": {"spans": [[0.1, 0.1005, 1e-5, 1]] * 3, "slow": 12_005}}}
    plant = {"realtime": {"own_time": empty, "own_gaps": empty}}
    got = attribute(RT, [], 0, [], DT, 0.01, OwnTime.of_reports(plant, ctrl, DT))
    assert got["unkept"] == 12_002
    assert any("cannot be judged" in m for m in judged(got)) and not retry_allowed(got)
    kept = {"own_time": {**ctrl["own_time"], "gaps": {"spans": [], "slow": 0}}}
    assert attribute(RT, [], 0, [], DT, 0.01, OwnTime.of_reports(plant, kept, DT))[
        "unkept"] == 0


def test_a_probe_stall_excuses_only_what_it_overlaps_to_the_edge():
    """[due - the probe's sleep, due + late]: a stall far from the span excuses nothing,
    one touching its edges does (mutants of the search's bounds and of the edges survived
    the full cosmic-ray run, 198 of 245 killed)."""
    from lvvactl.hil.stalls import PROBE_SLEEP_S
    s = [(1.0, 0.001), (5.0, 0.001)]
    assert not stalled_between(s, 3.0, 3.1)          # between the two, touching neither
    assert not stalled_between(s, 5.002, 6.0)        # after the last
    assert stalled_between(s, 1.0 + 0.001, 2.0)      # begins as the first's delay ends
    assert stalled_between(s, 0.5, 1.0 - PROBE_SLEEP_S)  # ends as its sleep began
    assert stalled_between(s, 4.0, 5.0005)


def test_chance_is_a_share_of_the_run_wherever_the_run_starts():
    assert chance([(11.0, 0.001)], 10.0, 12.0, 0.0005, 0.0005) == pytest.approx(0.00125)


def test_the_bounds_and_the_blind_share_are_limits_a_run_may_reach():
    def run(late: int, missed: int, ticks: int) -> dict:
        return {"ticks": ticks, "late": {"unexplained": late, "own": 0},
                "missed": {"unexplained": missed, "own": 0},
                "faults": {"unexplained": 0, "own": 0, "all": 0}}

    assert judged(run(late=10, missed=10, ticks=4000)) == []  # exactly 0.25 %: within
    at = {**run(0, 0, 4000), "chance": 0.2, "fault_chance": 0.2}
    assert not spoiled(at)  # exactly CHANCE_MAX: still says something


def test_a_stretch_of_the_loops_own_starting_as_a_window_ends_still_counts():
    own = _own([[4.0 + DT, 4.003, 0.002, 0]])  # starts exactly as the window closes
    assert attribute(RT, [], 0, HELD, DT, 0.01, own)["late"]["own"] == 1


# The host's own time (stalls.held_on_every_cpu): on this VM an answer of 0.35 ms was charged
# 1-13 ms of CPU in the host's waves, with no steal to show it; the host then held the probes
# on every CPU at once. A loop's own system call (the kernel is booted preempt=none) holds
# its own CPU's probe only: judged its own, as ever.
WAVE = [[(2.0, 0.003)], [(2.0008, 0.0015)]]  # cpu0 held 3 ms at 2 s, cpu1 1.5 ms meanwhile


def test_an_answer_charged_the_time_the_host_held_every_cpu_is_the_hosts():
    answer = [(1.9995, 2.0035, 0.0032, 0)]  # 3.2 ms of CPU in 4 ms: 2.3 ms over its budget
    got = attribute(RT, [], 0, sorted(WAVE[0] + WAVE[1] + HELD), DT, 0.01,
                    OwnTime(answer, [], 0, [], DT, per_cpu=WAVE))
    assert got["late"]["own"] == 0 and got["host_stretches"] == 1
    assert judged(got) == []
    # blind, a stretch meets every CPU held at once in 2.0008-2.0023 only: 1.5 ms of 10 s
    assert got["every_cpu_chance"] == pytest.approx(0.0015 / 10)


@pytest.mark.parametrize("why, answer, per_cpu", [
    # one CPU held: what the loop's own 20 MB write does to the probe beside it
    ("one cpu", [(1.9995, 2.0035, 0.0032, 0)], [WAVE[0], []]),
    ("one cpu, the other held elsewhere", [(1.9995, 2.0035, 0.0032, 0)],
     [WAVE[0], [(3.0, 0.002)]]),
    # both held, but for less than what the answer used over its budget
    ("too short", [(1.9995, 2.0065, 0.0062, 0)], WAVE),
    # blocked of its own accord: a sleep is the loop's, whatever the host did
    ("slept", [(1.9995, 2.0035, 0.0032, 1)], WAVE),
    # more CPU than wall time: a second thread of the node ran beside it (two of its threads
    # in system calls at once would hold both probes)
    ("two threads", [(1.9995, 2.0025, 0.0041, 0)], WAVE),
])
def test_an_answer_the_host_did_not_hold_every_cpu_through_stays_the_loops(why, answer,
                                                                          per_cpu):
    got = attribute(RT, [], 0, HELD, DT, 0.01, OwnTime(answer, [], 0, [], DT,
                                                        per_cpu=per_cpu))
    assert got["late"]["own"] == 1 and got["host_stretches"] == 0, why
    assert judged(got) and not retry_allowed(got), why


def test_a_host_holding_every_cpu_most_of_the_run_spoils_it():
    busy = [[(k * 0.001, 0.0008) for k in range(10_000)]] * 2
    got = attribute(RT, [], 0, [], DT, 0.01, OwnTime([], [], 0, [], DT, per_cpu=busy))
    assert got["every_cpu_chance"] == pytest.approx(0.8) and spoiled(got)  # held 0.8 ms in 1
    assert stalls.chance_every_cpu([[(1.0, 0.001)], []], 0.0, 2.0) == 0.0
    assert stalls.chance_every_cpu([[(1.0, 0.001)]], 0.0, 2.0) == 0.0  # one CPU: never


# helper-42's attacks on the excuse (an outside tester, from the README's claim alone): each
# had excused a bug's stretch as the host's
SPIN = (1.0, 1.004, 0.004, 0)  # 4 ms of the loop's own CPU: 3.1 ms over its budget


@pytest.mark.parametrize("why, span, per_cpu", [
    # each CPU held inside the stretch, never at the same moment (the probe's sleep before a
    # due time had counted as held)
    ("never at once", (1.0, 1.01, 0.01, 0), [[(1.0005, 0.0091)], [(1.0102, 0.0003)]]),
    # the same 2 ms listed twice, or two overlapping holds, had been summed (4 ms, 3.8 ms)
    ("listed twice", SPIN, [[(1.0, 0.002), (1.0, 0.002)], [(1.0, 0.002)]]),
    ("overlapping", SPIN, [[(1.0, 0.002), (1.0005, 0.0018)], [(1.0, 0.002)]]),
    # one CPU: its probe held is what the loop's own system call does
    ("one cpu", SPIN, [[(1.0, 0.004)]]),
    # figures that are not numbers: nothing can be known from them
    ("nan cpu", (1.0, 1.004, float("nan"), 0), [[(1.0, 0.004)], [(1.0, 0.004)]]),
    ("inf", (1.0, 1.004, float("inf"), 0), [[(1.0, float("inf"))], [(1.0, float("inf"))]]),
    # a voluntary-switch count that is not a whole 0 is a switch
    ("vol 0.5", (1.0, 1.004, 0.004, 0.5), [[(1.0, 0.004)], [(1.0, 0.004)]]),
])
def test_helper42_stretches_of_a_bug_are_never_the_hosts(why, span, per_cpu):
    rt = {**RT, "late_commands": 1, "late_at": [1.003]}
    got = attribute(rt, [], 0, [(1.0, 0.004)], DT, 0.01,
                    OwnTime([span], [], 0, [], DT, per_cpu=per_cpu))
    assert got["host_stretches"] == 0 and got["late"]["own"] == 1, why
    assert judged(got), why


def test_every_cpu_at_once_agrees_with_a_clock_sampled_by_brute_force():
    """chance_every_cpu's walk along the CPUs' merged holds, against a fine grid of moments
    marked held per CPU (an expectation that shares none of its interval arithmetic)."""
    import numpy as np

    rng = np.random.default_rng(7)
    grid = np.linspace(0.0, 1.0, 200_001)
    for cpus in (2, 3, 2):
        per_cpu, held = [], []
        for _ in range(cpus):
            due = np.sort(rng.uniform(0.0, 1.0, 40))
            late = rng.uniform(1e-3, 3e-2, 40)
            per_cpu.append(np.c_[due, late].tolist())
            m = np.zeros(grid.size, bool)
            for d, x in zip(due, late, strict=True):
                m |= (grid >= d) & (grid < d + x)
            held.append(m)
        brute = np.logical_and.reduce(held).mean()
        assert stalls.chance_every_cpu(per_cpu, 0.0, 1.0) == pytest.approx(brute, abs=2e-5)


# The host excuse's edges, each a survivor of tools/mutate.py on this module (binary-exact
# figures where a tie is the point: 2**-9 s is 1.953125 ms, exactly)
T0, H = 1024.0, 2.0 ** -9  # a perf_counter stamp of a run, not 0: e - a is not e + a


def _host(span, per_cpu, rest=()) -> OwnTime:
    return OwnTime([span, *rest], [], 0, [], DT, per_cpu=per_cpu)


def test_a_stretch_charged_exactly_its_wall_time_may_be_the_hosts_and_a_hair_more_not():
    both = [[(T0, 2 * H)], [(T0, 2 * H)]]
    assert _host((T0, T0 + H, H, 0), both).host == 1  # cpu == wall: one thread
    assert _host((T0, T0 + H, H + 1e-9, 0), both).host == 0  # more: a second thread


def test_more_cpu_than_wall_is_the_loops_with_every_cpu_held_throughout():
    """The host held both CPUs the whole 3 ms, longer than the excess: only the 3.2 ms of CPU
    in 3 ms of wall (a second thread) keeps it the loop's."""
    own = _host((2.0, 2.003, 0.0032, 0), WAVE)
    assert own.host == 0 and len(own.spans) == 1
    assert _host((2.0, 2.003, 0.0029, 0), WAVE).host == 1  # the same within its wall time


def test_every_stretch_is_judged_past_one_within_budget_and_past_one_excused():
    ok = (T0 - 1.0, T0 - 0.9998, 0.0001, 0)  # 0.1 ms of CPU: within budget
    spin = (T0 + 1.0, T0 + 1.004, 0.004, 0)  # the loop's own, nothing held there
    both = [[(T0, 2 * H)], [(T0, 2 * H)]]
    assert len(_host(ok, both, [spin]).spans) == 1
    own = _host((T0, T0 + H, H, 0), both, [spin])  # the host's first, the loop's after
    assert own.host == 1 and len(own.spans) == 1


def test_holds_that_only_touch_are_not_at_once():
    cpu0, cpu1 = [(T0, H)], [(T0 + H, H)]  # cpu0 held until T0 + H, cpu1 from then on
    assert not stalls.held_on_every_cpu([cpu0, cpu1], T0, T0 + 2 * H, 0.0)
    assert stalls.chance_every_cpu([cpu0, cpu1], T0, T0 + 2 * H) == 0.0
    assert stalls.held_on_every_cpu([cpu0, [(T0 + H / 2, H)]], T0, T0 + 2 * H, 0.0)


def test_a_hold_exactly_the_excess_is_enough_and_three_cpus_count_as_every_cpu():
    both = [[(T0, H)], [(T0, H)]]
    assert stalls.held_on_every_cpu(both, T0, T0 + H, H)  # held H, H needed
    assert not stalls.held_on_every_cpu(both, T0, T0 + H, H + 1e-9)
    three = [[(T0, H)]] * 3
    assert stalls.held_on_every_cpu(three, T0, T0 + H, H / 2)
    assert not stalls.held_on_every_cpu([[(T0, H)], [(T0, H)], []], T0, T0 + H, H / 2)


@pytest.mark.parametrize("t_from, t_to, need", [
    (T0, float("inf"), 0.0),        # a stretch with no end: nothing can be known
    (float("-inf"), T0 + H, 0.0),   # nor with no start
    (T0, T0 + H, float("-inf")),    # an excess of minus infinity is always met
    (T0, T0 + H, float("nan")),
])
def test_no_excuse_on_a_stretch_or_an_excess_that_is_not_finite(t_from, t_to, need):
    both = [[(T0, 4 * H)], [(T0, 4 * H)]]
    assert not stalls.held_on_every_cpu(both, t_from, t_to, need)


def test_the_every_cpu_share_is_of_the_span_given_and_none_of_an_empty_one():
    both = [[(3.0, 0.5)], [(3.25, 0.5)]]  # both held 3.25-3.5: 0.25 s of the 2 s 2.0-4.0
    assert stalls.chance_every_cpu(both, 2.0, 4.0) == 0.125
    assert stalls.chance_every_cpu(both, 3.0, 3.0) == 0.0  # no span: no share (not 0 / 0)
    assert stalls.chance_every_cpu(both, 4.0, 2.0) == 0.0


def test_holds_outside_the_stretch_add_nothing_to_what_it_held():
    """Only holds inside count, and only their part inside: one before, one after, one
    across each edge."""
    cpu = [(T0 - 0.01, 0.002), (T0 - H / 2, H), (T0 + 3 * H, 2 * H), (T0 + 0.01, 0.002)]
    assert stalls._held(cpu, T0, T0 + 4 * H) == [(T0, T0 + H / 2), (T0 + 3 * H, T0 + 4 * H)]


def test_what_no_own_time_was_given_for_counts_nothing_of_it():
    got = attribute(RT, [], 0, HELD, DT, 0.01)
    assert got["unkept"] == 0 and got["host_stretches"] == 0
    assert got["every_cpu_chance"] == 0.0


def test_the_every_cpu_share_spoils_a_run_above_its_bound_only():
    u = attribute(RT, [], 0, [], DT, 0.01, _own())
    assert not spoiled({**u, "every_cpu_chance": stalls.CHANCE_MAX})
    assert spoiled({**u, "every_cpu_chance": stalls.CHANCE_MAX + 1e-9})
    assert not spoiled({k: v for k, v in u.items() if k != "every_cpu_chance"})


@pytest.mark.parametrize("unechoed, drops, lost", [
    (3, None, 3),  # no socket counter: every unechoed command lost
    (3, 0, 3), (3, 1, 2), (1, 3, 0),  # the socket dropped more echoes than went missing
])
def test_a_command_sent_and_never_on_the_bus_is_the_nodes(unechoed, drops, lost):
    span = {"slow": 0, "spans": []}
    ct = {"own_time": {"answers": span, "unanswered_at": [], "unanswered": 0,
                       "unechoed": unechoed, "socket_drops": drops}}
    rt = {"realtime": {"own_time": span}}
    assert OwnTime.of_reports(rt, ct, DT).untimed == lost
