"""The diagnosis as text for a person: the same mapping report.summary builds, in order of what
matters (what is missing, what is left unexplained, errors, simulation, residual analysis)."""

from __future__ import annotations

from pathlib import Path

UNIT = {"force": "N", "voltage": "V"}
NOISE_UNIT = {"position": "m", "current": "A", "voltage": "V", "pressure": "Pa"}
HOLDERS = {"magnetic": "the drive (recorded current x declared kf)", "u": "the recorded voltage"}


def _pct(v: float | None) -> str:
    return "   -  " if v is None else f"{100 * v:6.2f}"


def to_text(doc: dict) -> str:
    s = doc["samples"]
    c = s["decimated"]
    lines = [f"lvvactl validate: {Path(doc['record']).name} against {doc['model']} "
             f"({doc['model_kind']})",
             f"record: {s['rows']} rows at {s['rate_hz']:g} Hz, {s['duration_s']:g} s; "
             f"channels {', '.join(s['channels'])}",
             f"recipe: position low-pass {doc['recipe']['cutoff_hz']:g} Hz zero-phase, "
             "central differences, parallel decimation by "
             f"{doc['recipe']['decimate']}; "
             f"{c['kept']} of {c['total']} samples used (rest {c['rest']}, contact "
             f"{c['contact']}, ends {c['ends']})"]
    lines += [f"note: {n}" for n in s["notes"]]
    lines += ["", *_identifiability(doc), ""]
    if doc["missing"]:
        lines.append("MISSING: " + "; ".join(e["title"] for e in doc["effects"]))
    elif doc["nothing_missing"]:
        lines.append("NOTHING MISSING: no candidate explains the residual, and it is white and "
                     f"uncorrelated ({doc['stop_reason']}).")
    elif not doc["unexplained"]:
        lines.append("NOTHING NAMED: no candidate explains the residual and nothing left in it "
                     "is as large as an effect must be, but it is not white: "
                     + "; ".join(f"{b} {white_text(r)}" for b, r in
                                 doc["residual_analysis"].items() if not r["white"])
                     + f" ({doc['stop_reason']}).")
    elif all(u.get("form") == "not judged" for u in doc["unexplained"]):
        lines.append("NOTHING FROM THE LIBRARY explains the residual "
                     f"({doc['stop_reason']}), and whether what is left is noise cannot be "
                     "judged:")
    else:
        lines.append("NOTHING FROM THE LIBRARY explains the residual "
                     f"({doc['stop_reason']}), but it is not noise:")
    lines += _effects(doc)
    for key, changes in doc.get("record_corrections", {}).items():
        lines += [f"  {key}: written: {c}" for c in (changes if isinstance(changes, list)
                                                    else [changes])]
    lines += [f"UNEXPLAINED: {u['text'][len('unexplained: '):]}" for u in doc["unexplained"]]
    lines += _consistency(doc)
    lines += ["", _stage_table(doc), ""]
    lines += _errors_text(doc)
    lines += ["", *_resid_text(doc)]
    if doc["flags"]:
        lines += ["", "flags:"] + [f"  {k}: {v}" for k, v in doc["flags"].items()]
    lines += ["", "ranking on the initial residual (share of the held-out residual each "
              "removes alone):"]
    lines += [f"  {r['key']:<18} {100 * r['explains_held_out']:6.1f} %  {r['title']}"
              for r in doc["ranking"][:8]]
    if doc["files"]:
        lines += ["", "files: " + ", ".join(f"{k} {v}" for k, v in doc["files"].items())]
    return "\n".join(lines)


def _consistency(doc: dict) -> list[str]:
    """The same effects fitted on the held-out record: how far apart, in σ."""
    c = (doc.get("holdout") or {}).get("consistency") or {}
    if not c.get("parameters"):
        return []
    name = Path(doc["holdout"]["record"]).name
    head = ("the records agree" if c["agree"] else "THE RECORDS DISAGREE")
    out = [f"{head}: the same effects fitted on {name} (family-wise limit "
           f"{c['limit_sigma']:.2f} σ):"]
    out += [f"  {r['effect']} {r['name']}: {r['here']:.5g} ± {r['sigma_here']:.2g} here, "
            f"{r['there']:.5g} ± {r['sigma_there']:.2g} there: {r['disagreement_sigma']:.1f} σ "
            "apart" for r in c["parameters"]]
    return out


def _identifiability(doc: dict) -> list[str]:
    ident = doc["identifiability"]
    out = ["identifiability (before fitting): what holds each balance's scale"]
    for b, d in ident.get("balances", {}).items():
        held = [HOLDERS.get(t, t) for t in d["held_by"]]
        out.append(f"  {b}: held by {', '.join(held) or 'nothing'}")
    if "voltage" not in doc["balances"]:
        out.append("  no voltage record: the force balance fixes every force relative to the "
                   "declared force constant (a fitted mass is m/kf times kf)")
    out += [f"  {k}: {v}" for k, v in ident.get("held", {}).items()]
    return out


