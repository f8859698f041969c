"""A run's misses held against the idle probes' stalls (hil/stalls.py): a miss is the
machine's only where a probe was held at the same moment; everything else is the code's."""

from __future__ import annotations

import doctest

import pytest

from lvvactl.hil import stalls
from lvvactl.hil.stalls import attribute, chance, stalled_between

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
    assert got["missed"] == {"all": 3, "unexplained": 2}
    assert got["late"] == {"all": 2, "unexplained": 1}
    assert got["faults"] == {"all": 3, "unexplained": 2}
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
