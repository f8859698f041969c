"""lvvactl as a library: the CLI's jobs called from Python, returning objects.

Each function runs the very code the command of the same name runs, in this process, with
the same option names (a flag ``--velocity-bw 80`` is ``velocity_bw=80``; a switch
``--quick`` is ``quick=True``; a repeated flag takes a list), the same checks and the same
files written, and returns what the command wrote, read back: the report as a dict (the
command's ``--json`` document), its text, the figures' and traces' paths, and the traces
themselves where the job has them. One place for an option's range and meaning (the
command's), so the API and the CLI cannot drift apart.

Bad input raises :class:`lvvactl.errors.ConfigError` (the one line the CLI would print; the
CLI's exit 2); a node's fault raises :class:`lvvactl.errors.LvvaError` (exit 1).

Examples
--------
The shipped scenarios, and one of them loaded:

>>> import lvvactl
>>> "leg-10hz" in lvvactl.Scenario.shipped()
True
>>> sc = lvvactl.Scenario.load("leg-10hz")
>>> [v.name for v in sc.valves], sc.sequence.period_s
(['intake', 'exhaust'], 0.1)

A run in the compiled loop (``loop="bus"`` plays it over the virtual CAN bus in lockstep:
the same trace); the traces are named signals, SI units (:data:`TRACE_UNITS`):

>>> res = lvvactl.run("leg-10hz", loop="inprocess", quick=True, no_fit=True)
>>> sorted(res.traces)
['exhaust', 'intake']
>>> x = res.traces["exhaust"]["x"]                      # position [m]
>>> round(float(x.max()) * 1e3, 1)                      # the exhaust valve's lift [mm]
6.2
>>> lift = res.report["valves"]["exhaust"]["lift_time_s"]
>>> lift["unit"], lift["paper"], 0.5 < lift["emulated"] / lift["paper"] < 1.5
('s', 0.01288, True)
>>> sorted(res.files)
['lift.png', 'report.json', 'report.txt', 'trace.npz']

A bad option is one line naming it:

>>> lvvactl.run("leg-10hz", step=-1.0)
Traceback (most recent call last):
...
lvvactl.errors.ConfigError: lvvactl run: argument --step: ...
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lvvactl.errors import ConfigError

if TYPE_CHECKING:   # loaded by __getattr__ when first used
    from lvvactl.hil.scenario import Scenario
    from lvvactl.hil.trace import load_traces

    TRACE_UNITS: dict[str, str]

__all__ = ["RunResult", "JobResult", "Scenario", "TRACE_UNITS", "run", "tune", "validate",
           "sweep", "load_traces"]


def __getattr__(name: str) -> Any:  # noqa: ANN401 - the names below, loaded when first used
    if name == "Scenario":
        from lvvactl.hil.scenario import Scenario

        return Scenario
    if name == "TRACE_UNITS":
        from lvvactl.hil.trace import CHANNELS, UNITS

        return {c: UNITS.get(c, "J") for c in CHANNELS}
    if name == "load_traces":
        from lvvactl.hil.trace import load_traces

        return load_traces
    raise AttributeError(name)


@dataclass
class JobResult:
    """What one command wrote, read back.

    Attributes
    ----------
    report : dict
        The command's JSON document (what ``--json`` prints).
    text : str
        Its text report, as the terminal shows it.
    out : Path
        The folder it wrote to.
    files : dict
        Name -> path of each file written (figures, report, updated model, bundle...).
    status : int
        The command's exit status: 0, or 1 where the command judged a check failed (a
        ``tune`` design not confirmed, a ``sweep spread --gains`` that differs).
    """

    report: dict
    text: str
    out: Path
    files: dict[str, Path] = field(default_factory=dict)
    status: int = 0


@dataclass
class RunResult(JobResult):
    """A run's result: `JobResult` plus each valve's trace (name -> Trace; ``trace["x"]``
    is a named channel, units in :data:`TRACE_UNITS`)."""

    traces: dict = field(default_factory=dict)


@functools.lru_cache(maxsize=1)
def _parser() -> Any:  # noqa: ANN401 - the CLI's argparse parser, built once (50 ms a build)
    from lvvactl.cli import build_parser

    return build_parser()


def _switches(command: str) -> set[str]:
    """The command's flags that take no value (argparse's store_true)."""
    import argparse

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {o for a in sub.choices[command]._actions for o in a.option_strings
            if isinstance(a, argparse._StoreTrueAction)}


def _argv(command: str, positional: Iterable[object], options: Mapping[str, object]
          ) -> list[str]:
    """The command line the options spell: name=value -> --name value, True -> --name,
    False/None -> nothing, a list or tuple -> the flag repeated. A switch takes True or
    False only (`quick=0` is refused naming `quick`, not taken as a stray word)."""
    argv = [command, *(str(p) for p in positional if p is not None)]
    switches = _switches(command)
    for name, value in options.items():
        flag = "--" + name.replace("_", "-")
        if flag in switches and not isinstance(value, bool) and value is not None:
            raise ConfigError(f"lvvactl {command}: {name}", f"{value!r}: a switch takes True "
                              "or False")
        if value is None or value is False:
            continue
        if value is True:
            argv.append(flag)
        elif isinstance(value, list | tuple):
            for v in value:
                argv += [flag, str(v)]
        else:
            argv += [flag, str(value)]
    return argv


def _invoke(argv: list[str], progress: bool) -> tuple[int, str]:
    """Parse and run one command in this process; (status, what it printed on stdout)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            args = _parser().parse_args(argv)
        except SystemExit as exc:   # argparse's error: its one line, as a ConfigError
            line = err.getvalue().strip().splitlines()
            raise ConfigError(f"lvvactl {argv[0]}", (line[-1] if line else str(exc.code))
                              .split(": ", 1)[-1]) from None
    out = io.StringIO()
    sink = contextlib.nullcontext() if progress else contextlib.redirect_stderr(io.StringIO())
    try:
        with contextlib.redirect_stdout(out), sink:
            status = int(args.func(args) or 0)
    except ConfigError as exc:
        raise ConfigError(f"lvvactl {argv[0]}: {exc.where}", exc.reason) from None
    return status, out.getvalue()