def _effects(doc: dict) -> list[str]:
    lines = []
    for e in doc["effects"]:
        ps = ", ".join(f"{p['name']} = {p['value']:.5g} ± {p['sigma']:.2g} {p['unit']}"
                       for p in e["params"])
        nl = e.get("nonlinear")
        if nl:
            sd = f" ± {nl['sigma']:.2g}" if nl.get("sigma") else " (± below the search grid)"
            ps += f", {nl['name']} = {nl['value']:.4g}{sd} {nl['unit']}"
        ps += "".join(f", {n} = {v:.4g}" for n, v in e.get("derived", {}).items())
        how = ("found by the best-subset search" if e["explains_held_out"] is None else
               f"removed {100 * e['explains_held_out']:.1f} % of the held-out residual when "
               "added")
        lines.append(f"  {e['title']}: {ps}  ({how})")
        if e.get("one_scale_with"):
            lines.append(f"      one scale with {', '.join(e['one_scale_with'])} on this record: "
                         "its value is relative to theirs, held as the model file declares")
        if "ratio" in e:
            r = e["ratio"]
            lines.append(f"      as a ratio: {r['name']} = {r['value']:.6g} {r['unit']} "
                         f"({r['held']})")
        if "written" in e:
            lines += [f"      written: {w}" for w in e["written"]]
        elif "not_written" in e:
            lines.append(f"      not written: {e['not_written']}")
    if doc["effects"]:
        lines.append(f"  search stopped: {doc['stop_reason']}")
        u = doc.get("uncertainty") or {}
        eff = u.get("effective_samples")
        worth = (f"; the record is worth {eff:.0f} independent samples of its "
                 f"{u.get('samples')} for the least certain parameter" if eff else "")
        lines.append(f"  ± is {u.get('sigma')} ({u.get('hac_lags')} lags{worth}); it does "
                     "not cover a misfit the fit absorbs alike all along the record")
    comp = doc.get("competition") or {}
    if comp:
        lines.append(f"  searched: {comp['searched_subsets']} explanations (subsets of "
                     f"{len(comp['forward']) + len(comp['pool'])} effects, BIC with "
                     f"{comp['n_eff']:.0f} effective samples"
                     + (", bounded" if comp.get("bounded") else "") + "); "
                     + ("forward search's answer kept" if comp["taken"] == comp["forward"]
                        else f"the forward search had {', '.join(comp['forward']) or 'none'}"))
        for k, why in comp.get("undecided", {}).items():
            lines.append(f"  {k}: {why}")
    vet = doc.get("vetoes") or {}
    found = vet.get("found") or {}
    for k, why in (vet.get("not_writable") or {}).items():
        f = found.get(k, {})
        vals = ", ".join(f"{p['name']} = {p['value']:.5g} {p['unit']}" for p in f.get("params", []))
        nl = f" at {f['nl']:.4g}" if isinstance(f.get("nl"), float) else ""
        if f.get("derived"):    # a band's ends, an amplitude: what the searched value means
            nl = "; " + ", ".join(f"{k} = {v:.4g}" for k, v in f["derived"].items())
        lines.append(f"  FOUND, NOT WRITTEN: {f.get('title', k)} ({vals}{nl}): {why}; the "
                     "other effects are fitted without it")
    if vet.get("rejected"):
        lines.append("  not written, by the vetoes (" + ", ".join(vet["applied"]) + "):")
        lines += [f"    {k}: {v}" for k, v in vet["rejected"].items()]
    return lines


def _stage_table(doc: dict) -> str:
    bal = doc["balances"]
    head = "  ".join(f"{b} % (held-out)" for b in bal)
    ho = doc["holdout"]
    if ho:
        head += f"  {Path(ho['record']).name} force %"
    rows = [f"{'model':<38}  {head}"]
    for k, st in enumerate(doc["stages"]):
        name = "as given" if not st["effects"] else f"+ {st['added']}"
        if st["added"] == "refit":
            name = "delays re-searched, all in"
        elif st["added"] == "vetoed":
            name = "after the vetoes"
        elif st["added"] == "best subset":
            name = "best subset"
        if st["dropped"]:
            name += f" (- {', '.join(st['dropped'])})"
        cells = "  ".join(f"{_pct(st[b]['relative'])} ({_pct(st[b]['relative_held_out'])})"
                          for b in bal)
        if ho:
            cells += f"  {_pct(ho['stages'][k]['force']['relative'])}"
        rows.append(f"{name[:38]:<38}  {cells}")
        if st["params"]:
            rows.append("    " + "; ".join(
                f"{key} " + ", ".join(f"{v:.5g}" for v in p["value"])
                + (f" @ {p['nl']:.3g}" if p.get("nl") is not None else "")
                for key, p in st["params"].items()))
    return ("equation error 100·‖r‖/‖drive‖ per stage (the drive as measured: the recorded "
            "current through the declared kf, the recorded voltage):\n" + "\n".join(rows))


