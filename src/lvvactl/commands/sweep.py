"""`lvvactl sweep`: gain sweeps, Monte Carlo over parameter spread, the energy/lift-time front."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from lvvactl.commands import ranges as R
from lvvactl.commands.checks import path_arg
from lvvactl.commands.common import add_check_arg, add_number

EPILOG = """\
kinds:
  gains     a grid over the names given with --vary (any case name: gains.*, drive.*,
            mechanics.*, coils.*, gas.*, event.*); one 100 ms cycle a point
  spread    Monte Carlo over the plant file's spread: section (mass, force constant, each
            coil's R and L with its temperature, drive resistance, gas load, supply, CAN
            exchange delay: the spread `lvvactl tune` judges candidates over)
  tradeoff  energy per stroke against stroke time, per valve and direction, beside the
            paper's Fig. 20 (both valves unless one is named)

where the runs go (--executor): process (default: a process pool, one worker a core),
thread, serial, or dask with --scheduler tcp://host:8786 (an existing cluster) or
--scheduler local (a local cluster started for the run). Results do not depend on it.

examples:
  lvvactl sweep gains intake --vary gains.vel_gain_A_s_per_m=10:30:9 \\
      --vary gains.pos_gain_1_per_s=100:300:9
  lvvactl sweep spread exhaust --samples 1000 --temp 20:150 --gains tuned/exhaust-gains.yaml
  lvvactl sweep spread exhaust --gains lvvactl-out/tune/exhaust   # what its report proved
  lvvactl sweep tradeoff --executor dask --scheduler local
outputs (--out, default lvvactl-out/sweep/<kind>): <kind>.csv, <kind>.png, summary.json

a tune bundle (--gains DIR): the valve runs with the gains, drive Cp/Ci and trigger tune
proved. `sweep spread VALVE --gains DIR` with no --samples, --seed or spread option of its
own runs the report's check again: the same draws, each run as tune ran it, judged on every
loop break's margins and every limit less the report's margin; it prints "checking what
<report> proved" and its figures beside the report's, and exits 1 if they differ.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="gain sweeps, Monte Carlo spread, energy/lift-time front",
                       description="Run many one-cycle emulations of a valve on a process "
                       "pool or a Dask cluster; write a CSV table and a figure.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=("gains", "spread", "tradeoff"))
    p.add_argument("valve", nargs="?", help="valve name (tradeoff: default both)")
    p.add_argument("--scenario", default="leg-10hz")
    p.add_argument("--plant", help="plant parameter file instead of the scenario's")
    p.add_argument("--gains", type=path_arg, action="append", default=[], metavar="FILE|DIR",
                   help="FILE: a gains file for every valve instead of the scenario's. DIR: a "
                   "tune bundle (the folder `lvvactl tune --out DIR` wrote): its valves' "
                   "gains, drive overrides and trigger, as tune proved them; spread: by "
                   "default the draw its report judged (samples, seed, spread options), "
                   "checked against the report's figures. Repeatable for bundles, one a valve")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=LO:HI:N",
                   type=_vary, help="gains: a name and its values (lo:hi:n or a,b,c); repeat "
                   f"to cross (each value inside its field's range; at most {MAX_CASES} cases)")
    add_number(p, "--samples", R.SWEEP_SAMPLES, "spread: samples (500; with a bundle, its "
               "report's)")
    add_number(p, "--seed", R.SEED, "spread: random seed (0; with a bundle, its report's)")
    add_number(p, "--mass-sd", R.SHARE, "spread: relative sd (default: the plant file's "
               "spread: section)")
    add_number(p, "--kf-sd", R.SHARE, "spread: relative sd (default: the plant file's)")
    p.add_argument("--temp", type=R.TEMP.pair(), default=None, metavar="LO:HI",
                   help=f"spread: coil temperature range, C (default: the plant file's; each "
                   f"in {R.TEMP})")
    add_number(p, "--gas-spread", R.SHARE, "spread: +- share (default: the plant file's)")
    add_number(p, "--supply-spread", R.SHARE, "spread: +- share (default: the plant file's)")
    p.add_argument("--delay", type=R.DELAY.pair(), default=None, metavar="LO:HI",
                   help="spread: exchange delay range, controller ticks (default: the plant "
                   f"file's; each in {R.DELAY})")
    p.add_argument("--executor", choices=("process", "thread", "serial", "dask"),
                   default="process")
    p.add_argument("--scheduler", help="dask: scheduler address, or 'local'")
    add_number(p, "--workers", R.WORKERS, "workers (default: one a core)")
    add_number(p, "--chunk", R.CHUNK, "runs a task (default: about 4 tasks a worker)")
    p.add_argument("--out", type=path_arg, help="output folder (default lvvactl-out/sweep/<kind>)")
    p.add_argument("--no-figure", action="store_true", help="skip the PNG figure")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_check_arg(p)
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