def _out_dir(out: str | os.PathLike | None, job: str) -> Path:
    return Path(out) if out is not None else Path(tempfile.mkdtemp(prefix=f"lvvactl-{job}-"))


def _checked(command: str, positional: list[object], where: Path, options: Mapping[str, object],
             progress: bool) -> JobResult:
    """``check=True``: every flag, file and the output folder checked, nothing run."""
    status, _ = _invoke(_argv(command, positional, {**options, "out": where}), progress)
    return JobResult({}, "checked; not run (check=True)", where, {}, status)


def _job(command: str, positional: list[object], out: Path, options: dict, progress: bool,
         json_flag: bool = True) -> tuple[int, dict, str]:
    opts = {**options, "out": out, **({"json": True} if json_flag else {})}
    status, printed = _invoke(_argv(command, positional, opts), progress)
    doc = json.loads(printed) if json_flag and printed.strip() else {}
    return status, doc, printed


def run(scenario: object = "leg-10hz", *, out: str | os.PathLike | None = None,
        progress: bool = False, **options: object) -> RunResult:
    """Play a scenario against the emulated valves (``lvvactl run``).

    Parameters
    ----------
    scenario : str, Path or Scenario
        A shipped name (``Scenario.shipped()``), a YAML path, or a loaded Scenario.
    out : path, optional
        Where the trace, figures and report go (default: a new temporary folder).
    progress : bool
        Show the command's progress lines on stderr.
    **options
        ``lvvactl run``'s flags: ``loop="inprocess"`` or ``"bus"``, ``bus="udp_multicast"``,
        ``quick=True``, ``no_fit=True``, ``gains=[bundle_dir]``, ``record="run.blf"``,
        ``no_figure=True``...

    Returns
    -------
    RunResult
        ``report`` (per valve: lift time, peak velocity and current, seating velocity,
        energy...), ``traces`` (per valve), ``files``.
    """
    from lvvactl.hil.trace import load_traces

    path = getattr(scenario, "path", scenario)
    where = _out_dir(out, "run")
    options.setdefault("trace_format", "npz")
    if options.get("check"):
        return RunResult({}, "checked; not run (check=True)", where, {},
                         _invoke(_argv("run", [path], {**options, "out": where}), progress)[0])
    status, doc, _ = _job("run", [path], where, dict(options), progress)
    text = (where / "report.txt").read_text()
    files = {Path(f).name: Path(f) for f in doc.get("files", [])}
    files |= {n: where / n for n in ("report.txt", "report.json")}
    trace = where / f"trace.{options['trace_format']}"
    traces = load_traces(trace) if trace.suffix == ".npz" else {}
    return RunResult(doc, text, where, files, status, traces)


