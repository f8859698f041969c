"""Issue 19's plant effects over the bus: the plant node runs the same compiled tick, so a
lockstep run equals the in-process loop sample for sample with every one of them on."""

from __future__ import annotations

import dataclasses

import numpy as np

from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.lockstep import run_over_bus
from lvvactl.plant.params import load_plant


def _coils(name: str, **extra) -> list[dict]:
    return [dict(dataclasses.asdict(b), **extra) for b in load_plant(name).coils]


def test_lockstep_equals_the_inprocess_loop_with_issue_19_effects_on(leg) -> None:
    fx = {"saturation_current_A": 12.0, "eddy_resistance_ohm": 60.0,
          "eddy_time_constant_s": 2e-4, "eddy_coupling": 0.6}
    over = {
        "exhaust": {"coils": _coils("exhaust", **fx),
                    "extra_forces": {"tight_spot_N": 3.0, "tight_spot_start_m": 0.0025,
                                     "tight_spot_end_m": 0.004, "tight_spot_edge_m": 3e-4},
                    "sensors": {"position": {"interpolation_error_m": 4e-6,
                                             "interpolation_pitch_m": 5e-4}}},
        "intake": {"coils": _coils("intake", **fx, eddy_force_share=0.0)},
    }
    valves = [dataclasses.replace(v, plant_overrides=over[v.name]) for v in leg.valves]
    sc = dataclasses.replace(leg, valves=valves, duration_s=0.1)
    res = run_over_bus(sc)
    inproc = run_scenario(sc)
    assert all(np.array_equal(inproc[k].data, res.traces[k].data) for k in inproc)
    for name, tr in inproc.items():
        assert tr["x"].max() > 5e-3, name              # the openings happened
    base = run_scenario(dataclasses.replace(leg, duration_s=0.1))
    for name in inproc:                                 # and the effects were on
        assert not np.array_equal(inproc[name]["i"], base[name]["i"]), name
