"""The bench report as text (for people) and as one JSON document (for scripts)."""

from __future__ import annotations

import json
import math

from lvvactl.hil.bench import DISPLAY, BenchReport


def _fmt(value: float, scale: float) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    v = value * scale
    return f"{v:.3g}" if abs(v) < 100 else f"{v:.1f}"


def format_text(report: BenchReport, header: str = "") -> str:
    lines = [header] if header else []
    fitted = _fitted(report)
    tuned = _fitted(report, "tuned")
    head = f"{'valve':8} {'figure':26} {'paper':>9} {'emulated':>9} {'diff':>8}  "
    # the verdict judges the paper's model (the emulated column), not the fitted explanation
    # nor the design tuned for the paper's figures
    lines.append(head + (f"{'best fit':>9} {'diff':>8}  " if fitted else "")
                 + (f"{'tuned':>9} {'diff':>8}  " if tuned else "")
                 + ("target (of emulated)" if fitted or tuned else "target"))
    for r in report.rows:
        scale, unit, _, name = DISPLAY[r.figure]
        label = f"{name} [{unit}]"
        diff = f"{r.diff_pct:+.1f}%" if not math.isnan(r.diff_pct) else "-"
        if r.set_by:
            target = f"set by {r.set_by}"
        elif r.within is None:
            target = ""
        else:
            target = f"±{r.tolerance_pct:g}% " + ("ok" if r.within else "MISS")
        note = f"  ({r.note})" if r.note else ""
        col = ""
        for extra in (fitted, tuned):
            if extra:
                f = extra.get(r.valve, {}).get(r.figure)
                col += (f"{_fmt(f, scale):>9} {100 * (f / r.paper - 1):>+7.1f}%  "
                        if f is not None else f"{'':>9} {'':>8}  ")
        lines.append(f"{r.valve:8} {label:26} {_fmt(r.paper, scale):>9} "
                     f"{_fmt(r.emulated, scale):>9} {diff:>8}  {col}{target}{note}")
    if report.sweep:
        lines += ["", "Energy per cycle against stroke (same rise time and gains)",
                  f"{'valve':8} {'stroke [mm]':>11} {'paper [J]':>10} {'emulated [J]':>13} "
                  f"{'diff':>8}  target"]
        for s in report.sweep:
            ok = "ok" if abs(s["diff_pct"]) <= s["tolerance_pct"] else "MISS"
            lines.append(f"{s['valve']:8} {s['stroke_m'] * 1e3:>11.2f} {s['paper_J']:>10.3f} "
                         f"{s['emulated_J']:>13.3f} {s['diff_pct']:>+7.1f}%  "
                         f"±{s['tolerance_pct']:g}% {ok}")
    if report.pressure:
        lines += ["", "Energy per cycle against pressure difference",
                  f"{'valve':8} {'dp [bar]':>9} {'paper [J]':>10} {'emulated [J]':>13} "
                  f"{'diff':>8}"]
        for p in report.pressure:
            lines.append(f"{p['valve']:8} {p['pressure_difference_Pa'] / 1e5:>9.2f} "
                         f"{p['paper_J']:>10.3f} {p['emulated_J']:>13.3f} "
                         f"{p['diff_pct']:>+7.1f}%")
    if report.fit is not None:
        lines += ["", *fit_lines(report.fit)]
    if report.notes:
        lines += ["", *(f"note: {n}" for n in report.notes)]
    return "\n".join(lines)


def _fitted(report: BenchReport, column: str = "best") -> dict[str, dict[str, float | None]]:
    """{valve: {figure: value}} when a fresh fit is at hand: with the best explanation
    (`best`), or of the design tuned for the paper's figures (`tuned`)."""
    fit = report.fit
    if not fit or fit.get("status") != "fresh":
        return {}
    if column == "tuned":
        return {v: d["tuned"] for v, d in fit["valves"].items() if d.get("tuned")}
    return {v: d["figures"] for v, d in fit["valves"].items() if d["after"] is not None}


def fit_lines(fit: dict) -> list[str]:
    """The best explanation the fit found beside the paper's model, and what it leaves."""
    if fit["status"] != "fresh":
        why = {"missing": "none yet", "stale": "made from other scenario, plant, gains or "
               "paper files than these"}.get(fit["status"], fit["status"])
        return [f"What the paper's model lacks: no fit result for these files ({why}: "
                f"{fit['path']}); `lvvactl fit-paper` writes one (about a minute)."]
    out = ["What the paper's model lacks (lvvactl fit-paper: every candidate effect of the "
           "identification library fitted over all of a valve's figures; 'best fit' column)"]
    for valve, d in fit["valves"].items():
        b, a = d["before"], d["after"]
        if a is None:
            out.append(f"{valve}: no candidate helps (RMS miss {b['rms_miss_pct']:.1f} % over "
                       f"{d['n_figures']} figures, {b['within_target']} within target)")
        else:
            out.append(f"{valve}: {d['best']}: RMS miss {b['rms_miss_pct']:.1f} % -> "
                       f"{a['rms_miss_pct']:.1f} % over {d['n_figures']} figures, within target "
                       f"{b['within_target']} -> {a['within_target']}")
        if d.get("outside_under_best"):
            out.append("  still outside its target with it: " + ", ".join(
                f"{k} {v:+.1f} %" for k, v in d["outside_under_best"].items()))
        un = d["unexplained"]
        out.append("  unexplained by any candidate: " + (", ".join(
            f"{k} (least miss {v:.1f}x its target)" for k, v in un.items()) if un else "none"))
    for valve, d in fit["valves"].items():
        if d.get("tuned_misses_pct"):
            out.append(f"{valve}: no design of its loops and opening profile found that meets "
                       "the paper with every margin kept; the nearest misses by " + ", ".join(
                           f"{k} {v:+.1f} %" for k, v in d["tuned_misses_pct"].items()))
    if any(d.get("tuned") for d in fit["valves"].values()):
        out.append("'tuned' column: the paper's model with its loops and opening profile tuned "
                   "together for the paper's figures, every loop break keeping PM >= 45 deg and "
                   "GM >= 6 dB (lvvactl fit-paper's profile search; the gains and profile in "
                   "its report.json)")
    return out


def to_json(report: BenchReport, extra: dict | None = None) -> str:
    valves: dict[str, dict] = {}
    for r in report.rows:
        valves.setdefault(r.valve, {})[r.figure] = r.as_dict()
    doc = {"valves": valves, "stroke_sweep": report.sweep, "pressure": report.pressure,
           "explanation": report.fit, "notes": report.notes,
           "current_bounds": report.current_bounds, **(extra or {})}
    return json.dumps(doc, indent=2, default=lambda o: None if o != o else str(o))
