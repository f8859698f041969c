"""`lvvactl run`: play a scenario against the emulated valves and compare with the paper."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from lvvactl.commands import ranges
from lvvactl.commands.checks import path_arg
from lvvactl.commands.common import (
    add_bundle_arg,
    add_check_arg,
    add_number,
    bundle_dirs,
    bus_settings,
    say_lines,
    with_bundles,
)
from lvvactl.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="run a scenario (default: the paper's LEG 10 Hz bench) and compare",
        description="Play a trigger sequence against the emulated valves, print the paper's "
        "figures beside the emulator's, and write a lift/velocity/current/voltage figure, the "
        "trace and the report. Scenarios: a YAML path or a shipped name (leg-10hz).")
    p.add_argument("scenario", nargs="?", default="leg-10hz",
                   help="scenario name or file (default: leg-10hz)")
    p.add_argument("--out", type=path_arg, default=None,
                   help="output folder (default: lvvactl-out/<scenario>)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON document")
    p.add_argument("--quick", action="store_true",
                   help="operating point only: skip the stroke sweep and pressure runs")
    p.add_argument("--no-fit", action="store_true",
                   help="do not run `lvvactl fit-paper` when its report is missing or stale "
                   "(the bench then says so instead of showing the best explanation)")
    p.add_argument("--trace-format", choices=("npz", "csv"), default="npz",
                   help="trace file format (default: npz)")
    add_number(p, "--step", ranges.STEP, "plant step [s] with --loop inprocess (default: the "
               "plant file's, chosen by the convergence test)", default=None)
    p.add_argument("--no-figure", action="store_true", help="skip the PNG figures")
    p.add_argument("--loop", choices=("bus", "inprocess"), default="bus",
                   help="bus: controller, plant and sequencer as nodes exchanging CAN frames "
                   "in lockstep (default); inprocess: the compiled loop, same trace, faster")
    p.add_argument("--bus", default="virtual", type=bus_settings,
                   help="bus for --loop bus (default: virtual, in-process)")
    p.add_argument("--record", type=path_arg, default=None,
                   help="also record the bus traffic to a python-can log (.blf .asc .log .csv)")
    p.add_argument("--log", type=path_arg, default=None,
                   help="replay the LEG triggers of a recorded python-can log (at the ticks "
                   "they took effect) instead of the scenario's sequence")
    add_bundle_arg(p, "the run is the valve tune proved (its nominal run: lift time and the "
                   "like, in its report)")
    add_check_arg(p)
    p.set_defaults(func=run)


def _fit_needed(sc, path: Path) -> bool:  # noqa: ANN001
    """A scenario the paper has figures for, whose fit report is missing or stale."""
    from lvvactl.hil.bench import load_fit
    from lvvactl.hil.paper_runs import paper_record

    return bool(paper_record(sc)) and load_fit(path, sc)["status"] != "fresh"


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from lvvactl.commands.checks import check_output_dir, check_output_file, writing
    from lvvactl.hil.assemble import run_scenario
    from lvvactl.hil.bench import run_bench
    from lvvactl.hil.bench_report import format_text, to_json
    from lvvactl.hil.figures import lift_figure, sweep_figure
    from lvvactl.hil.scenario import load_scenario
    from lvvactl.hil.trace import save_traces

    sc, _, said = with_bundles(load_scenario(args.scenario), bundle_dirs(args))
    out = args.out or Path("lvvactl-out") / sc.name
    over_bus = args.loop == "bus"
    if args.record is not None:
        if not over_bus:
            raise ConfigError("--record", "goes with --loop bus (the compiled loop has no bus)")
        from lvvactl.hil.recorder import check_log_path

        check_log_path(args.record, write=True)
        check_output_file(args.record, "--record")
    replaying = None
    if args.log is not None:
        sc, replaying = _replay(sc, args.log)
    if args.step is not None:
        if over_bus:
            raise ConfigError("--step", "goes with --loop inprocess (a bus run uses the plant "
                              "files' step)")
        from lvvactl.hil.setup import setup_valve

        setups = [setup_valve(v, sc.path, args.step) for v in sc.valves]  # the step must
        # divide each valve's current-loop period
    else:
        from lvvactl.hil import assemble

        setups = assemble.setups_for(sc)
    # the output folder now, not after the run: writable, with room for the trace
    check_output_dir(out, "--out", _output_bytes(sc, setups, args.trace_format))
    say_lines(said, "run")
    if replaying:
        _say(f"lvvactl run: replaying {replaying} trigger(s) from {args.log}")
    if args.check:
        _say(f"lvvactl run: {sc.name}: every flag checked; not run (--check)")
        return 0
    where = f"over the {args.bus} bus in lockstep" if over_bus else "in the compiled loop"
    _say(f"lvvactl run: {sc.name}: {len(sc.valves)} valve(s), {sc.duration_s:g} s simulated "
         f"{where} (the first run compiles the emulator, ~20 s; later runs load it from cache)")
    extra: dict = {}
    t0 = time.perf_counter()
    if over_bus:
        traces, extra = _run_over_bus(sc, args.bus, args.record)
    else:
        traces = run_scenario(sc, args.step)
    t_run = time.perf_counter() - t0
    _say(f"  simulated in {t_run:.2f} s wall; comparing with the paper"
         + ("" if args.quick else ", stroke sweep and pressure runs"))
    # the explanation of the misses is `lvvactl fit-paper`'s, read from its report beside
    # this one (lvvactl-out/fit-paper): a minute's fit is not rerun on every bench run
    fit_path = out.parent / "fit-paper" / "report.json"
    if not (args.quick or args.no_fit or args.log) and _fit_needed(sc, fit_path):
        from lvvactl.commands.fit_paper import fit_for_bench

        _say(f"  no fresh fit of the paper's figures in {fit_path.parent}: running "
             "`lvvactl fit-paper` once (20-60 s; later runs read it; --no-fit skips)")
        fit_for_bench(str(sc.path), fit_path.parent)
    report = run_bench(sc, traces, extras=not args.quick, fit_path=fit_path)
    with writing(out):
        out.mkdir(parents=True, exist_ok=True)
        trace_path = save_traces(traces, out / f"trace.{args.trace_format}")
        files = [trace_path]
        if not args.no_figure:
            files.append(lift_figure(traces, out / "lift.png", title=sc.description))
            if report.sweep:
                files.append(sweep_figure(report.sweep, out / "stroke_sweep.png"))
    step = next(iter(traces.values())).meta["step_s"]
    header = (f"{sc.name}: {sc.description}\nfigures: mean of cycles 2..{sc.sequence.cycles}; "
              f"plant step {step * 1e6:.1f} us; definitions in lvvactl/hil/cycles.py")
    text = format_text(report, header)
    if extra:
        text += "\n\n" + _bus_text(extra)
    doc = to_json(report, {"scenario": sc.name, "files": [str(f) for f in files],
                           "wall_time_s": t_run, **extra})
    with writing(out):
        (out / "report.txt").write_text(text + "\n")
        (out / "report.json").write_text(doc + "\n")
    files += [out / "report.txt", out / "report.json"]
    if args.record is not None:
        files.append(args.record)   # the bus log it recorded, said with the rest
    print(doc if args.json else text)
    _say("wrote: " + ", ".join(str(f) for f in files))
    return 0


def _output_bytes(sc, setups: list, trace_format: str) -> int:  # noqa: ANN001
    """What the run writes that can be sized: the trace (8 bytes a value in .npz, about 24
    in .csv), for the scenario's duration at its record_every."""
    from lvvactl.commands.checks import trace_bytes
    from lvvactl.hil.trace import CHANNELS

    total = 0
    for s in setups:
        tb = s.timebase
        total += trace_bytes(tb.ticks(sc.duration_s), tb.periods_per_tick, sc.record_every,
                             len(CHANNELS), 1)
    return total * (3 if trace_format == "csv" else 1)


