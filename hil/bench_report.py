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
    lines.append(f"{'valve':8} {'figure':26} {'paper':>9} {'emulated':>9} {'diff':>8}  target")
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
        lines.append(f"{r.valve:8} {label:26} {_fmt(r.paper, scale):>9} "
                     f"{_fmt(r.emulated, scale):>9} {diff:>8}  {target}{note}")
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
    if report.hypotheses:
        lines += ["", "What could the paper's energy contain that its model leaves out? "
                  "(each run on the emulator)",
                  f"{'valve':8} {'E 0 bar':>8} {'E op.':>8} {'peak i [A]':>10} {'i open [A]':>10} "
                  f"{'gas %':>6}  hypothesis"]
        for h in report.hypotheses:
            lines.append(f"{h['valve']:8} {h['energy_0bar_J']:>8.3f} {h['energy_J']:>8.3f} "
                         f"{h['peak_current_A']:>10.2f} "
                         f"{_fmt(h['open_current_A'], 1.0):>10} {h['gas_share_pct']:>6.1f}  "
                         f"{h['hypothesis']}")
    if report.notes:
        lines += ["", *(f"note: {n}" for n in report.notes)]
    return "\n".join(lines)


def to_json(report: BenchReport, extra: dict | None = None) -> str:
    valves: dict[str, dict] = {}
    for r in report.rows:
        valves.setdefault(r.valve, {})[r.figure] = r.as_dict()
    doc = {"valves": valves, "stroke_sweep": report.sweep, "pressure": report.pressure,
           "hypotheses": report.hypotheses, "notes": report.notes,
           "current_bounds": report.current_bounds, **(extra or {})}
    return json.dumps(doc, indent=2, default=lambda o: None if o != o else str(o))
