"""The flags' ranges (commands/ranges.py) are typed there so that `lvvactl --help` loads no
numba and no DBC; each number is held here to the place it comes from."""

from __future__ import annotations

import argparse

import pytest

from lvvactl.commands import ranges as R
from lvvactl.controller.gains import ControllerGains
from lvvactl.hil.scenario import Scenario
from lvvactl.plant.drive import Drive
from lvvactl.plant.mechanics import Mechanics
from lvvactl.plant.params import Numerics
from lvvactl.protocol import frames, nmt
from lvvactl.schema import bounds_of
from lvvactl.tuning.batch import MAX_DELAY_TICKS


def test_each_typed_number_is_its_origin_s():
    assert bounds_of(Scenario, "duration_s")[1] == R.MAX_DURATION_S
    assert R.HEARTBEAT_PERIOD_S == nmt.HEARTBEAT_PERIOD_S
    assert R.REJOIN_WAIT_S == nmt.REJOIN_WAIT_S
    assert bounds_of(Scenario, "record_every")[1] == R.RECORD_EVERY_MAX
    assert bounds_of(Numerics, "step_s")[:2] == R.STEP_S
    assert bounds_of(Drive, "current_loop_hz")[1] == R.CURRENT_LOOP_MAX_HZ
    assert bounds_of(ControllerGains, "control_rate_hz")[1] == R.CONTROL_RATE_MAX_HZ
    assert bounds_of(ControllerGains, "vel_filter_hz")[:2] == R.VEL_FILTER_HZ
    assert R.MAX_DELAY_TICKS == MAX_DELAY_TICKS
    assert R.CURRENT_MAX_A == frames.CURRENT_MAX_A
    assert bounds_of(Drive, "supply_V")[1] == R.SUPPLY_MAX_V
    assert pytest.approx(1e3 * bounds_of(Mechanics, "stop_position_m")[1]) == R.STOP_MAX_MM
    assert R.TIME_MAX_S == frames.TIME_MAX_S


def test_every_range_says_where_it_comes_from():
    found = [v for v in vars(R).values() if isinstance(v, R.Range)]
    assert len(found) > 30
    for r in found:
        assert r.lo <= r.hi and len(r.source) > 10, r


@pytest.mark.parametrize("text,ok", [("1", True), ("1e3", True), ("2.5", False), ("nan", False),
                                     ("inf", False), ("-1", False), ("", False), ("0x10", False),
                                     ("99999999999999999999", False)])
def test_a_whole_number_is_one(text, ok):
    import argparse

    r = R.Range(0, 10**6, "", "test", whole=True)
    if ok:
        assert r.parse(text) == float(text) and isinstance(r.parse(text), int)
    else:
        with pytest.raises(argparse.ArgumentTypeError):
            r.parse(text)


def test_help_stays_quick_to_load():
    """`lvvactl --help` imports every command module: ranges must not pull numba or the DBC."""
    import subprocess
    import sys

    code = ("import sys, lvvactl.cli; lvvactl.cli.build_parser(); "
            "print(int('numba' in sys.modules), int('cantools' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60).stdout.split()
    assert out == ["0", "0"], out


@pytest.mark.parametrize("text", ["1_0", "\u0665", " 5", "5 ", "0x10", "1e3x", "1,5"])
def test_a_number_is_ascii_digits_as_people_type_them(text):
    """Python's float() takes 1_0, Unicode digits and blanks; the outside attack had them
    accepted as flag values (issue 18)."""
    with pytest.raises(argparse.ArgumentTypeError, match="is not a number"):
        R.DURATION.parse(text)
    assert R.DURATION.parse("+1.5e0") == 1.5


def test_new_rigs_datasheet_ranges_are_the_plant_files_bounds():
    """new-rig's numbers are typed in ranges.py (--help loads no numba): each must be the
    bound of the file key it sets, ends and openness alike (a Range built from the schema)."""
    import dataclasses

    from lvvactl.controller.gains import ControllerGains
    from lvvactl.plant.coil import CoilBranch
    from lvvactl.plant.drive import Drive
    from lvvactl.plant.effects import ExtraForces
    from lvvactl.plant.encoder import Encoder
    from lvvactl.plant.gas import GasLoad
    from lvvactl.plant.mechanics import Mechanics
    from lvvactl.plant.params import PlantParams

    fields = {"resistance": (CoilBranch, "resistance_ohm"),
              "inductance": (CoilBranch, "inductance_H"),
              "force_constant": (CoilBranch, "force_constant_N_per_A"),
              "back_emf": (CoilBranch, "force_constant_N_per_A"),
              "mass": (Mechanics, "moving_mass_kg"), "stroke": (Mechanics, "stop_position_m"),
              "supply": (Drive, "supply_V"), "current_limit": (Drive, "current_limit_A"),
              "continuous_current": (ControllerGains, "continuous_current_A"),
              "encoder": (Encoder, "resolution_m"), "valve_area": (PlantParams, "valve_area_m2"),
              "pressure": (GasLoad, "pressure_difference_Pa"),
              "control_rate": (ControllerGains, "control_rate_hz"),
              "spring": (ExtraForces, "spring_N_per_m"), "preload": (ExtraForces, "constant_N")}
    for flag, (cls, name) in fields.items():
        r = R.NEW_RIG[flag]
        m = next(f for f in dataclasses.fields(cls) if f.name == name).metadata
        lo, hi, _ = bounds_of(cls, name)
        if flag == "spring":   # a return spring: from 0, the file's upper end
            lo = 0.0
        else:
            assert r.lo_open == (m.get("ge") is None and m.get("gt") is not None), flag
        assert (r.lo, r.hi) == (lo, hi), (flag, (r.lo, r.hi), (lo, hi))
        assert r.hi_open == (m.get("le") is None and m.get("lt") is not None), flag
    assert set(R.NEW_RIG) == {*fields, "rise_time", "lift"}