def tune(valve: str, *, out: str | os.PathLike | None = None, progress: bool = False,
         **options: object) -> JobResult:
    """Tune one valve's PID gains (``lvvactl tune``): the folder is a gains bundle that
    ``run(..., gains=[result.out])`` takes whole.

    ``**options`` are ``lvvactl tune``'s flags (``delay="0:0"``, ``velocity_bw=80``,
    ``samples=200``, ``scenario="leg-10hz"``...). ``status`` is 1 when the design is not
    confirmed over the spread (the report says why)."""
    where = _out_dir(out, "tune")
    if options.get("check"):
        return _checked("tune", [valve], where, options, progress)
    status, doc, _ = _job("tune", [valve], where, dict(options), progress)
    text_file = where / "report.txt"
    files = {p.name: p for p in sorted(where.iterdir()) if p.is_file()}
    return JobResult(doc, text_file.read_text() if text_file.exists() else "", where, files,
                     status)


def validate(record: str | os.PathLike, model: str | os.PathLike, *,
             out: str | os.PathLike | None = None, progress: bool = False,
             **options: object) -> JobResult:
    """Close the loop with measured data (``lvvactl validate RECORD --model MODEL``): what
    the record says the model lacks, the vetoes, what is left unexplained, the updated file.

    ``**options`` are the command's flags (``holdout="B.csv"``, ``only="mass,resistance"``,
    ``columns="map.yaml"``, ``no_figure=True``...). ``report["effects"]`` lists what was
    written, ``report["unexplained"]`` what no effect explains, ``report["updated_model"]``
    the file written (or None)."""
    where = _out_dir(out, "validate")
    if options.get("check"):
        return _checked("validate", [record], where, {"model": model, **options}, progress)
    status, doc, _ = _job("validate", [record], where, {"model": model, **options}, progress)
    stem = where / f"{Path(record).stem}.validate"
    files = {k: Path(v) for k, v in (doc.get("files") or {}).items() if k != "report"}
    files |= {"report.txt": Path(f"{stem}.txt"), "report.json": Path(f"{stem}.json")}
    return JobResult(doc, Path(f"{stem}.txt").read_text(), where, files, status)


def sweep(kind: str, valve: str | None = None, *, out: str | os.PathLike | None = None,
          progress: bool = False, **options: object) -> JobResult:
    """A batch of runs (``lvvactl sweep gains|spread|tradeoff [VALVE]``): ``vary=[...]`` for
    a gains grid, ``samples=1000`` for the spread, ``gains=bundle_dir`` to check what a tune
    proved; no valve: the command's default (tradeoff: every valve)."""
    where = _out_dir(out, "sweep")
    if options.get("check"):
        return _checked("sweep", [kind, valve], where, options, progress)
    status, doc, printed = _job("sweep", [kind, valve], where, dict(options), progress)
    files = {p.name: p for p in sorted(where.iterdir()) if p.is_file()}
    text = next((p.read_text() for n, p in files.items() if n.endswith(".txt")), printed)
    return JobResult(doc, text, where, files, status)
