"""A run's misses held against the idle probes' stalls (hil/stalls.py): a miss is the
machine's only where a probe was held at the same moment; everything else is the code's."""

from __future__ import annotations

import doctest

from lvvactl.hil import stalls
from lvvactl.hil.stalls import attribute, stalled_between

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
          "late_commands": 2, "late_at": [2.0005, 4.0]}
    s = [(2.0002, 0.0004)]  # one stall at 2 s
    got = attribute(rt, fault_at=[2.015, 7.0], counted_faults=3, stalls=s, dt=DT,
                    feedback_timeout_s=0.01)
    # missed: 3.0 unexplained, and the one beyond the timed list; late: 4.0; faults: 7.0 and
    # the one beyond the timed list (2.015 is 15 ms after the stall: within two timeouts)
    assert got["missed"] == {"all": 3, "unexplained": 2}
    assert got["late"] == {"all": 2, "unexplained": 1}
    assert got["faults"] == {"all": 3, "unexplained": 2}
    assert attribute(rt, [2.015], 1, [], DT, 0.01)["faults"]["unexplained"] == 1
