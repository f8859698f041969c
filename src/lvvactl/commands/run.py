"""`lvvactl run`: play a scenario against the emulated valves and compare with the paper."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="run a scenario (default: the paper's LEG 10 Hz bench) and compare",
        description="Play a trigger sequence against the emulated valves, print the paper's "
        "figures beside the emulator's, and write a lift/velocity/current/voltage figure, the "
        "trace and the report. Scenarios: a YAML path or a shipped name (leg-10hz).")
    p.add_argument("scenario", nargs="?", default="leg-10hz",
                   help="scenario name or file (default: leg-10hz)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: lvvactl-out/<scenario>)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON document")
    p.add_argument("--quick", action="store_true",
                   help="operating point only: skip the stroke sweep, pressure runs, hypotheses")
    p.add_argument("--trace-format", choices=("npz", "csv"), default="npz",
                   help="trace file format (default: npz)")
    p.add_argument("--step", type=float, default=None, help="plant step [s] (default: the "
                   "plant file's, chosen by the convergence test)")
    p.add_argument("--no-figure", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from hil.bench import run_bench
    from hil.bench_report import format_text, to_json
    from hil.figures import lift_figure, sweep_figure
    from hil.run import run_scenario
    from hil.scenario import load_scenario
    from hil.trace import save_traces

    sc = load_scenario(args.scenario)
    out = args.out or Path("lvvactl-out") / sc.name
    _say(f"lvvactl run: {sc.name}: {len(sc.valves)} valve(s), {sc.duration_s:g} s simulated "
         "(the first run compiles the emulator, ~20 s; later runs load it from cache)")
    t0 = time.perf_counter()
    traces = run_scenario(sc, args.step)
    t_run = time.perf_counter() - t0
    _say(f"  simulated in {t_run:.2f} s wall; comparing with the paper"
         + ("" if args.quick else ", stroke sweep, pressure runs and hypotheses"))
    report = run_bench(sc, traces, extras=not args.quick)
    out.mkdir(parents=True, exist_ok=True)
    trace_path = save_traces(traces, out / f"trace.{args.trace_format}")
    files = [trace_path]
    if not args.no_figure:
        files.append(lift_figure(traces, out / "lift.png", title=sc.description))
        if report.sweep:
            files.append(sweep_figure(report.sweep, out / "stroke_sweep.png"))
    step = next(iter(traces.values())).meta["step_s"]
    header = (f"{sc.name}: {sc.description}\nfigures: mean of cycles 2..{sc.sequence.cycles}; "
              f"plant step {step * 1e6:.1f} us; definitions in hil/metrics.py")
    text = format_text(report, header)
    (out / "report.txt").write_text(text + "\n")
    doc = to_json(report, {"scenario": sc.name, "files": [str(f) for f in files],
                           "wall_time_s": t_run})
    (out / "report.json").write_text(doc + "\n")
    files += [out / "report.txt", out / "report.json"]
    print(doc if args.json else text)
    _say("wrote: " + ", ".join(str(f) for f in files))
    return 0
