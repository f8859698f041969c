"""Loop design from targets, and the refusal of targets no design can reach."""

from __future__ import annotations

import dataclasses

import pytest

from lvvactl.errors import ConfigError
from lvvactl.tuning.design import Targets, check_targets, current_gains, design, loop_margins
from lvvactl.tuning.limits import check_lift_time, demand, rise_limits
from lvvactl.tuning.loops import build_loops


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_current_gains_are_what_the_plant_files_say_tune_wrote(bases, valve):
    """The shipped drive gains cite 'lvvactl tune, 1 kHz, pole-zero cancellation'."""
    d = bases[valve].plant.drive
    kp, ki = current_gains(bases[valve].plant, 1000.0)
    assert kp == pytest.approx(d.current_kp_V_per_A, rel=1e-3)
    assert ki == pytest.approx(d.current_ki_V_per_A_s, rel=1e-3)


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_design_crosses_over_at_the_targets_with_margins(bases, points, valve):
    b = bases[valve]
    t = Targets(velocity_hz=120.0, position_ratio=4.0)
    plant, g = design(b.plant, b.gains, points[valve]["hold"], t)
    ms = loop_margins(build_loops(plant, g, points[valve]["hold"]))
    assert ms["velocity"].crossover_hz == pytest.approx(120.0, rel=1e-3)
    assert ms["position"].crossover_hz == pytest.approx(30.0, rel=1e-3)
    assert all(m.meets(45.0, 6.0) for m in ms.values())
    assert g.acc_ff_A_s2_per_m == pytest.approx(b.plant.mechanics.moving_mass_kg /
                                                b.plant.coils[0].force_constant_N_per_A)


@pytest.mark.parametrize("change,where,words", [
    ({"current_hz": 1500.0}, "--current-bw", "allows at most"),
    ({"current_hz": 8000.0}, "--current-bw", "Nyquist"),
    ({"velocity_hz": 400.0}, "--velocity-bw", "allow at most"),
    ({"velocity_hz": 1600.0}, "--velocity-bw", "Nyquist"),
    ({"position_ratio": 1.0}, "--position-ratio", "at least"),
])
def test_impossible_bandwidths_name_the_binding_constraint(bases, points, change, where, words):
    b = bases["exhaust"]
    with pytest.raises(ConfigError) as err:
        check_targets(b.plant, b.gains, points["exhaust"]["hold"],
                      dataclasses.replace(Targets(), **change))
    assert err.value.where == where
    assert words in err.value.reason and "\n" not in str(err.value)


def test_the_reported_bandwidth_limit_is_the_edge(bases, points):
    """Just below the limit the error names is accepted; the target beyond it is not."""
    b = bases["intake"]
    op = points["intake"]["hold"]
    with pytest.raises(ConfigError) as err:
        check_targets(b.plant, b.gains, op, Targets(current_hz=1500.0))
    top = float(err.value.reason.split("at most ")[1].split(" Hz")[0])
    check_targets(b.plant, b.gains, op, Targets(current_hz=0.98 * top))


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_lift_time_out_of_reach_names_the_limit(bases, valve):
    b = bases[valve]
    lim = rise_limits(b.plant, b.gas, b.gains, b.lift_m, 15.0, 60.0)
    # feed-forward demand at the shortest rise sits on the binding limit
    d = demand(b.plant, b.gas, b.gains, b.lift_m, lim.shortest_s)
    on_limit = d.peak_voltage_V if lim.binding == "voltage" else d.peak_current_A
    assert on_limit == pytest.approx(60.0 if lim.binding == "voltage" else 15.0, rel=1e-3)
    t_min = lim.shortest_s * lim.lift_time_fraction
    check_lift_time(lim, 1.01 * t_min, b.lift_m, b.gas, 15.0, 60.0)
    with pytest.raises(ConfigError) as err:
        check_lift_time(lim, 0.9 * t_min, b.lift_m, b.gas, 15.0, 60.0)
    assert ("60 V supply" if lim.binding == "voltage" else "15 A current") in err.value.reason
    # a weaker supply moves the bound and the wording
    weak = rise_limits(b.plant, b.gas, b.gains, b.lift_m, 2.0, 60.0)
    assert weak.shortest_s > lim.shortest_s and weak.binding == "current"
