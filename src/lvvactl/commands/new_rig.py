"""`lvvactl new-rig`: a plant file, a gains file and a scenario for your own actuator, from a
datasheet's numbers.

Every value written says where it comes from: `source: datasheet (--flag)` for what was given,
`assumed: ...` with the reason for every default, `derived: ...` with the formula for what
follows from the others (the current loop's gains from L and R, the velocity loop's from the
mass and kf, the trigger's rise time from the peak force). Each number is checked against
the same physical range the plant file's loader holds (one place: the schema's bounds), and
the written set is then loaded as `lvvactl run` would load it (plant, gains, scenario, the
loop's stability on this motor, the trigger against the position limit), so what new-rig
writes runs.

    lvvactl new-rig myvalve --resistance 4.2 --inductance 2.1e-3 --force-constant 18 \\
        --mass 0.3 --stroke 8e-3 --out rigs/
    lvvactl run rigs/myvalve-scenario.yaml
    lvvactl tune myvalve --scenario rigs/myvalve-scenario.yaml --out rigs/tuned
    lvvactl run rigs/myvalve-scenario.yaml --gains rigs/tuned
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from lvvactl.commands import ranges
from lvvactl.commands.checks import path_arg
from lvvactl.commands.common import add_check_arg
from lvvactl.errors import ConfigError

# what each flag sets in the files written: a refusal of the written set names the flag
FLAGS = {
    "resistance": ("coils[0].resistance_ohm", "ohm", "coil resistance at 20 C"),
    "inductance": ("coils[0].inductance_H", "H", "coil inductance"),
    "force_constant": ("coils[0].force_constant_N_per_A", "N/A", "force constant kf"),
    "back_emf": ("coils[0].back_emf_V_s_per_m", "V s/m", "back-EMF constant kb (default: "
                 "kf, the same constant in SI)"),
    "mass": ("mechanics.moving_mass_kg", "kg", "moving mass (coil, rod, valve)"),
    "stroke": ("mechanics.stop_position_m", "m", "travel from the seat to the open stop"),
    "spring": ("extra_forces.spring_N_per_m", "N/m", "return spring rate (default: none)"),
    "preload": ("extra_forces.constant_N", "N", "spring preload, + toward open "
                "(default: none)"),
    "supply": ("drive.supply_V", "V", "drive supply (default: 60, the paper's)"),
    "current_limit": ("drive.current_limit_A", "A", "drive peak current (default: 15, the "
                      "paper's)"),
    "continuous_current": ("continuous_current_A", "A", "drive continuous current (default: "
                           "0.4 of the peak, the ACJ-055-18's 6 of 15 A)"),
    "encoder": ("encoder.resolution_m", "m", "encoder resolution (default: 1e-6)"),
    "valve_area": ("valve_area_m2", "m2", "area the gas pressure acts on (default: none)"),
    "pressure": ("gas.pressure_difference_Pa", "Pa", "gas pressure difference at opening "
                 "(default: none; needs --valve-area)"),
    "lift": ("sequence.events[0].lift_m", "m", "the scenario's opening (default: 0.75 of "
             "the position limit, 0.3 mm short of the stop)"),
    "rise_time": ("sequence.events[0].rise_time_s", "s", "the opening's rise (default: 2.5 x "
                  "the minimum at half the peak force, and at least two periods of the "
                  "velocity loop)"),
    "control_rate": ("control_rate_hz", "Hz", "position/velocity loop rate (default: 3000, "
                     "a Copley drive's)"),
}

PAPER = "the paper's exhaust valve (plant/exhaust.yaml)"
D = "derived: "        # a value worked out from the others (the formula follows)
# the shipped gains' velocity loop, at most a tenth of the rate (3 kHz: 150 Hz; the shipped
# 1 kHz gains: 100 Hz)
VEL_BW_HZ = 150.0
NYQUIST_SHARE = 0.45  # a velocity filter just below half the control rate
# the opening's rise is at least this many periods of the velocity loop: at 1 kHz (a 100 Hz
# loop) the force-derived 14.3 ms of a paper-like rig seated at 0.28 m/s, 20 ms at 0.02
# (measured, new-rig --control-rate 1000 --rise-time); at 3 kHz (150 Hz: 13.3 ms) the
# force-derived rise of the paper-like rig (14.3 ms) stays the longer, unchanged
RISE_VEL_CYCLES = 2.0
CURRENT_BW_HZ = 1000.0  # the shipped current loops' bandwidth (pole-zero cancellation)
PEAK_SHARE = 0.5       # of the peak force the trigger plans with: the rest for gas, friction,
# the spring and the loop's own corrections (the paper's exhaust opening peaks at 7 % of it,
# its intake at 41 %)


def _flag_ranges() -> dict[str, ranges.Range]:
    """Each datasheet flag's range: the plant file's own bound for the key it sets (typed in
    commands/ranges.py, held equal to the schema by tests/test_flag_ranges.py)."""
    return dict(ranges.NEW_RIG)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "new-rig", help="write a plant, gains and scenario file for your own actuator",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
        epilog="Then: lvvactl run DIR/NAME-scenario.yaml; lvvactl tune NAME --scenario "
        "DIR/NAME-scenario.yaml --out DIR/tuned; lvvactl run DIR/NAME-scenario.yaml --gains "
        "DIR/tuned; lvvactl validate RECORD.csv --model DIR/NAME.yaml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", help="the rig's and its valve's name: letters, digits, - and _, "
                   "starting with a letter or digit, at most 64 characters")
    req = p.add_argument_group("datasheet (required)")
    opt = p.add_argument_group("datasheet (optional; the default is said in the file)")
    rs = _flag_ranges()
    for flag, (_, unit, what) in FLAGS.items():
        group = req if flag in ("resistance", "inductance", "force_constant", "mass",
                                "stroke") else opt
        group.add_argument("--" + flag.replace("_", "-"), type=rs[flag].type(),
                           required=group is req, metavar=unit.upper().replace(" ", ""),
                           help=f"{what} [{unit}] ({rs[flag]})")
    p.add_argument("--out", type=path_arg, default=Path("."),
                   help="folder for NAME.yaml, NAME-gains.yaml, NAME-scenario.yaml (default: .)")
    p.add_argument("--force", action="store_true", help="overwrite files already there")
    add_check_arg(p)
    p.set_defaults(func=run)


def _given(flag: str) -> dict:
    return {"source": f"datasheet (lvvactl new-rig --{flag.replace('_', '-')})"}


def _value(args: argparse.Namespace, flag: str, default: float, why: str) -> dict:
    v = getattr(args, flag)
    return {"value": float(v), **_given(flag)} if v is not None else \
        {"value": float(default), "assumed": why}


def plan(args: argparse.Namespace) -> dict[str, dict]:
    """The three documents (plant, gains, scenario) the numbers make, before any is written."""
    name = args.name
    m, kf, L, R = args.mass, args.force_constant, args.inductance, args.resistance
    stop = args.stroke
    r0 = 0.2     # the shipped drives' R0, middle of the paper's 0.075-0.4 ohm
    i_pk = args.current_limit if args.current_limit is not None else 15.0
    supply = args.supply if args.supply is not None else 60.0
    rate = args.control_rate if args.control_rate is not None else 3000.0
    wc = 2 * math.pi * CURRENT_BW_HZ
    wv = 2 * math.pi * min(VEL_BW_HZ, rate / 10.0)
    res = args.encoder if args.encoder is not None else 1e-6
    k_seat = 2.0e6
    c_seat = 0.4 * 2.0 * math.sqrt(k_seat * m)
    area = args.valve_area
    extra: dict = {}
    if args.spring:
        extra["spring_N_per_m"] = {"value": float(args.spring), **_given("spring")}
    if args.preload:
        extra["constant_N"] = {"value": float(args.preload), **_given("preload")}
    plant = {
        "name": name,
        "description": f"{name}: one valve on one voice coil motor (lvvactl new-rig).",
        "sources": {"datasheet": "the numbers given to lvvactl new-rig (source: each value)",
                    "defaults": f"assumed values follow {PAPER}; measure them and run "
                    "`lvvactl validate` on a record of the rig"},
        "mechanics": {
            "moving_mass_kg": {"value": float(m), **_given("mass")},
            "stop_position_m": {"value": float(stop), **_given("stroke")},
            "contact_stiffness_N_per_m": {"value": k_seat, "assumed": f"as {PAPER}"},
            "contact_damping_N_s_per_m": {
                "value": round(c_seat, 3),
                "source": D + "0.4 of critical damping for this mass and the seat's stiffness"},
        },
        "valve_area_m2": {"value": float(area), **_given("valve_area")} if area is not None
        else {"value": 1e-4, "assumed": "no gas load given (the scenario has none); a 11 mm "
              "bore's area, only used if a scenario adds a pressure"},
        "coils": [{
            "resistance_ohm": {"value": float(R), **_given("resistance")},
            "inductance_H": {"value": float(L), **_given("inductance")},
            "force_constant_N_per_A": {"value": float(kf), **_given("force_constant")},
            "back_emf_V_s_per_m": _value(args, "back_emf", kf, "kb = kf (one constant in SI)"),
        }],
        "force_constant_profile": {"position_m": [], "scale": []},
        "drive": {
            "resistance_ohm": {"value": r0, "assumed": "the paper's 0.075-0.4 ohm (FETs "
                               "plus sense resistor); middle of the range"},
            "supply_V": _value(args, "supply", supply, "the paper's 60 V supply"),
            "current_limit_A": _value(args, "current_limit", i_pk, "the paper's 15 A"),
            "current_loop_hz": {"value": 15000.0, "assumed": "a Copley drive's current loop"},
            "current_kp_V_per_A": {"value": round(wc * L, 6), "source": D +
                                   "current loop at 1 kHz by pole-zero cancellation: wc*L"},
            "current_ki_V_per_A_s": {"value": round(wc * (R + r0), 3), "source": D +
                                     "current loop at 1 kHz: wc*(R + R0)"},
        },
        "friction": {
            "static_N": {"value": 0.3, "assumed": f"as {PAPER}"},
            "dynamic_N": {"value": 0.25, "assumed": f"as {PAPER}"},
            "stribeck_a1": {"value": 12.0, "assumed": f"as {PAPER}"},
            "stribeck_a2_m_per_s2": {"value": 0.1, "assumed": f"as {PAPER}"},
            "seal_coefficient": {"value": 0.0, "assumed": "no rod seal given"},
            "rod_diameter_m": {"value": 0.008, "assumed": f"as {PAPER} (no seal: unused)"},
            "seal_contact_length_m": {"value": 0.002, "assumed": f"as {PAPER} (unused)"},
        },
        "extra_forces": extra,
        "encoder": {"resolution_m": _value(args, "encoder", res, "a 1 um linear encoder")},
        # over rigs of this design: the paper's valve's spread, each entry saying so
        "spread": _shipped_spread(),
        "numerics": {"step_s": {"value": 1.0 / 30000.0, "assumed": "two steps a current-loop "
                                "period, as the shipped plants (tests/plant/test_convergence.py"
                                " holds their energy within 0.5 % at it)"}},
    }
    vel_gain = wv * m / kf
    pos_limit = stop - min(3e-4, 0.1 * stop)
    cont = args.continuous_current if args.continuous_current is not None else 0.4 * i_pk
    gains = {
        "name": name,
        "sources": {"design": "lvvactl new-rig: the shipped gains' loop shaping for this "
                    "mass and kf (run `lvvactl tune` to tune them)"},
        "control_rate_hz": _value(args, "control_rate", rate, "a Copley drive's 3 kHz"),
        "pos_gain_1_per_s": {"value": round(wv / 5.0, 3), "source": D + "a fifth of the velocity "
                             "loop's bandwidth"},
        "vel_gain_A_s_per_m": {"value": round(vel_gain, 6), "source": D +
                               f"{wv / 2 / math.pi:g} Hz velocity loop: w*m/kf"},
        "vel_integrator_gain_A_per_m": {"value": round(vel_gain * wv / 4.0, 3),
                                        "source": D + "PI zero at a quarter of the bandwidth"},
        "vel_ff": {"value": 1.0, "assumed": "full velocity feed-forward"},
        "acc_ff_A_s2_per_m": {"value": round(m / kf, 8), "source": D + "m/kf"},
        "vel_filter_hz": {"value": round(min(1000.0, NYQUIST_SHARE * rate), 3), "source": D +
                          "the shipped gains' 1 kHz, at most 0.45 of the control rate (just "
                          "below its Nyquist rate, as the shipped 1 kHz gains' 450 Hz)"},
        "current_limit_A": {"value": float(i_pk), "source": D + "the drive's current limit "
                            "(the plant file's drive.current_limit_A)"},
        "continuous_current_A": _value(args, "continuous_current", cont,
                                       "0.4 of the peak, as the ACJ-055-18's 6 of 15 A"),
        "peak_current_time_s": {"value": 1.0, "assumed": "I2t time at peak, a typical setting"},
        "following_error_limit_m": {"value": round(min(1e-3, stop / 5.0), 9),
                                    "source": D + "a fifth of the stroke, at most 1 mm"},
        "position_limit_m": {"value": round(pos_limit, 9),
                             "source": D + "0.3 mm (at most a tenth of the stroke) short of the "
                             "open stop"},
        "holding_current_A": {"value": 0.04, "assumed": f"as {PAPER}"},
        "seat_band_m": {"value": 2.0e-5, "assumed": "the paper's position error, 0.02 mm"},
        "landing_depth_m": {"value": 2.0e-5, "assumed": "close target 0.02 mm below the seat"},
        "feedback_timeout_s": {"value": round(6.0 / rate, 9), "source": D + "six control periods"},
        "cruise_fraction": {"value": 0.0, "assumed": "as the shipped gains"},
        "jerk_fraction": {"value": 0.3, "assumed": "as the shipped gains"},
        "fault_close_time_s": {"value": 0.05, "assumed": "slow close after a fault"},
    }
    lift = args.lift if args.lift is not None else round(0.75 * pos_limit, 6)
    a_max = PEAK_SHARE * kf * i_pk / m
    rise_force = 2.5 * 2.0 * math.sqrt(lift / a_max)
    rise_loop = RISE_VEL_CYCLES * 2 * math.pi / wv  # the velocity loop must follow it
    rise = args.rise_time if args.rise_time is not None else \
        max(2e-3, math.ceil(max(rise_force, rise_loop) * 1e4) / 1e4)
    hold = max(0.01, rise)
    period = max(0.1, math.ceil(3.0 * (2 * rise + hold) * 100) / 100)
    valve: dict = {"name": name, "node": 1, "plant": f"{name}.yaml", "gains": f"{name}-gains.yaml"}
    if args.pressure:
        valve["gas"] = {"profile": "decay_with_lift", "pressure_difference_Pa":
                        {"value": float(args.pressure), **_given("pressure")},
                        "decay_lift_m": {"value": 2e-4, "assumed": "the paper's 0.2 mm"}}
    scenario = {
        "name": f"{name}-scenario",
        "description": f"{name}: one opening a cycle (lvvactl new-rig).",
        "sources": {
            "lift": ("datasheet (lvvactl new-rig --lift)" if args.lift is not None else
                     "derived: 0.75 of the gains' position limit"),
            "rise": ("datasheet (lvvactl new-rig --rise-time)" if args.rise_time is not None
                     else f"derived: rise {rise * 1e3:g} ms = the longer of 2.5 x the "
                     f"minimum time at {PEAK_SHARE:g} of the peak force (2 sqrt(lift m / (kf "
                     f"I {PEAK_SHARE:g})): {rise_force * 1e3:.3g} ms) and {RISE_VEL_CYCLES:g}"
                     f" periods of the {wv / 2 / math.pi:g} Hz velocity loop "
                     f"({rise_loop * 1e3:.3g} ms)"),
            "timing": "derived: open at 10 ms; hold as long as the rise (at least 10 ms); a "
                      "period of at least 3 x (2 rise + hold) and 100 ms; three cycles, the "
                      "bench averaging cycles 2 and 3"},
        "duration_s": round(3 * period, 6),
        "valves": [valve],
        "sequence": {"period_s": period, "cycles": 3, "events": [
            {"time_s": 0.01, "valve": name, "action": "open", "lift_m": float(lift),
             "rise_time_s": rise, "hold_s": hold}]},
    }
    return {f"{name}.yaml": plant, f"{name}-gains.yaml": gains,
            f"{name}-scenario.yaml": scenario}


def _shipped_spread() -> dict:
    """The shipped exhaust plant's spread (what tune and sweep spread judge gains over), each
    entry marked as taken from it."""
    from lvvactl.plant.params import PACKAGE_DIR as PLANT_DIR
    from lvvactl.schema import read_yaml

    out = {}
    for key, entry in read_yaml(PLANT_DIR / "exhaust.yaml").get("spread", {}).items():
        e = {k: v for k, v in entry.items() if k not in ("assumed", "source")}
        why = entry.get("assumed") or entry.get("source") or ""
        out[key] = {**e, "assumed": f"as {PAPER}: {why}".strip()}
    return out


NAME_MAX = 64   # it names three files, the valve and the scenario: room under any file system's 255


def _check_name(name: str) -> None:
    if len(name) > NAME_MAX:
        raise ConfigError("new-rig NAME", f"{len(name)} characters: at most {NAME_MAX}")
    if not name or not all(c.isascii() and (c.isalnum() or c in "-_") for c in name) \
            or name[0] in "-_":
        raise ConfigError("new-rig NAME", f"{name!r}: letters, digits, - and _ only (it names "
                          "files and the valve)")


def _flag_of(where: str) -> str:
    """Which flags a refusal of the written set comes from."""
    for flag, (key, _, _) in FLAGS.items():
        if where.endswith(key) or f"{key}." in where or where.endswith(key.split(".")[-1]):
            return f" (set by --{flag.replace('_', '-')} or its default)"
    if "-gains.yaml" in where:
        return (" (the gains new-rig derives from --mass, --force-constant, --current-limit, "
                "--continuous-current and --control-rate)")
    if "-scenario.yaml" in where:
        return " (the opening new-rig derives from --lift, --rise-time and --stroke)"
    if where.endswith(".yaml") or ".yaml:" in where:
        return " (the plant new-rig derives from the datasheet's numbers)"
    return ""


def run(args: argparse.Namespace) -> int:
    _check_name(args.name)
    if args.pressure and args.valve_area is None:
        raise ConfigError("--pressure", "needs --valve-area (the area it acts on)")
    docs = plan(args)
    out: Path = args.out
    paths = {n: out / n for n in docs}
    there = [str(p) for p in paths.values() if p.exists()]
    if there and not args.force:
        raise ConfigError(there[0], "exists; --force overwrites")
    lift = docs[f"{args.name}-scenario.yaml"]["sequence"]["events"][0]["lift_m"]
    res = docs[f"{args.name}.yaml"]["encoder"]["resolution_m"]["value"]
    if lift / res < 20:
        raise ConfigError("--encoder", f"{res:g} m gives {lift / res:.0f} counts over the "
                          f"{lift:g} m lift: a position loop needs at least 20")
    from lvvactl.commands.checks import check_output_dir

    check_output_dir(out, "--out")
    if args.check:   # the same load, in a folder thrown away after
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            _write_and_load(args, docs, {n: Path(tmp) / n for n in docs})
        print(f"lvvactl new-rig: {args.name}: every number checked and the rig loaded; "
              "nothing written (--check)", file=sys.stderr)
        return 0
    _write_and_load(args, docs, paths)
    scen = paths[f"{args.name}-scenario.yaml"]
    print("\n".join(str(p) for p in paths.values()))
    print(f"lvvactl new-rig: wrote {len(paths)} files; next: lvvactl run {scen}", file=sys.stderr)
    return 0


def _write_and_load(args: argparse.Namespace, docs: dict, paths: dict[str, Path]) -> None:
    import yaml

    from lvvactl.hil import assemble
    from lvvactl.hil.scenario import load_scenario
    from lvvactl.hil.setup import check_events

    next(iter(paths.values())).parent.mkdir(parents=True, exist_ok=True)
    for n, doc in docs.items():
        head = (f"# Written by lvvactl new-rig {args.name}: every value says where it comes "
                "from (source, assumed, derived).\n")
        paths[n].write_text(head + yaml.safe_dump(doc, sort_keys=False, width=96))
    try:   # loaded as `lvvactl run` loads it: plant, gains, stability, the trigger
        sc = load_scenario(paths[f"{args.name}-scenario.yaml"])
        if args.rise_time is None:   # a derived rise no shorter than the firmware takes
            _at_least_the_proven_rise(args, docs, paths, sc)
            sc = load_scenario(paths[f"{args.name}-scenario.yaml"])
        for s in assemble.setups_for(sc):
            check_events(sc.events_for(s.valve.name), s, str(sc.path))
        _runs_its_opening(sc, args)
    except ConfigError as exc:
        for p in paths.values():
            p.unlink(missing_ok=True)
        where = exc.where.replace(str(next(iter(paths.values())).parent), str(args.out))
        raise ConfigError(where, exc.reason + _flag_of(exc.where)
                          + "; nothing written") from None


def _at_least_the_proven_rise(args: argparse.Namespace, docs: dict, paths: dict[str, Path],
                              sc) -> None:  # noqa: ANN001 (a Scenario)
    """The derived opening raised to the shortest rise the derived gains are proven at
    (hil.gains_judge.shortest_rise: the firmware refuses a faster opening), its hold and
    period with it, the scenario file rewritten; a --rise-time given is left as given."""
    import math

    import yaml

    from lvvactl.hil import assemble
    from lvvactl.hil.setup import setup_valve

    v = sc.valves[0]
    proven = assemble.judged(setup_valve(v, sc.path), f"{sc.path}: valves.{v.name}: gains "
                             f"{v.gains}").ctrl_consts.rise_min
    name = f"{args.name}-scenario.yaml"
    doc = docs[name]
    ev = doc["sequence"]["events"][0]
    if ev["rise_time_s"] >= proven:
        return
    rise = proven
    hold = max(0.01, rise)
    period = max(0.1, math.ceil(3.0 * (2 * rise + hold) * 100) / 100)
    ev["rise_time_s"], ev["hold_s"] = rise, hold
    doc["sequence"]["period_s"], doc["duration_s"] = period, round(3 * period, 6)
    doc["sources"]["rise"] += (f", raised to {rise * 1e3:g} ms: the shortest rise the derived "
                               "gains are proven at (hil.gains_judge.shortest_rise; the "
                               "firmware refuses a faster opening)")
    head = (f"# Written by lvvactl new-rig {args.name}: every value says where it comes "
            "from (source, assumed, derived).\n")
    paths[name].write_text(head + yaml.safe_dump(doc, sort_keys=False, width=96))


SEATING_MAX_M_PER_S = 0.05   # tune's default bound (tuning.constraints): the paper's class
LIFT_TOLERANCE = 0.05        # the lift reached within 5 % of the opening's (no overshoot past)


def _runs_its_opening(sc, args: argparse.Namespace) -> None:  # noqa: ANN001 (a Scenario)
    """The written rig runs its own scenario in the compiled loop (the bus run's trace, sample
    for sample): without a fault, to its lift and not past it, seating at most at the paper's
    bound and never at its open stop. A rig that loads but slams (a 20 g armature on the
    derived gains seated at 0.22 m/s; a slow coil past its stop at 1.22 m/s: outside tester)
    is refused with what it did."""
    import numpy as np

    from lvvactl.controller.faults import describe
    from lvvactl.hil.assemble import run_scenario

    tr = run_scenario(sc)[args.name]
    ev = sc.sequence.events[0]
    x, flags = tr["x"], tr["flags"].astype(np.int64)
    what = []
    if np.any(flags):
        k = int(np.argmax(flags != 0))
        what.append(f"faults at {1e3 * tr['t'][k]:.1f} ms ({', '.join(describe(int(flags[k])))})")
    if x.max() > (1 + LIFT_TOLERANCE) * ev.lift_m:
        what.append(f"overshoots to {1e3 * x.max():.3f} mm")
    elif x.max() < (1 - LIFT_TOLERANCE) * ev.lift_m:
        what.append(f"reaches only {1e3 * x.max():.3f} mm")
    seat_v = float(np.nanmax(np.abs(tr["seat_v"]))) if np.any(tr["seatings"] > 0) else 0.0
    if seat_v > SEATING_MAX_M_PER_S:
        what.append(f"seats at {seat_v:.3g} m/s (at most {SEATING_MAX_M_PER_S:g})")
    if not what:
        return
    clips = int(tr["voltage_clips"][-1])
    hint = (f"; the supply clipped the voltage in {clips} periods (--supply against "
            "--inductance, --resistance, --back-emf)" if clips else "")
    raise ConfigError(
        "new-rig", f"the rig's own opening ({1e3 * ev.lift_m:.3g} mm in "
        f"{1e3 * ev.rise_time_s:.3g} ms) {'; '.join(what)}{hint}: the gains new-rig derives "
        "from --mass and --force-constant cannot run it; give a slower opening (--rise-time) "
        "or a smaller --lift, or tune gains of your own (lvvactl tune)")
