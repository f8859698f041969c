"""The tuning report as text: the same document `report.document` builds, in tables."""

from __future__ import annotations

from lvvactl.hil.cycles import UNITS, label
from lvvactl.tuning.copley import copley_text

SHOWN = ("lift_m", "overshoot_m", "response_time_s", "lift_time_s", "close_time_s",
         "seating_velocity_m_per_s", "peak_current_A", "peak_voltage_V",
         "peak_velocity_m_per_s", "energy_open_J", "energy_close_J", "energy_cycle_J",
         "position_error_m", "current_clips", "voltage_clips")
GAIN_LABELS = (("current_kp_V_per_A", "Cp [V/A]"), ("current_ki_V_per_A_s", "Ci [V/(A s)]"),
               ("pos_gain_1_per_s", "Pp [1/s]"), ("vel_gain_A_s_per_m", "Vp [A s/m]"),
               ("vel_integrator_gain_A_per_m", "Vi [A/m]"), ("vel_ff", "Vff"),
               ("acc_ff_A_s2_per_m", "Aff [A s2/m]"), ("vel_filter_hz", "v filter [Hz]"))
MARGIN_KEY = ("PM: the least phase change, either way, that destabilises (lag unless marked "
              "'lead'); GM+: gain increase to instability; GM-: gain reduction to instability "
              "(a conditionally stable loop); Ms = max|S|, Mt = max|T|; disk: the gain (±dB) "
              "and phase (±deg) changes tolerated together")


def _f(v: float | None, scale: float = 1.0, digits: int = 4) -> str:
    return "-" if v is None else f"{v * scale:.{digits}g}"


def _scale(fig: str) -> float:
    return UNITS.get(fig, ("", 1.0))[1]


def quantile_cell(q: dict | None, fig: str) -> str:
    """A figure's p5/p50/p95 over the spread as the report prints it (3 digits, the text's
    unit): `sweep spread --gains DIR` prints its own beside the report's the same way."""
    return "-" if q is None else "/".join(_f(q[k], _scale(fig), 3) for k in ("p5", "p50", "p95"))


def margins_table(ms: dict) -> list[str]:
    """One row a loop break, every margin labelled (see MARGIN_KEY)."""
    head = (f"  {'break':22s}{'broken at':19s}{'others':29s}{'fc Hz':>7s}{'PM deg':>10s}"
            f"{'GM+ dB':>8s}{'GM- dB':>8s}{'Ms':>6s}{'Mt':>6s}{'disk dB/deg':>13s}"
            f"{'bw Hz':>8s}  poles")
    out = [head]
    for name, m in ms.items():
        lead = f"{m['broken_at']:19s}{m['others']:29s}"
        if not m["stable"]:
            out.append(f"  {name:22s}{lead}closed loop UNSTABLE")
            continue
        pm = _f(m["phase_margin_deg"]) + (" lead" if m["phase_margin_sense"] == "lead" else "")
        disk = f"{_f(m['disk_gm_db'], digits=3)}/{_f(m['disk_pm_deg'], digits=3)}"
        out.append(f"  {name:22s}{lead}{_f(m['crossover_hz']):>7s}{pm:>10s}"
                   f"{_f(m['gain_margin_db'], digits=3):>8s}"
                   f"{_f(m['gain_reduction_db'], digits=3):>8s}{_f(m['ms'], digits=3):>6s}"
                   f"{_f(m['mt'], digits=3):>6s}{disk:>13s}{_f(m['bandwidth_hz']):>8s}  "
                   f"{'confirm' if m['verified'] else 'not checked'}")
    return out


def worst_table(p: dict) -> list[str]:
    """Each break's worst draw over the spread (least PM), its margins computed again on
    that draw's own python-control loops."""
    w = p.get("worst_draws") or {}
    if not w:
        return []
    out = ["  worst draw of the spread per break (least PM over the search's and the fresh "
           "draws; margins from that draw's own loops):"]
    for name, d in w.items():
        m, dr = d["margins"], d["drawn"]
        temps = "/".join(f"{t:.0f}" for t in dr.get("coil_temps_C", []))
        if not m["stable"]:
            what = "closed loop UNSTABLE"
        else:
            what = (f"PM {_f(m['phase_margin_deg'], digits=3)} deg at "
                    f"{_f(m['crossover_hz'])} Hz, GM +{_f(m['gain_margin_db'], digits=3)}/-"
                    f"{_f(m['gain_reduction_db'], digits=3)} dB, Ms {_f(m['ms'], digits=3)}, "
                    f"disk {_f(m['disk_gm_db'], digits=3)} dB/{_f(m['disk_pm_deg'], digits=3)}"
                    f" deg")
        out.append(f"    {name:22s}{what}  ({d['of']} draw {d['draw']}: {d['delay_ticks']} "
                   f"tick(s), coils {temps} C, R0 {_f(dr.get('drive_resistance_ohm'), digits=3)}"
                   f" ohm, mass x{_f(dr.get('mass_factor'), digits=4)}, kf "
                   f"x{_f(dr.get('kf_factor'), digits=4)})")
    return out


