"""The diagnosis as data (one JSON-ready mapping); report_text.py says the same for a person."""

from __future__ import annotations

import json

import numpy as np

from lvvactl.identify.diagnosis.report_text import to_text
from lvvactl.identify.diagnosis.result import Result
from lvvactl.identify.selection.trials import split_theta
from lvvactl.identify.selection.uncertainty import METHOD

__all__ = ["summary", "to_json", "to_text"]


def _num(v: float | None, digits: int = 6) -> float | None:
    return None if v is None or not np.isfinite(v) else float(f"{v:.{digits}g}")


def _clean(obj):  # noqa: ANN001, ANN202
    """Numbers rounded and numpy types made plain, all the way down."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _num(float(obj), 5)
    return obj


def _effects(res: Result) -> list[dict]:
    sel = res.selection
    th = split_theta(sel.chosen, sel.final.theta)
    sd = split_theta(sel.chosen, sel.final.sigma)
    force_only = "voltage" not in res.analysis.y
    jack = split_theta(sel.chosen, np.asarray(res.uncertainty.get("jackknife", sd_all(sel))))
    hac = split_theta(sel.chosen, np.asarray(res.uncertainty.get("hac", sd_all(sel))))
    n_eff = split_theta(sel.chosen, np.asarray(res.uncertainty.get("n_eff", np.full(
        sd_all(sel).size, np.nan))))
    out = []
    for t in sel.chosen:
        k = t.cand.key
        step = next((s for s in sel.steps if s.key == k), None)
        item = {"key": k, "title": t.cand.title, "meaning": t.cand.physical,
                # None: it came in through the best-subset search, not a forward step
                "explains_held_out": _num(step.score, 4) if step is not None else None,
                # σ: the largest of the jackknife's and the two residual-autocovariance
                # estimates (sigma_hac: the larger of those two); the effective independent
                # samples behind it (selection/uncertainty.py)
                "params": [{"name": n, "unit": u, "value": _num(v), "sigma": _num(s, 3),
                            "sigma_jackknife": _num(j, 3), "sigma_hac": _num(h, 3),
                            "effective_samples": _num(e, 3)}
                           for (n, u), v, s, j, h, e in zip(t.cand.params, th[k], sd[k],
                                                            jack[k], hac[k], n_eff[k],
                                                            strict=True)]}
        if t.cand.nonlinear is not None:
            item["nonlinear"] = {"name": t.cand.nonlinear.name, "unit": t.cand.nonlinear.unit,
                                 "value": _num(t.nl), "sigma": _num(t.nl_sigma, 3)}
        if t.cand.derived is not None:
            item["derived"] = {n: _num(v) for n, v in t.cand.derived(th[k], t.nl).items()}
        if k == "mass" and force_only:
            # a force-only balance fixes the mass only relative to the force constant
            m = res.model.mass + float(th[k][0])
            item["ratio"] = {"name": "m/kf", "unit": "kg*A/N", "value": _num(m / res.model.kf),
                             "held": f"kf = {res.model.kf:.6g} N/A as the model declares"}
        if k in sel.scale_groups:
            item["one_scale_with"] = sel.scale_groups[k]
        out_ = res.outcome.get(k)
        if isinstance(out_, list):
            item["written"] = out_
        elif out_:
            item["not_written"] = out_
        out.append(item)
    return out


def _uncertainty(res: Result) -> dict:
    """How every ± was made, and how many independent samples the record is worth for it."""
    u = res.uncertainty
    n_eff = [v for v in u.get("n_eff", []) if np.isfinite(v)]
    return {"sigma": METHOD, "hac_lags": u.get("hac_lags"),
            "lags_from": "the longer of Andrews' AR(1) plug-in bandwidth on the parameters' "
                         "influence series and twice the residual's correlation reach",
            "samples": u.get("samples"),
            "effective_samples": _num(min(n_eff), 3) if n_eff else None,
            "covers": "a residual that is correlated or uneven, and an effect the model lacks "
                      "that varies along the record; not a misfit the fit absorbs alike in "
                      "every segment (only another record, --holdout, can show that)"}


def sd_all(sel) -> np.ndarray:  # noqa: ANN001
    return sel.final.sigma


def summary(res: Result, files: dict[str, str] | None = None) -> dict:
    """Everything the report says, as plain data."""
    sel, a, rec = res.selection, res.analysis, res.rec
    before, after = res.stages[0], res.stages[-1]
    unexplained = res.resid.get("unexplained", [])
    doc = {
        "record": rec.path, "model": str(res.model_path), "model_kind": res.model.kind,
        "samples": {"rows": len(rec), "rate_hz": _num(rec.rate_hz), "duration_s":
                    _num(float(rec.t[-1] - rec.t[0])), "channels": rec.present(),
                    "columns": {q: c.column for q, c in rec.channels.items()},
                    "decimated": a.sig.counts, "notes": rec.notes},
        "recipe": {"cutoff_hz": _num(a.sig.cutoff_hz), "decimate": a.sig.q,
                   "folds": res.folds},
        "balances": list(a.y),
        "missing": bool(sel.chosen),
        # nothing missing: nothing found, nothing left, and every residual white
        "nothing_missing": not sel.chosen and not unexplained and all(
            r["white"] for r in res.resid.get("balances", {}).values()),
        "effects": _effects(res),
        "unexplained": [{k: _clean(v) for k, v in u.items()} for u in unexplained],
        # what the record says of its own channels beside the effects (the encoder's zero)
        "record_corrections": {k: v for k, v in res.outcome.items()
                               if k not in {t.cand.key for t in sel.chosen}},
        "stop_reason": sel.stop_reason,
        "vetoes": res.vetoes or None,
        "flags": sel.flags,
        "competition": _clean(sel.competition) or None,
        "identifiability": _clean(res.scales),
        "ranking": [{"key": r["key"], "title": r["title"], "explains_held_out":
                     _num(max(r["explains"], 0.0), 4)} for r in sel.ranking],
        "errors": {"before": _err(before), "after": _err(after),
                   "normalised_by": {"force": "the recorded current through the declared "
                                     "force constant (a fitted kf or current gain divided out "
                                     "of the residual)", "voltage": "the recorded voltage"}},
        "stages": [{"effects": s["effects"], "added": s.get("added"),
                    "dropped": s.get("dropped", []), **_err(s),
                    "params": s["params"]} for s in res.stages],
        "simulation": _clean(res.simulation) or None,
        "residual_analysis": _clean(res.resid.get("balances", {})),
        "holdout": None,
        "updated_model": str(res.updated_path) if res.updated_path else None,
        "files": files or {},
        "uncertainty": _uncertainty(res),
        "timings_s": {k: _num(v, 3) for k, v in res.timings.items()},
    }
    if res.holdout is not None:
        doc["holdout"] = {"record": res.holdout["record"],
                          "before": _plain(res.holdout["stages"][0]),
                          "after": _plain(res.holdout["stages"][-1]),
                          "stages": [_plain(s) for s in res.holdout["stages"]],
                          "consistency": _clean(res.holdout.get("consistency"))}
    return doc


def _plain(e: dict) -> dict:
    return {b: {"rms": _num(v["rms"]), "relative": _num(v["relative"], 4)} for b, v in e.items()}


def _err(stage: dict) -> dict:
    out = _plain(stage["errors"])
    for b, v in stage["held_out"].items():
        out[b]["relative_held_out"] = _num(v, 4)
    return out


def to_json(doc: dict) -> str:
    return json.dumps(doc, indent=1, ensure_ascii=False)
