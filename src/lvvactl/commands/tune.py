"""`lvvactl tune`: gains for one valve from a linear design, proven on the emulator."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from lvvactl.commands import ranges as R
from lvvactl.commands.checks import path_arg
from lvvactl.commands.common import add_check_arg, add_number

EPILOG = """\
what it does:
  1. refuses targets no design can reach, naming the option and the value that would do (a
     bandwidth above what the loop rate and delay allow, a lift time or supply the current
     or voltage limit forbids);
  2. designs the current loop (the drive's auto-tune: Cp = w*L, Ci = w*R) and the velocity
     and position loops at the asked bandwidths, or at the highest the margins allow
     (python-control, discrete, with the drive's and the exchange delays);
  3. searches the nonlinear emulator for the gains and S-curve rise time that minimise the
     objective: every candidate's loop breaks must meet the margins, its nominal run every
     limit with --limit-margin to spare, and its runs over the spread of plants (mass, force
     constant, coil 20-120 C, gas load, supply, exchange delay) must pass --pass-rate of
     --samples draws (or every corner, --spread corners). Asked targets are held fixed;
  4. proves the starting and the tuned gains in closed loop and reports margins at every
     loop break (Ms, Mt, disk margins, the delay's cost), the spread pass rates, the linear
     prediction beside the emulated result, steps at lift, and what the gain change and the
     rise-time change each bring.

examples:
  lvvactl tune intake
  lvvactl tune exhaust --objective energy --max-lift-time 12
  lvvactl tune intake --velocity-bw 60 --position-ratio 4     # held, or refused with why
  lvvactl tune intake --spread corners --limit-margin 0.1
  lvvactl tune intake --exchange-delay 1 --delay 0:2          # the controller on a CAN bus
  lvvactl tune intake --no-search          # the linear design and its proof only

outputs (in --out, default lvvactl-out/tune/<valve>): <valve>-gains.yaml (a ControllerGains
record: use it as a scenario's gains:), <valve>-drive.yaml (the drive's current-loop gains:
a scenario's plant_overrides), <valve>-trigger.yaml (rise time and hold), <valve>-copley.txt
(the gains in the drive's own units, what Copley documents of them), report.txt,
report.json, bode.png, nyquist.png, sensitivity.png, step.png, lift.png, and bundle.yaml:
the folder as one bundle that `run`, `sequence`, `sweep`, `plant` and `controller` take
whole with --gains DIR (gains, drive overrides and trigger; `sweep spread --gains DIR`
checks what the report proved). The shipped gains files are never changed; gains that do
not hold are never written.

exit status: 0 the emulator and the spread confirm the gains; 1 they do not (--no-search:
the report says what broke); 2 bad input or no gains hold (one line naming the option and
the value that would do).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune", help="tune one valve's gains: linear design, emulator search, proof",
        description="Tune the drive's current loop and the controller's velocity and "
        "position loops of one valve, and prove the result on the nonlinear emulator.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("valve", help="valve name in the scenario (intake, exhaust)")
    p.add_argument("--scenario", default="leg-10hz", help="scenario giving the valve's plant, "
                   "gains, gas load and opening trigger (default: leg-10hz)")
    p.add_argument("--plant", help="plant parameter file instead of the scenario's")
    p.add_argument("--gains", help="starting gains file instead of the scenario's")
    p.add_argument("--objective", choices=("lift-time", "energy"), default="lift-time",
                   help="minimise the lift time (2-98 %% of the lift) or the energy per cycle")
    g = p.add_argument_group("targets of the linear design (given: held fixed in the search)")
    add_number(g, "--current-bw", R.CURRENT_BW, "current-loop crossover (default 1000)",
               metavar="HZ")
    add_number(g, "--velocity-bw", R.VELOCITY_BW, "velocity-loop crossover, position open "
               "(default: the highest the margins allow)", metavar="HZ")
    add_number(g, "--zero-ratio", R.RATIO, "velocity PI zero at velocity-bw / this "
               "(default 4)")
    add_number(g, "--position-ratio", R.RATIO, "position crossover at velocity-bw / this "
               "(default 5)")
    add_number(g, "--filter", R.FILTER, "velocity estimate low-pass (default 1000)",
               metavar="HZ")
    add_number(g, "--exchange-delay", R.EXCHANGE_DELAY, "CAN exchange delay inside every "
               "margin, controller ticks (default 0: the drive closes its loops itself; 1 for "
               "the controller on a bus)", default=0, metavar="TICKS")
    c = p.add_argument_group("constraints (on every loop break and the emulated cycle)")
    add_number(c, "--pm", R.PM, "least phase margin, deg (45)", default=45.0)
    add_number(c, "--gm", R.GM, "least gain margin, dB, for a gain increase and a reduction "
               "(6)", default=6.0)
    add_number(c, "--max-current", R.MAX_CURRENT, "(default: the plant's drive current "
               "limit; the paper's 15)", default=None, metavar="A")
    add_number(c, "--max-voltage", R.MAX_VOLTAGE, "(default: the plant's drive supply; the "
               "paper's 60)", default=None, metavar="V")
    add_number(c, "--max-overshoot", R.MAX_MM, "overshoot at lift (0.05)", default=0.05,
               metavar="MM")
    add_number(c, "--max-seating-velocity", R.MAX_SEATING_VELOCITY, "(0.05; the paper "
               "reports 0.02)", default=0.05, metavar="M/S")
    add_number(c, "--max-position-error", R.MAX_MM, "mean |x - lift| over the second half of "
               "the hold (0.05)", default=0.05, metavar="MM")
    add_number(c, "--max-lift-time", R.MAX_LIFT_TIME, "cap for the energy objective (default: "
               "the starting gains' emulated lift time)", metavar="MS")
    add_number(c, "--max-energy", R.MAX_ENERGY, "cap on energy per cycle", metavar="J")
    c.add_argument("--crack-stable", action="store_true", help="also demand a stable loop "
                   "linearised cracking open (the gas load's negative spring)")
    add_number(c, "--max-ms", R.MAX_MS, "cap on the peak sensitivity |S| at every loop break "
               "on every draw (default: none; the figures draw Ms = 2 as a guide)")
    r = p.add_argument_group("robustness: the spread every candidate is judged over (the plant "
                             "file's spread: section; an option here replaces its entry)")
    r.add_argument("--spread", choices=("sample", "corners"), default="sample",
                   help="random draws, or every corner of the box (all must pass)")
    add_number(r, "--samples", R.TUNE_SAMPLES, "draws the search judges by (default 200)",
               default=200)
    add_number(r, "--validation-samples", R.VALIDATION_SAMPLES, "fresh draws that must confirm "
               "the pass rate (default 2000)", default=2000)
    add_number(r, "--pass-rate", R.PASS_RATE, "share of the draws that must meet every margin "
               "and limit: met on the search's draw with 1.645 sd to spare and confirmed by the "
               "fresh draw's 95 %% Clopper-Pearson interval (0.99)", default=0.99)
    add_number(r, "--limit-margin", R.LIMIT_MARGIN, "each limit brought in by this share for "
               "every run judged (0.05: 14.25 A of 15)", default=0.05)
    add_number(r, "--mass-sd", R.SHARE, "relative sd, normal within +-3 sd (default: the plant "
               "file's)")
    add_number(r, "--kf-sd", R.SHARE, "relative sd, normal within +-3 sd (default: the plant "
               "file's)")
    r.add_argument("--temp", type=R.TEMP.pair(), default=None, metavar="LO:HI",
                   help=f"coil temperature range, C, uniform (default: the plant file's, "
                   f"20:120; each in {R.TEMP})")
    add_number(r, "--gas-spread", R.SHARE, "+- share, uniform (default: the plant file's)")
    add_number(r, "--supply-spread", R.SHARE, "+- share, uniform (default: the plant file's)")
    r.add_argument("--delay", type=R.DELAY.pair(), default=None, metavar="LO:HI",
                   help="exchange delay range, whole ticks for a whole cycle, uniform (default: "
                   "the plant file's, 0:0: the drive closes its own loops; 0:1 for a "
                   f"controller a tick late over a bus; each in {R.DELAY})")
    add_number(p, "--seed", R.SEED, "search seed (default 0)", default=0)
    p.add_argument("--no-search", action="store_true", help="linear design and proof only")
    p.add_argument("--out", type=path_arg, help="output folder (default lvvactl-out/tune/<valve>)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--json", action="store_true", help="print the report as one JSON document")
    add_check_arg(p)
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def options(args: argparse.Namespace):  # noqa: ANN201 - a TuneOptions
    """The command line as tuning options (asked targets marked as such)."""
    from lvvactl.tuning.constraints import Constraints
    from lvvactl.tuning.design import Targets
    from lvvactl.tuning.robust import Robustness
    from lvvactl.tuning.spread import Spread
    from lvvactl.tuning.tuner import TuneOptions

    given = {"current_hz": args.current_bw, "velocity_hz": args.velocity_bw,
             "zero_ratio": args.zero_ratio, "position_ratio": args.position_ratio,
             "filter_hz": args.filter}
    targets = Targets(**{k: v for k, v in given.items() if v is not None}, pm_deg=args.pm,
                      gm_db=args.gm, delay_ticks=int(args.exchange_delay),
                      asked=frozenset(k for k, v in given.items() if v is not None))
    spread = Spread(args.mass_sd, tuple(args.temp) if args.temp else None, args.kf_sd,
                    args.gas_spread, args.supply_spread,
                    tuple(int(d) for d in args.delay) if args.delay else None)
    return TuneOptions(
        valve=args.valve, scenario=args.scenario, plant=args.plant, gains=args.gains,
        objective=args.objective, seed=args.seed, search=not args.no_search, targets=targets,
        constraints=Constraints(
            # not given: the tuned valve's own drive (tuner.tune reads its plant)
            max_current_A=math.nan if args.max_current is None else args.max_current,
            max_voltage_V=math.nan if args.max_voltage is None else args.max_voltage,
            max_overshoot_m=args.max_overshoot * 1e-3,
            max_seating_velocity_m_per_s=args.max_seating_velocity,
            max_position_error_m=args.max_position_error * 1e-3, pm_deg=args.pm, gm_db=args.gm,
            max_lift_time_s=args.max_lift_time * 1e-3 if args.max_lift_time else math.inf,
            max_energy_J=args.max_energy or math.inf, crack_stable=args.crack_stable,
            max_ms=args.max_ms or math.inf),
        robustness=Robustness(args.spread, int(args.samples), args.pass_rate,
                              args.limit_margin, spread, int(args.seed),
                              int(args.validation_samples)))


def run(args: argparse.Namespace) -> int:
    from lvvactl.tuning.executors import single_threaded_blas
    from lvvactl.tuning.tuner import tune

    # The tuner's matrices are small (a dozen states): OpenBLAS's own threads only spin
    # against the kernel runs of this and other processes on a shared machine.
    single_threaded_blas()
    t0 = time.perf_counter()
    opts = options(args)
    opts.robustness.check()
    _check(args)
    if args.check:
        _say(f"lvvactl tune: {args.valve}: every flag, file and the output folder checked; "
             "not run (--check)")
        return 0
    _say(f"lvvactl tune: {args.valve} (first run compiles the emulator kernels, ~30 s)")
    result = tune(opts, _say)
    return _write(args, result, t0)


def _check(args: argparse.Namespace) -> None:
    """What the run will touch, before the work: the scenario with the valve, the plant and
    gains files, the output folder (writable, with room)."""
    from lvvactl.commands.checks import check_output_dir
    from lvvactl.controller.gains import load_gains
    from lvvactl.plant.params import load_plant
    from lvvactl.tuning.batch import base_from_scenario

    sc = _scenario(args)
    plant = load_plant(args.plant) if args.plant else None
    gains = load_gains(args.gains) if args.gains else None
    base_from_scenario(sc, args.valve, plant, gains)  # the valve there, its files loaded
    check_output_dir(_out(args), "--out")


def _out(args: argparse.Namespace) -> Path:
    return args.out or Path("lvvactl-out") / "tune" / args.valve


def _write(args: argparse.Namespace, result, t0: float) -> int:  # noqa: ANN001
    from lvvactl.commands.checks import writing

    out = _out(args)
    with writing(out):
        return _write_in(args, result, t0, out)


def _write_in(args: argparse.Namespace, result, t0: float, out: Path) -> int:  # noqa: ANN001
    from lvvactl.hil.bundle import BUNDLE_FILE, write_bundle
    from lvvactl.tuning import plots
    from lvvactl.tuning.copley import copley_rows, copley_text
    from lvvactl.tuning.records import write_records
    from lvvactl.tuning.report import document, verdict
    from lvvactl.tuning.report_text import format_text

    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    confirmed = verdict(result)["confirmed"]
    how = ""
    if result.after is not None and confirmed:  # gains that do not hold are never written
        a = result.after
        how = a.gains.sources.get("tune", "lvvactl tune")
        src = _plant_source(args)
        files += write_records(out, args.valve, src, a.plant, a.gains, a.rise_time_s, a.hold_s,
                               how, f"{how}; report in report.txt")
        si = {**{k: getattr(a.gains, k) for k in ("pos_gain_1_per_s", "vel_gain_A_s_per_m",
                                                  "vel_integrator_gain_A_per_m", "vel_ff",
                                                  "acc_ff_A_s2_per_m")},
              "current_kp_V_per_A": a.plant.drive.current_kp_V_per_A,
              "current_ki_V_per_A_s": a.plant.drive.current_ki_V_per_A_s}
        sheet = out / f"{args.valve}-copley.txt"
        sheet.write_text(copley_text(copley_rows(si), args.valve) + "\n")
        files.append(sheet)
    if not args.no_figures:
        _say("  drawing figures")
        files += plots.all_figures(result, out, args.valve)
    result.wall_s["total_s"] = time.perf_counter() - t0
    bundle = out / BUNDLE_FILE
    written = result.after is not None and confirmed
    paths = [str(f) for f in files] + [str(out / "report.txt"), str(out / "report.json")] + (
        [str(bundle)] if written else [])
    doc = document(result, paths)
    if written:  # after the report: the bundle carries what the report proved
        sc = args.scenario  # a shipped name as it is, a path made absolute (as the plant's)
        sc = str(Path(sc).resolve()) if Path(sc).exists() else sc
        write_bundle(out, sc, args.valve, _bundle_entry(args, result, doc),
                     f"{how}; what report.json proved")
    elif bundle.exists():
        # a bundle left from an earlier run would point at this report, which proves nothing
        bundle.unlink()
        _say(f"  removed {bundle}: this run's gains are not confirmed")
    text = format_text(doc)
    (out / "report.txt").write_text(text + "\n")
    js = json.dumps(doc, indent=1, allow_nan=False)
    (out / "report.json").write_text(js + "\n")
    print(js if args.json else text)
    _say(f"wrote: {', '.join(paths)} ({doc['wall_s']['total_s']:.1f} s)")
    return 0 if doc["verdict"]["confirmed"] else 1


def _plant_source(args: argparse.Namespace) -> str:
    """The plant file the drive overrides apply to: a shipped name as it is, a path made
    absolute (a bundle is read from other folders than the one tune ran in)."""
    src = args.plant or next(v.plant for v in _scenario(args).valves if v.name == args.valve)
    return str(Path(src).resolve()) if Path(src).exists() else src


def _bundle_entry(args: argparse.Namespace, result, doc: dict) -> dict:  # noqa: ANN001
    """bundle.yaml's entry of the tuned valve: its files and what the report proved (the
    nominal run, the search's draw as judged, the limits), each value's unit in its key."""
    from lvvactl.hil.bundle import PERCENTILES, QUANTILE_FIGURES

    after, rob = doc["after"], doc["robustness"]
    sp = after["spread"]
    s = result.options.robustness.spread
    options = {"mass_sd": s.mass_sd, "kf_sd": s.kf_sd,
               "temp_C": list(s.temp_c) if s.temp_c else None, "gas_spread": s.gas_spread,
               "supply_spread": s.supply_spread,
               "delay_ticks": list(s.delay_ticks) if s.delay_ticks else None}
    spread = {"mode": rob["mode"], "samples": rob["samples"], "seed": rob["seed"],
              "options": options, "limit_margin": rob["limit_margin"],
              "pass_rate": rob["pass_rate"], "draws": sp["samples"], "passed": sp["passed"],
              "margins_met": sp["margins_met"], "limits_met": sp["limits_met"]}
    for stem, unit in QUANTILE_FIGURES:
        q = sp["quantiles"].get(f"{stem}_{unit}") or {}
        spread |= {f"{stem}_p{p}_{unit}": q.get(f"p{p}") for p in PERCENTILES}
    emu = after["emulated"]
    nominal = {k: emu[k] for k in ("lift_time_s", "energy_cycle_J", "peak_current_A",
                                   "peak_voltage_V", "seating_velocity_m_per_s", "overshoot_m",
                                   "position_error_m")}
    v = args.valve
    return {"gains": f"{v}-gains.yaml", "drive": f"{v}-drive.yaml",
            "trigger": f"{v}-trigger.yaml", "plant": _plant_source(args),
            "lift_m": result.base.lift_m, "nominal": nominal, "spread": spread,
            "limits": dict(doc["constraints"])}


def _scenario(args: argparse.Namespace):  # noqa: ANN202
    from lvvactl.hil.scenario import load_scenario

    return load_scenario(args.scenario)