def _errors_text(doc: dict) -> list[str]:
    b, a = doc["errors"]["before"], doc["errors"]["after"]
    out = ["errors before -> after:"]
    for k in doc["balances"]:
        out.append(f"  {k} residual RMS {b[k]['rms']:.4g} -> {a[k]['rms']:.4g} {UNIT[k]}, "
                   f"relative {_pct(b[k]['relative'])} -> {_pct(a[k]['relative'])} %")
    sim = doc["simulation"] or {}
    if "unavailable" in sim:
        out.append(f"  simulated: not available: {sim['unavailable']}")
    for mode, before in sim.get("before", {}).items():
        after = sim.get("after", {}).get(mode)
        how = "in closed loop on the recorded reference" if mode == "closed loop" else \
            f"driven by the recorded {mode}"
        line = (f"  simulated, {how}: position RMS {1e6 * before['x_rms_m']:.4g}"
                + (f" -> {1e6 * after['x_rms_m']:.4g}" if after else "") + " um ("
                + f"{_pct(before['x_rel']).strip()}"
                + (f" -> {_pct(after['x_rel']).strip()}" if after else "") + " % of its range)")
        if mode != "current":  # a recorded current replayed as a command carries the loop lag
            line += (f", current {_pct(before['i_rel'])}"
                     + (f" -> {_pct(after['i_rel'])}" if after else "") + " %")
        out.append(line)
    return out


def white_text(r: dict) -> str:
    """The whiteness verdict with the statistic and the inequality that holds."""
    w = r["whiteness"]
    if r["white"]:
        return f"white (band test {w['statistic']:.1f} < {w['limit']:.1f})"
    if not w.get("judged", True) and w.get("floor_above_residual"):
        return (f"NOT JUDGED (the residual {w['residual_rms']:.3g} lies below its noise floor "
                f"{w['noise_floor_rms']:.3g}: the channels' levels too high to judge by)")
    if not w.get("judged", True):
        return (f"NOT JUDGED (band test {w['statistic']:.1f} < {w['limit']:.1f} against the "
                f"highest floor, {w['statistic_lowest_floor']:.1f} >= {w['limit']:.1f} "
                f"against the lowest: {', '.join(w['upper_bound_channels'])} noise only an "
                "upper bound)")
    return f"NOT white (band test {w['statistic']:.1f} >= {w['limit']:.1f})"


def _resid_text(doc: dict) -> list[str]:
    out = ["residual analysis of the final model (resid: excess over the noise floor the "
           "record's channels make, cross-correlation with inputs and states, structure held "
           "out):"]
    for b, r in doc["residual_analysis"].items():
        w, ind = r["whiteness"], r["independence"]
        white = white_text(r)
        worst = max(ind["signals"].items(), key=lambda kv: kv[1]["max_over_bound"])
        peak = (f"{worst[0]} at lag {worst[1]['worst_lag']}, "
                f"{worst[1]['max_over_bound']:.2f}x its family-wise bound")
        corr = (f"uncorrelated at that size (largest: {peak})" if r["uncorrelated"] else
                f"CORRELATED with {ind['worst']['signal']} at lag {ind['worst']['lag']} "
                f"({ind['worst']['rms']:.3g} {UNIT[b]} of it)")
        noise = ", ".join(f"{k} {v:.3g} {NOISE_UNIT[k]}" for k, v in
                          w["channel_noise_rms"].items() if v)
        out.append(f"  {b}: {white}, {'structure left' if r['structure'] else 'no structure'}"
                   f" and nothing correlated above {r['size_min']:.3g} {UNIT[b]} (0.5 % of the "
                   f"drive)" if r["clean"] else f"  {b}: {white}, {corr}, "
                   f"{'structure left' if r['structure'] else 'no structure'} above "
                   f"{r['size_min']:.3g} {UNIT[b]}")
        if r["clean"]:
            out[-1] += f"; {corr}"
        if not r["white"] and w.get("excess_small"):
            out.append(f"      its excess over the floor, {w['excess_rms']:.3g} {UNIT[b]}, is "
                       f"below the size an effect must have ({r['size_min']:.3g} {UNIT[b]}): "
                       "nothing is named for it")
        out.append(f"      residual {w['residual_rms']:.4g} {UNIT[b]} against a noise floor of "
                   f"{w['noise_floor_rms']:.4g} {UNIT[b]} ({noise})")
        if r["structure"]:
            out.append("      structure left (held-out share): " + "; ".join(
                f"{d['form']} {100 * d['share']:.0f} % ({d['where']})" for d in r["structure"]))
        src = w.get("channel_noise_source", {})
        if src:
            out.append("      noise levels: " + "; ".join(f"{k} {v}" for k, v in src.items()))
    return out
