"""`lvvactl validate`: where a model misses a rig record, which effect is missing, refit."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from lvvactl.commands import ranges as R
from lvvactl.commands.checks import check_output_dir, path_arg, writing
from lvvactl.commands.common import add_check_arg, add_number

EPILOG = """\
what it does:
  reads RECORD.csv (t [s], x [m], i [A]; optional u [V], x_ref [m], p_dif [Pa]), evaluates the
  model's force balance (eq. 6) and, with u, its voltage balance (eq. 4/5), tries every
  candidate effect of the plant's library on the residual with held-out segments, names the
  effects that pay, fits them with standard errors, and writes an updated parameter file
  (OUT/<record>.updated.yaml), a figure (OUT/<record>.validate.png) and the report
  (OUT/<record>.validate.txt and .json); OUT is lvvactl-out/validate/<record>/ unless --out
  says otherwise. The report goes to stdout, progress to stderr.

records as rigs write them:
  '#' comment lines anywhere; comma, semicolon, tab, bar or blank separated (a decimal comma
  too); no header: map columns by position (--col t=1 --col x=2 ...); an uneven logger is
  resampled with a note; a trace of several valves (a 'valve' column): --valve NAME.

examples:
  lvvactl validate run.csv --model plant/exhaust.yaml
  lvvactl validate DATA_EMPS.csv --model src/lvvactl/identify/emps_start.yaml \\
      --columns src/lvvactl/identify/emps_columns.yaml --holdout DATA_EMPS_PULSES.csv
  lvvactl validate rig.csv --model exhaust --col x=pos_mm --unit x=mm --col i=I_coil --json

columns file (YAML):
  columns: {t: time_s, x: {column: pos, unit: mm}, i: {column: cur, scale: 0.01}, u: null}
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate", help="find what a model misses in a measured record, refit, compare",
        description="Close the loop with measured data: residuals of the model's balances, "
        "the missing effect, its parameters, the error before and after, and an updated "
        "parameter file.", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("record", type=path_arg, help="CSV record with a header line")
    p.add_argument("--model", required=True,
                   help="plant parameter file or name (exhaust, intake, a path), or a rig file")
    g = p.add_argument_group("reading the record")
    g.add_argument("--columns", type=path_arg, help="YAML map of quantities to columns and units")
    g.add_argument("--col", action="append", default=[], metavar="Q=NAME",
                   help="column NAME holds quantity Q (t, x, i, u, x_ref, p_dif); repeatable")
    g.add_argument("--unit", action="append", default=[], metavar="Q=UNIT",
                   help="unit of Q's column, e.g. x=mm, i=mA, p_dif=bar; repeatable")
    g.add_argument("--scale", action="append", default=[], metavar="Q=FACTOR", type=_scale,
                   help=f"SI value = raw * FACTOR for Q; repeatable (|FACTOR| in {R.SCALE})")
    g.add_argument("--noise", action="append", default=[], metavar="Q=RMS", type=_noise,
                   help="the channel's noise, RMS in SI units (x, i, u, p_dif; default: the "
                   f"encoder's step, or estimated where the valve is still); repeatable (RMS in "
                   f"{R.NOISE})")
    g.add_argument("--valve", help="the valve to read from a record of several (its 'valve' "
                   "column, as `lvvactl run --trace-format csv` writes it)")
    g = p.add_argument_group("analysis")
    add_number(g, "--cutoff", R.CUTOFF, "position low-pass [Hz] (default: rate/10; below the "
               "record's Nyquist rate)")
    add_number(g, "--decimate", R.DECIMATE, "parallel decimation factor (default: 10)")
    add_number(g, "--folds", R.FOLDS, "held-out segments (default: 10)", default=10)
    add_number(g, "--min-gain", R.MIN_GAIN, "share of a balance's held-out residual an effect "
               "must remove (default: 0.05)", default=0.05)
    add_number(g, "--max-effects", R.MAX_EFFECTS, "at most this many (default: 8)", default=8)
    g.add_argument("--only", default="", help="comma-separated effect keys to try (default: all)")
    g.add_argument("--exclude", default="", help="comma-separated effect keys not to try")
    g.add_argument("--holdout", type=path_arg,
                   help="a second record, not used for fitting, to report the errors on")
    g.add_argument("--no-sim", action="store_true",
                   help="skip replaying the record through the emulator")
    g = p.add_argument_group("output")
    g.add_argument("--out", type=path_arg, default=None,
                   help="folder for the updated parameter file, figures and report (default: "
                   "lvvactl-out/validate/<record>/)")
    g.add_argument("--json", action="store_true", help="print the report as one JSON document")
    g.add_argument("--no-figure", action="store_true", help="skip the PNG")
    g.add_argument("--list-effects", action="store_true",
                   help="list the candidate effects and exit (RECORD is then ignored)")
    g.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    add_check_arg(p)
    p.set_defaults(func=run)