def _replay(sc, log: Path):  # noqa: ANN001, ANN202
    """The scenario playing the log's triggers at their ticks (in process and over the bus
    alike: the bus run's sequencer is given the same triggers), and how many there are."""
    from lvvactl.hil import assemble
    from lvvactl.hil.replay import replay_scenario
    from lvvactl.hil.setup import check_events

    setups = assemble.setups_for(sc)
    triggers = list(assemble.scenario_triggers(sc, setups, log)())
    rsc = replay_scenario(sc, triggers, assemble.control_dt(setups))
    for s in setups:
        check_events(rsc.events_for(s.valve.name), s, str(log))
    return rsc, len(triggers)


def _run_over_bus(sc, bus, record: Path | None) -> tuple[dict, dict]:  # noqa: ANN001
    from lvvactl.hil import assemble
    from lvvactl.hil.lockstep import run_over_bus

    table, warning = assemble.budget_warning(assemble.setups_for(sc), bus=bus)
    if warning:
        _say(f"lvvactl run: {warning}")
    res = run_over_bus(sc, bus, record)
    return res.traces, {"bus": {"interface": str(bus), "counters": res.counters,
                                "realtime_factor": res.simulated_s / res.wall_s,
                                "budget_1Mbit": table, "budget_warning": warning,
                                "log": str(record) if record else None}}


def _bus_text(extra: dict) -> str:
    b = extra["bus"]
    rej = {k: v["rejected"] for k, v in b["counters"].items()}
    lines = [f"bus {b['interface']}: lockstep at {b['realtime_factor']:.1f}x real time; "
             f"rejected frames {rej}", "what a classic CAN bus at 1 Mbit/s would carry:",
             b["budget_1Mbit"]]
    if b["budget_warning"]:
        lines.append(b["budget_warning"])
    return "\n".join(lines)