def spread_table(rows: list[dict]) -> list[str]:
    """The spread judged over, one entry a line: how it is drawn, from where."""
    out = [f"  {'quantity':42s}{'drawn':9s}{'range':>18s}{'sd':>8s}  from; source"]
    for r in rows:
        lo, hi = r["range"]
        unit = f" {r['unit']}" if r["unit"] and r["unit"] != "factor" else ""
        rng = f"{lo:g}..{hi:g}{unit}" if lo != hi else f"{lo:g}{unit}"
        sd = "-" if r["sd"] is None else f"{r['sd']:g}"
        per = ", each branch" if r["per_branch"] else ""
        out.append(f"  {r['name'] + per:42s}{r['distribution']:9s}{rng:>18s}{sd:>8s}  "
                   f"{r['origin']}; {r['source']}")
    return out


def _pct(v: dict) -> str:
    return f"{v['passed']}/{v['samples']} ({100 * v['pass_rate']:.1f} %)"


def _interval(v: dict) -> str:
    i = v["interval"]
    return f"{100 * i['low']:.2f}-{100 * i['high']:.2f} % ({100 * i['confidence']:.3g} %)"


def break_table(sides: list[tuple[str, dict]], key: str) -> list[str]:
    """Per break, each side's worst margins over a draw and its share meeting PM and GM."""
    out = [f"  {'break':22s}" + "".join(f"{s:>50s}" for s, _ in sides)]
    names = next(iter(sides))[1]["spread"]["breaks"] if sides else {}
    if key == "fresh":
        names = (next(iter(sides))[1]["spread"].get("validation") or {}).get("breaks", {})
    for name in names:
        cells = []
        for _, p in sides:
            v = p["spread"] if key == "search" else (p["spread"].get("validation") or {})
            b = v.get("breaks", {}).get(name)
            if b is None:
                cells.append("-")
                continue
            pm = "unstable" if b["unstable"] else f"PM {_f(b['worst_pm_deg'], digits=3)}"
            gm = min((x for x in (b["worst_gm_increase_db"], b["worst_gm_reduction_db"])
                      if x is not None), default=None)
            cells.append(f"{b['met']}/{b['draws']} met; worst {pm}, GM {_f(gm, digits=3)}, "
                         f"Ms {_f(b['worst_ms'], digits=3)}")
        out.append(f"  {name:22s}" + "".join(f"{c:>50s}" for c in cells))
    return out