MAX_CASES = 1_000_000  # as --samples: a table of about 300 MB
ROW_BYTES = 600  # a CSV row of the figures and the case's columns


ALL_CASES_CHECKED = 10_000  # beyond, each name's extremes (the bounds are ranges: exact)


def _check_cases(check_cases, base, cases: list[dict]) -> None:  # noqa: ANN001
    """Every case's names, bounds and timing before any executor starts: each case up to
    ALL_CASES_CHECKED, else the two cases of each name's smallest and largest values (a
    field's bounds are a range, so those hold for every value between; the executor's own
    check of every case follows before any run)."""
    if len(cases) <= ALL_CASES_CHECKED:
        check_cases(base, cases)
        return
    names = cases[0].keys()
    check_cases(base, [{k: min(c[k] for c in cases) for k in names},
                       {k: max(c[k] for c in cases) for k in names}])


def _vary(text: str) -> tuple[str, list[float]]:
    """argparse type of --vary: NAME=LO:HI:N (N whole, 1..MAX_CASES) or NAME=a,b,c, every value
    finite (the field's own range is checked with the cases, before any run)."""
    import math

    from lvvactl.errors import ConfigError
    from lvvactl.tuning.spread import parse_vary

    name, _, values = text.partition("=")
    if ":" in values:
        n_text = values.rsplit(":", 1)[-1]
        try:
            n = float(n_text)
        except ValueError:
            n = 0.0
        if not (n == int(n) and 1 <= n <= MAX_CASES) if math.isfinite(n) else True:
            raise argparse.ArgumentTypeError(f"{text}: N must be a whole number 1..{MAX_CASES}")
    elif values.count(",") >= MAX_CASES:
        raise argparse.ArgumentTypeError(f"{text}: at most {MAX_CASES} values")
    try:
        name, got = parse_vary(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(exc.reason) from None
    if not all(math.isfinite(v) for v in got):
        raise argparse.ArgumentTypeError(f"{text}: every value must be finite")
    return name, got


def run(args: argparse.Namespace) -> int:
    from lvvactl.commands.checks import check_output_dir, writing
    from lvvactl.commands.common import say_lines, with_bundles
    from lvvactl.controller.gains import load_gains
    from lvvactl.errors import ConfigError
    from lvvactl.hil.bundle import SpreadOptions
    from lvvactl.hil.scenario import load_scenario, scenario_file
    from lvvactl.plant.params import load_plant
    from lvvactl.tuning import executors, proved, spread, tradeoff
    from lvvactl.tuning.batch import base_from_scenario, check_cases
    from lvvactl.tuning.search import Constraints

    sc = load_scenario(args.scenario)
    dirs = [g for g in args.gains if g.is_dir()]
    files = [g for g in args.gains if not g.is_dir()]
    if len(files) > 1:
        raise ConfigError("--gains", "one gains file (it replaces every valve's); for one "
                          "valve each, give tune bundles (folders)")
    if files and dirs:
        raise ConfigError("--gains", f"a gains file ({files[0]}) or tune bundles, not both")
    if args.plant and dirs:
        raise ConfigError("--plant", "a tune bundle carries its plant and drive overrides: "
                          "give --plant or a bundle, not both")
    sc, bundles, said = with_bundles(sc, dirs)
    if args.kind != "tradeoff" and not args.valve:
        raise ConfigError("valve", f"'{args.kind}' needs a valve name")
    if args.kind == "gains" and not args.vary:
        raise ConfigError("--vary", "give at least one NAME=LO:HI:N")
    if args.kind != "gains" and args.vary:
        raise ConfigError("--vary", f"goes with sweep gains; sweep {args.kind} would ignore it")
    if args.scheduler is not None and args.executor != "dask":
        raise ConfigError("--scheduler", f"goes with --executor dask, not {args.executor}")
    valves = [args.valve] if args.valve else [v.name for v in sc.valves]
    plant = load_plant(args.plant) if args.plant else None
    gains = load_gains(files[0]) if files else None
    bases = {v: base_from_scenario(sc, v, plant, gains) for v in valves}
    out = args.out or Path("lvvactl-out") / "sweep" / args.kind
    c = Constraints()
    # a bundle's valve: its report's draw unless this sweep asks for another
    mine = next((b for b in bundles if args.valve in b.valves), None)
    tuned = mine.valves[args.valve] if mine is not None else None
    o = SpreadOptions() if tuned is None else tuned.entry.spread.options
    spread_opts = spread.Spread(
        args.mass_sd if args.mass_sd is not None else o.mass_sd,
        tuple(args.temp) if args.temp else (tuple(o.temp_C) if o.temp_C else None),
        args.kf_sd if args.kf_sd is not None else o.kf_sd,
        args.gas_spread if args.gas_spread is not None else o.gas_spread,
        args.supply_spread if args.supply_spread is not None else o.supply_spread,
        tuple(int(d) for d in args.delay) if args.delay else (
            tuple(o.delay_ticks) if o.delay_ticks else None))
    spread_opts.check()
    samples = int(args.samples if args.samples is not None else
                  tuned.entry.spread.samples if tuned is not None else 500)
    seed = int(args.seed if args.seed is not None else
               tuned.entry.spread.seed if tuned is not None else 0)
    check, heading = None, None
    if args.kind == "spread" and tuned is not None:
        ran = (str(Path(sc.path).resolve()), str(scenario_file(mine.scenario).resolve()))
        heading = proved.not_proved(tuned, mine.report, args.samples, args.seed, spread_opts,
                                    ran)
        if heading is None and mine.changed:   # edited since tune wrote it: not what it proved
            heading = (f"not what {mine.report} proved: " + "; ".join(mine.changed)
                       + " (the sweep runs the bundle as it is now)")
        if heading is None:
            check = proved.ProvedCheck(tuned, bases[args.valve], mine.report)
            c = check.limits  # the report's limits: the figure's lines and the csv's
            heading = check.heading()
    # the cases now, each one's names, bounds and timing checked, before any executor starts
    varies, cases, columns = [], [], []
    if args.kind == "gains":
        varies = list(args.vary)
        size = math.prod(len(v) for _, v in varies)
        if size > MAX_CASES:
            raise ConfigError("--vary", f"the grid has {size} cases; at most {MAX_CASES}")
        cases = columns = spread.grid(varies)
    elif check is not None:  # the report's own draws, each case as tune ran it
        cases, columns = check.cases, check.columns
    elif args.kind == "spread":
        cases, columns = spread.spread_cases(samples, spread_opts, seed,
                                             plant=bases[valves[0]].plant)
    if cases:
        _check_cases(check_cases, bases[valves[0]], cases)
    rows = len(cases) or 200 * len(valves)  # a trade-off front: a few hundred runs
    check_output_dir(out, "--out", rows * ROW_BYTES)
    say_lines(said, f"sweep {args.kind}")
    if args.check:
        _say(f"lvvactl sweep {args.kind}: {len(cases) or 'the trade-off'} case(s) checked; not "
             "run (--check)")
        return 0
    t_start = time.perf_counter()
    workers = int(args.workers or os.cpu_count() or 1)
    with executors.executor(args.executor, args.workers, args.scheduler) as ex:
        executors.warm(ex, next(iter(bases.values())), workers)
        start = time.perf_counter() - t_start  # pool or cluster start, reported apart
        _say(f"  {args.executor} executor started and warm in {start:.2f} s (not counted in "
             "the rate)")
        t0 = time.perf_counter()

        def runner(b, cases):  # noqa: ANN001, ANN202
            return executors.run_cases(b, cases, ex, workers, args.chunk,
                                       executors.stderr_progress(f"{b.plant.name} {args.kind}"))

        _say(f"lvvactl sweep {args.kind}: {', '.join(valves)} on the {args.executor} executor")
        if args.kind == "tradeoff":
            table = [r for v in valves for r in tradeoff.runs(bases[v], c, runner)]
            text = tradeoff.table(table)
            summary = {"fronts": {v: {d: [{k: r[k] for k in ("rise_time_s", t, e, "design")}
                                         for r in tradeoff.front([x for x in table
                                                                  if x["valve"] == v], d)]
                                      for d, (t, e) in tradeoff.DIRECTIONS.items()}
                                  for v in valves}}
        else:
            figures = runner(bases[valves[0]], cases)
            table = spread.rows(columns, figures, c)
            summary = spread.summary(table)
            text = spread.summary_text(summary)
        wall = time.perf_counter() - t0  # the work alone: start and shutdown apart
    code = 0
    if check is not None:  # read as the report read its draws: margins, limits, points
        outcome = check.read(figures)
        summary["check"] = {"heading": heading, **outcome.as_dict()}
        text = check.text(outcome) + "\n" + text
        code = 1 if outcome.differs else 0
    elif heading is not None:
        summary["check"] = {"heading": heading}
        text = heading + "\n" + text
    with writing(out):
        return _write(args, out, table, text, summary, varies, c, wall, start, bases) or code


def _write(args, out, table, text, summary, varies, c, wall, start, bases) -> int:  # noqa: ANN001, PLR0913
    import json as _json

    from lvvactl.tuning import spread, sweep_plots
    from lvvactl.tuning.report import clean

    files = [spread.write_csv(table, out / f"{args.kind}.csv")]
    if not args.no_figure:
        png = out / f"{args.kind}.png"
        if args.kind == "tradeoff":
            files.append(sweep_plots.tradeoff_figure(table, png))
        elif args.kind == "gains":
            files.append(sweep_plots.sweep_figure(table, [n for n, _ in varies], png))
        else:
            files.append(sweep_plots.spread_figure(table, png, {
                "peak_current_A": c.max_current_A, "peak_voltage_V": c.max_voltage_V,
                "seating_velocity_m_per_s": c.max_seating_velocity_m_per_s}))
    simulated = len(table) * next(iter(bases.values())).period_s
    summary.update(runs=len(table), wall_s=wall, executor_start_s=start,
                   simulated_s=simulated, valve_seconds_per_wall_second=simulated / wall,
                   executor=args.executor, files=[str(f) for f in files])
    (out / "summary.json").write_text(_json.dumps(clean(summary), indent=1) + "\n")
    print(_json.dumps(clean(summary), indent=1) if args.json else text)
    _say(f"{len(table)} runs, {simulated:.1f} valve-s in {wall:.1f} s "
         f"({simulated / wall:.1f} valve-s per s; the {args.executor} executor's start, "
         f"{start:.2f} s, apart); wrote {', '.join(map(str, files))}, {out / 'summary.json'}")
    return 0
