"""From a record and a model file to a diagnosis: one ordered walk, each step timed.

  1. read and check the record (and the model; units checked against the model's hardware)
  2. undo the model's sensors, filter, differentiate, mask; each channel's noise from outside
     any residual (balances/)
  3. residuals of the force balance and, with a voltage record, of the voltage balance
  4. identifiability: which scales the record holds (selection/scales.py), before any fit
  5. the search over the candidate library with held-out segments (selection/select.py)
  6. the vetoes (selection/vetoes.py): each effect must lower the held-out errors and the
     simulation error beside the others; beside an unexplained residual, also where it
     entered, be one value inside and outside the residual's structure, and explain far
     more than is left unexplained in its balance
  7. errors before and after, per stage, on this record and on a held-out record if given,
     each normalised by the drive as measured
  8. residual analysis of the final model (diagnosis/resid.py): what is left, and where
  9. the updated parameter file (only what passed the vetoes and the model's own checks), and
     the simulation error before and after
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lvvactl.errors import ConfigError
from lvvactl.identify.balances import balance as bal
from lvvactl.identify.balances.blocks import Analysis, analyse
from lvvactl.identify.balances.catalogue import catalogue
from lvvactl.identify.balances.library import Candidate, Context
from lvvactl.identify.balances.signals import Recipe
from lvvactl.identify.balances.simulate import simulation_errors
from lvvactl.identify.diagnosis import outcomes
from lvvactl.identify.diagnosis.resid import analyse_residuals
from lvvactl.identify.diagnosis.result import Result
from lvvactl.identify.records.columns import ColumnMap
from lvvactl.identify.records.record import Record, check_against_model, read_record
from lvvactl.identify.selection import scales
from lvvactl.identify.selection.fitting import Engine
from lvvactl.identify.selection.normalised import errors, final_residual
from lvvactl.identify.selection.select import Selector
from lvvactl.identify.selection.trials import Criteria
from lvvactl.identify.selection.uncertainty import between_records, honest
from lvvactl.identify.selection.update import (
    apply_effects,
    found_gas,
    header_lines,
    params_of,
    save,
)
from lvvactl.identify.selection.vetoes import Simulate, Vetoes
from lvvactl.identify.selection.vetoes import apply as apply_vetoes
from lvvactl.schema import read_yaml


@dataclass(frozen=True)
class Options:
    recipe: Recipe = Recipe()
    criteria: Criteria = Criteria()
    folds: int = 10
    only: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    simulate: bool = True
    out_dir: Path | None = None        # where the updated file goes; None: not written
    valve: str | None = None           # the valve to read from a multi-valve record


def usable(cands: list[Candidate], a: Analysis, opts: Options) -> list[Candidate]:
    have = {"circuit"} if a.ctx.model.has_circuit else set()
    have |= {"seat"} if a.ctx.model.has_seat else set()
    have |= {"u"} if a.rec.u is not None else set()
    have |= {"p"} if a.rec.p_dif is not None and np.ptp(a.rec.p_dif) > 0 else {"no_p"}
    keys = {c.key for c in cands}
    for k in (*opts.only, *opts.exclude):
        if k not in keys:
            raise ConfigError(f"--only/--exclude {k}", f"unknown effect; known: {', '.join(keys)}")
    out = [c for c in cands if c.available(have) and c.key not in opts.exclude]
    return [c for c in out if c.key in opts.only] if opts.only else out


def validate(record: str | Path, model_path: str | Path, columns: ColumnMap | None = None,
             opts: Options | None = None, holdout: str | Path | None = None,
             progress: Callable[[str], None] | None = None) -> Result:
    opts = opts or Options()
    say = progress or (lambda s: None)
    clock = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    view, params, mpath = bal.load_model(model_path)
    rec = read_record(record, columns, opts.valve)
    check_against_model(rec, view.stop if view.has_seat else None, view.current_limit,
                        view.supply)
    say(f"read {len(rec)} samples at {rec.rate_hz:g} Hz ({', '.join(rec.present())})")
    # the model as given replayed through the record's input needs nothing the selection
    # finds: it runs beside it (the compiled replay releases the interpreter)
    pool = ThreadPoolExecutor(max_workers=1) if opts.simulate else None
    before = pool.submit(simulation_errors, params, rec) if pool else None
    lap("read")
    a = analyse(rec, view, opts.recipe)
    cands = usable(catalogue(), a, opts)
    engine = Engine(a.sig, a.y, opts.folds)
    drive_rms = {b: float(np.sqrt(np.mean(d**2))) for b, d in a.drive.items()}
    terms = scales.model_terms(engine.blocks, engine.w, engine.n, a.terms)
    doc = read_yaml(mpath)
    status = {c.key: scales.status(params.provenance.entries, doc, c.declares) for c in cands}
    a2 = _holdout_analysis(holdout, columns, opts, view) if holdout is not None else None
    judge = (lambda members, theta: {b: v["relative"] for b, v in
                                     errors(a2, members, theta).items()}) if a2 else None
    lap("prepare")
    say(f"{a.sig.counts['kept']} of {a.sig.counts['total']} decimated samples usable; "
        f"trying {len(cands)} candidate effects")
    every = usable(catalogue(), a, Options())          # whatever --only/--exclude keep
    status |= {c.key: scales.status(params.provenance.entries, doc, c.declares) for c in every
               if c.key not in status}
    selector = Selector(engine, a.ctx, cands, drive_rms, opts.criteria, say, terms, status,
                        judge, every)
    sel = selector.run()
    lap("select")
    base = before.result() if before is not None else None
    name = Path(rec.path).name
    replay = _replay(mpath, rec, a.ctx, name) if base is not None else None
    vetoes = Vetoes(selector, replay, judge, None if a.sig.seat_m else base, say,
                    lambda m, th, sd: apply_effects(mpath, m, th, sd, a.ctx, name)[1])
    vetted = vetoes.run(sel)
    resid = analyse_residuals(a, final_residual(a, vetted.kept, vetted.fit.theta),
                              opts.criteria.min_effect)
    if resid["unexplained"] and vetted.kept:
        # beside what the library cannot name, a term must pay on its own and be one value
        states = {k: a.sig.par(getattr(a.sig, k)) for k in ("x", "v", "i")}
        states["t"] = a.sig.t_kept
        again = vetoes.stable(vetoes.alone(vetted), resid["regions"], states)
        if again is not vetted:
            vetted = again
            resid = analyse_residuals(a, final_residual(a, vetted.kept, vetted.fit.theta),
                                      opts.criteria.min_effect)
        for _ in range(3):    # each pass can only remove terms: a fixed point within the kept
            if not (resid["unexplained"] and vetted.kept):
                break
            again = vetoes.dominant(vetted, resid["unexplained"], lambda m, th: {
                b: e["rms"] for b, e in errors(a, m, th).items()})
            if again is vetted:
                break
            vetted = again
            resid = analyse_residuals(a, final_residual(a, vetted.kept, vetted.fit.theta),
                                      opts.criteria.min_effect)
    apply_vetoes(sel, vetted)
    unc = honest(engine, selector._join(sel.chosen), sel.final)
    sel.final.sigma = unc["sigma"]
    for st in sel.steps:        # every ± the report gives, the stages' too
        if st.fit is not sel.final and st.members:
            st.fit.sigma = honest(engine, selector._join(st.members), st.fit)["sigma"]
    lap("vetoes")
    res = Result(rec, mpath, view, params, a, sel, cands, timings=timings, folds=opts.folds)
    res.vetoes = {"applied": vetted.applied, "rejected": vetted.rejected,
                  # found, but what the model file cannot hold: reported, not written
                  "not_writable": dict(vetoes.unwritable), "found": dict(vetoes.found_values)}
    res.stages = outcomes.stages(res, engine)
    res.scales = outcomes.scale_report(terms, engine, sel, status)
    res.uncertainty = {"jackknife": unc["jackknife"].tolist(), "hac": unc["hac"].tolist(),
                       "newey_west": unc["newey_west"].tolist(),
                       "stationary": unc["stationary"].tolist(),
                       "independent": unc["independent"].tolist(), "hac_lags": unc["lags"],
                       "samples": unc["n"], "n_eff": unc["n_eff"].tolist()}
    if a2 is not None:
        res.holdout = outcomes.holdout(res, a2, holdout)
        res.holdout["consistency"] = between_records(sel.chosen, sel.final.theta,
                                                     sel.final.sigma, a2, opts.folds)
    res.resid = resid
    lap("errors+resid")
    if (sel.chosen or a.sig.seat_m) and opts.out_dir is not None:
        doc, res.outcome = apply_effects(mpath, sel.chosen, sel.final.theta, sel.final.sigma,
                                         a.ctx, name)
        if any(isinstance(v, list) for v in res.outcome.values()):
            path = opts.out_dir / f"{Path(rec.path).stem}.updated.yaml"
            res.updated_path = save(doc, path, header_lines(mpath, name, res.outcome))
    elif sel.chosen:
        res.outcome = {t.cand.key: "not written (no output folder)" for t in sel.chosen}
    if pool is not None:
        say("simulating the model driven by the record's input, before and after")
        res.simulation = outcomes.simulate(res, base, vetted.after if sel.chosen else None)
        pool.shutdown()
    lap("update+simulate")
    return res


def _replay(mpath: Path, rec: Record, ctx: Context, name: str) -> Simulate:
    """The record's input through the model as a set of effects would write it."""
    def run(members: list, theta: np.ndarray, sigma: np.ndarray) -> tuple[dict | None, dict]:
        doc, outcome = apply_effects(mpath, members, theta, sigma, ctx, name)
        return simulation_errors(params_of(doc, str(mpath)), rec,
                                 found_gas(members, theta)), outcome
    return run


def _holdout_analysis(path: str | Path, columns: ColumnMap | None, opts: Options,
                      view: bal.ModelView) -> Analysis:
    return analyse(read_record(path, columns, opts.valve), view, opts.recipe)