def _scale(text: str) -> str:
    """argparse type of --scale Q=FACTOR: FACTOR finite, not 0, |FACTOR| within its range."""
    q, sep, value = text.partition("=")
    if not sep or not q or not value:
        raise argparse.ArgumentTypeError(f"{text!r}: give QUANTITY=FACTOR, e.g. x=0.001")
    factor = R.Range(-R.SCALE.hi, R.SCALE.hi, "", R.SCALE.source).parse(value)
    if abs(factor) < R.SCALE.lo:
        raise argparse.ArgumentTypeError(f"{text}: |FACTOR| below {R.SCALE.lo:g} "
                                         f"({R.SCALE.source})")
    return text


def _noise(text: str) -> str:
    """argparse type of --noise Q=RMS: RMS finite and within its range (Q is checked with the
    column map, which knows the quantities)."""
    q, sep, value = text.partition("=")
    if not sep or not q or not value:
        raise argparse.ArgumentTypeError(f"{text!r}: give QUANTITY=RMS, e.g. i=0.005")
    R.NOISE.parse(value)
    return text


MIN_SAMPLES_A_FOLD = 5  # a held-out segment of fewer samples tests nothing
CUTOFF_SHARE = 0.45  # of the sampling rate: identify.balances.signals.analyse's rule


def _check(args: argparse.Namespace, cols) -> None:  # noqa: ANN001
    """What the run will touch, before the work: the model loads, the record (and the
    held-out one) reads with these columns, the cut-off lies below the record's Nyquist rate,
    the folds keep samples after decimation, the output folder is writable with room."""
    from lvvactl.errors import ConfigError
    from lvvactl.identify.balances.balance import load_model
    from lvvactl.identify.balances.signals import MIN_VALID
    from lvvactl.identify.records.record import read_record

    load_model(args.model)
    for flag, path in (("record", args.record), ("--holdout", args.holdout)):
        if path is None:
            continue
        rec = read_record(path, cols, args.valve)
        fs = rec.rate_hz
        # the rules identify.balances.signals.analyse applies, here before the work
        if args.cutoff is not None and args.cutoff >= CUTOFF_SHARE * fs:
            raise ConfigError("--cutoff", f"{args.cutoff:g} Hz must lie below {CUTOFF_SHARE:g} "
                              f"of {path}'s sampling rate ({fs:g} Hz), under its Nyquist rate")
        span = len(rec) / fs
        if args.cutoff is not None and args.cutoff * span < 1.0:
            raise ConfigError("--cutoff", f"{args.cutoff:g} Hz is below 1/{span:g} s, one "
                              f"cycle over {path}: the filter would keep nothing of the motion "
                              "but its mean (and its design turns singular)")
        q = args.decimate or (10 if fs >= 200.0 else 1)
        left = len(rec) // q
        need = max(4 * MIN_VALID, MIN_SAMPLES_A_FOLD * args.folds)
        if left < need:
            # say what the record needs, and which flags trade for it (a 1000-row record was
            # told "--folds: 10 folds need at least 400", a flag its user never gave)
            fewest = max(4 * MIN_VALID, MIN_SAMPLES_A_FOLD * 2)
            ways = [f"a record of at least {need * q} samples"]
            if left >= fewest:
                ways.append(f"--folds {left // MIN_SAMPLES_A_FOLD}")
            if q > 1 and len(rec) >= need:
                ways.append(f"--decimate {max(1, len(rec) // need)}")
            raise ConfigError("--decimate" if args.decimate else flag,
                              f"{path}: too short: {len(rec)} samples, decimated by "
                              f"{q}{'' if args.decimate else ' (the default)'}, leave {left}; "
                              f"{args.folds} folds{'' if args.folds != 10 else ' (the default)'}"
                              f" need at least {need}: give " + " or ".join(ways))
    check_output_dir(args.out, "--out")