def _spread(sides: list[tuple[str, dict]], doc: dict) -> list[str]:
    rob = doc["robustness"]
    L = [f"\nspread: {rob['samples'] if rob['mode'] == 'sample' else 'every corner of'} "
         f"{rob['mode']}s (seed {rob['seed']}) for the search, {rob['validation_samples']} "
         f"fresh draws (seed {rob['validation_seed']}) to confirm; each draw its own plant "
         f"and exchange delay, judged on every loop break's margins and every limit less "
         f"{rob['limit_margin']:.0%}; asked {rob['pass_rate']:g}: the search's draw needs "
         f"{rob['search_required']} passes (the asked share plus 1.645 binomial sd), the fresh "
         "draw a Clopper-Pearson interval whose lower end clears it",
         *spread_table(rob["spread"]),
         "  " + " " * 34 + "".join(f"{s:>26s}" for s, _ in sides)]

    def fresh(v: dict) -> str:
        w = v.get("validation")
        return "-" if w is None else _pct(w)

    def fresh_iv(v: dict) -> str:
        w = v.get("validation")
        return "-" if w is None else _interval(w)

    rows = [("search's draw: pass", _pct),
            ("  margins met / limits met", lambda v: f"{v['margins_met']}/{v['limits_met']}"),
            ("  pass at the limits (runs)", lambda v: "-" if v["pass_rate_at_limits"] is None
             else f"{100 * v['pass_rate_at_limits']:.1f} %"),
            ("  binding", lambda v: v["binding"] or "none"),
            ("fresh draw: pass", fresh),
            ("  Clopper-Pearson interval", fresh_iv),
            ("  clears the asked rate", lambda v: "-" if v.get("validation") is None else
             ("yes" if v["validation"]["holds_here"] else "NO")),
            ("  binding", lambda v: "-" if v.get("validation") is None else
             (v["validation"]["binding"] or "none"))]
    for text, fn in rows:
        L.append(f"  {text:34s}" + "".join(f"{fn(p['spread']):>26s}" for _, p in sides))
    for key in ("lift_time_s", "energy_cycle_J", "peak_current_A", "peak_voltage_V",
                "seating_velocity_m_per_s"):
        cells = [quantile_cell(p["spread"]["quantiles"].get(key), key) for _, p in sides]
        L.append(f"  {label(key) + ' p5/p50/p95':34s}" + "".join(f"{c:>26s}" for c in cells))
    L.append("\nmargins over the search's draw, per break (draws meeting PM and GM; the worst "
             "of each margin over the draws, each from its own draw):")
    L += break_table(sides, "search")
    if any(p["spread"].get("validation") for _, p in sides):
        L.append("margins over the fresh draw, per break:")
        L += break_table(sides, "fresh")
    return L


def _breakdown(doc: dict) -> list[str]:
    b = doc.get("breakdown") or {}
    if not b:
        return []
    keys = ("lift_time_s", "energy_cycle_J", "peak_current_A", "peak_voltage_V",
            "seating_velocity_m_per_s")
    L = ["\nwhat each change brings (nominal plant): gains and rise time apart",
         f"  {'':26s}" + "".join(f"{label(k):>26s}" for k in keys)]
    s = b["start"]
    for name, row in b.items():
        cells = []
        for k in keys:
            v, v0 = row[k], s[k]
            d = "" if name == "start" or v is None or not v0 else f" ({100 * (v / v0 - 1):+.0f} %)"
            cells.append(f"{_f(v, _scale(k))}{d}")
        head = f"{name} (rise {row['rise_time_s'] * 1e3:.2f} ms)"
        L.append(f"  {head:26s}" + "".join(f"{c:>26s}" for c in cells))
    return L


def format_text(doc: dict) -> str:
    L = [f"lvvactl tune: {doc['valve']} ({doc['scenario']}), objective {doc['objective']}"]
    lim = doc["limits"]
    L.append(f"limits: shortest rise {lim['shortest_rise_by_current_s'] * 1e3:.2f} ms by the "
             f"current limit, {lim['shortest_rise_by_voltage_s'] * 1e3:.2f} ms by the supply "
             f"({lim['binding']} binds): lift time >= {lim['shortest_lift_time_s'] * 1e3:.2f} ms")
    for name, op in doc["operating_points"].items():
        L.append(f"operating point {name}: x {op['x_m'] * 1e3:.2f} mm, stiffness "
                 f"{op['stiffness_N_per_m'] / 1e3:+.4g} N/mm (gas + extra), damping "
                 f"{op['damping_N_s_per_m']:+.3g} N s/m (friction slope), gas "
                 f"{op['gas_force_N']:.4g} N")
    lin = doc["linear_design"]
    L.append(f"linear design: velocity crossover {lin['velocity_hz']:g} Hz "
             f"({lin['velocity_hz_source']})")
    sides = [("before", doc["before"])] + ([("after", doc["after"])] if doc["after"] else [])
    L.append("\ngains (SI)           " + "".join(f"{s:>14s}" for s, _ in sides)
             + f"{'linear design':>16s}")
    lg = {**lin["gains"], **lin["current_gains"]}
    for key, text in GAIN_LABELS:
        vals = [{**p["gains"], **p["current_gains"]}[key] for _, p in sides]
        L.append(f"  {text:18s} " + "".join(f"{v:14.5g}" for v in vals) + f"{lg[key]:16.5g}")
    L.append("  rise / hold [ms]   " + "".join(
        f"{p['rise_time_s'] * 1e3:7.3g}/{p['hold_s'] * 1e3:<6.3g}" for _, p in sides))
    if all(p.get("spread") for _, p in sides):
        L += _spread(sides, doc)
    L.append(f"\n{MARGIN_KEY}")
    for s, p in sides:
        L.append(f"\nloop margins, {s}, at the lift, exchange delay {p['exchange_delay_ticks']} "
                 "tick(s):")
        L += margins_table(p["margins"]["hold"])
        crack = p["margins"]["crack"]["actuator"]
        L.append(f"  cracking open (gas load's negative spring): whole loop "
                 f"{'stable' if crack['stable'] else 'UNSTABLE'}")
        cost = p["delay_cost"]
        L.append("  exchange delay's cost, PM at the actuator / velocity break: " + ", ".join(
            f"{k} tick(s) {_f(v['actuator']['phase_margin_deg'], digits=3)}/"
            f"{_f(v['velocity']['phase_margin_deg'], digits=3)} deg" for k, v in cost.items()))
        pr = p["position_ratio"]
        L.append(f"  position ratio {_f(pr['tuned'], digits=3)} (velocity crossover "
                 f"{_f(pr['velocity_crossover_hz'])} Hz / position "
                 f"{_f(pr['position_crossover_hz'])} Hz): {pr['why']}")
        L += worst_table(p)
        c = p["compliance"]
        q = p["quantisation_noise"]
        L.append(f"  position compliance to a force on the valve: peak "
                 f"{c['peak_um_per_N']:.3g} um/N at {c['peak_hz']:.3g} Hz; encoder "
                 f"quantisation as noise: {q['i_cmd_rms_A'] * 1e3:.1f} mA RMS command, "
                 f"{q['x_rms_m'] * 1e6:.2f} um RMS position")
    L += _breakdown(doc)
    L.append("\nemulated cycle       " + "".join(f"{s:>12s}" for s, _ in sides)
             + ("      change" if doc["after"] else ""))
    for fig in SHOWN:
        vals = [p["emulated"][fig] for _, p in sides]
        ch = doc.get("change", {}).get(fig)
        cells = [("none" if fig == "overshoot_m" and v is not None and v <= 0 else
                  _f(v, _scale(fig))) for v in vals]  # short of the lift is not an overshoot
        L.append(f"  {label(fig):30s}" + "".join(f"{c:>12s}" for c in cells)
                 + (f"  {ch:+9.1f} %" if ch is not None and doc["after"] else ""))
    for s, p in sides:
        L.append(f"\nlinear prediction against the emulator ({s}):")
        L.append(f"  {'figure':30s}{'linear':>10s} {'emulated':>10s}{'diff':>9s}  agree  note")
        for row in p["agreement"]:
            if isinstance(row["linear"], str):
                L.append(f"  {row['figure']}: linear {row['linear']}; emulated "
                         f"{row['emulated']}  {'yes' if row['agree'] else 'NO '}  {row['note']}")
                continue
            fig = row["figure"]
            d = f"{row['diff_pct']:+.1f}%" if row["diff_pct"] is not None else "-"
            L.append(f"  {label(fig):30s}{_f(row['linear'], _scale(fig)):>10s} "
                     f"{_f(row['emulated'], _scale(fig)):>10s}{d:>9s}  "
                     f"{'yes' if row['agree'] else 'NO '}    {row['note']}")
    if doc["after"]:
        L += ["", copley_text(doc["after"]["copley"], doc["valve"])]
    if doc["search"]:
        s = doc["search"]
        broken = ", ".join(f"{k} {v}" for k, v in sorted(s["broken_by"].items(),
                                                          key=lambda kv: -kv[1]))
        L.append(f"\nsearch: {s['shapes_passed']}/{s['shapes_screened']} loop shapes met the "
                 f"margins; {s['runs']} nominal runs, {s['feasible_runs']} met every limit "
                 f"(broke: {broken or 'none'}); {s['spread_checks']} judged over the spread "
                 f"({s['spread_runs']} runs)")
    L += ["", "notes:"] + [f"  - {n}" for n in doc.get("notes", [])]
    v = doc["verdict"]
    L.append(f"\nverdict: {'CONFIRMED' if v['confirmed'] else 'NOT CONFIRMED'}: {v['reason']}")
    L.append(f"wall time: {doc['wall_s']['total_s']:.1f} s")
    if doc["files"]:
        L.append("files: " + ", ".join(doc["files"]))
    return "\n".join(L)