def _keys(text: str) -> tuple[str, ...]:
    return tuple(k.strip() for k in text.split(",") if k.strip())


def _preload_figures() -> None:
    """matplotlib imports in a thread while the record is read and analysed (the figure needs
    it only at the end); an import that fails here fails again, loudly, where it is used."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
    except Exception:  # noqa: BLE001
        pass


def run(args: argparse.Namespace) -> int:
    import threading

    if not (args.no_figure or args.list_effects):
        threading.Thread(target=_preload_figures, daemon=True).start()
    from lvvactl.identify.balances.catalogue import catalogue
    from lvvactl.identify.balances.signals import Recipe
    from lvvactl.identify.diagnosis.figure import residual_figure
    from lvvactl.identify.diagnosis.report import summary, to_json, to_text
    from lvvactl.identify.pipeline import Options, validate
    from lvvactl.identify.records.columns import ColumnMap, load_column_map, with_options
    from lvvactl.identify.selection.select import Criteria

    if args.list_effects:
        for c in catalogue():
            print(f"{c.key:<18} {c.title}\n{'':<18} {c.physical}")
        return 0
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"[validate {time.perf_counter() - t0:5.1f} s] {msg}", file=sys.stderr,
                  flush=True)

    if args.out is None:
        args.out = Path("lvvactl-out") / "validate" / args.record.stem
    base = load_column_map(args.columns) if args.columns else ColumnMap()
    cols = with_options(base, args.col, args.unit, args.scale, args.noise)
    _check(args, cols)
    if args.check:
        print(f"lvvactl validate: {args.record} against {args.model}: every flag, file and the "
              "output folder checked; not run (--check)", file=sys.stderr)
        return 0
    with writing(args.out):
        args.out.mkdir(parents=True, exist_ok=True)
    opts = Options(recipe=Recipe(cutoff_hz=args.cutoff, decimate=args.decimate),
                   criteria=Criteria(min_gain=args.min_gain, max_effects=int(args.max_effects)),
                   folds=int(args.folds), only=_keys(args.only), exclude=_keys(args.exclude),
                   simulate=not args.no_sim, out_dir=args.out, valve=args.valve)
    say(f"{args.record} against {args.model} (first use compiles the plant, ~20 s)")
    res = validate(args.record, args.model, cols, opts, args.holdout, say)
    files = {}
    if res.updated_path:
        files["updated model"] = str(res.updated_path)
    if not args.no_figure:
        with writing(args.out):
            png = residual_figure(res, args.out / f"{args.record.stem}.validate.png")
        files["figure"] = str(png)
    stem = args.out / f"{args.record.stem}.validate"
    files["report"] = f"{stem}.txt, {stem}.json"
    doc = summary(res, files)
    text, js = to_text(doc), to_json(doc)
    with writing(args.out):
        Path(f"{stem}.txt").write_text(text + "\n")
        Path(f"{stem}.json").write_text(js + "\n")
    print(js if args.json else text)
    say(f"done in {time.perf_counter() - t0:.1f} s")
    return 0
