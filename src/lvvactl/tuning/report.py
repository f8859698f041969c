"""The tuning report as one JSON-able document: margins, spread, predictions, proof, verdict.

Agreement between the linear prediction and the emulator is judged figure by figure with the
tolerances below; where they part, the note names the effect the linear model leaves out,
found from the runs themselves (a limit that bit, the seat, the gas load at opening, the
holding current), not assumed.

The verdict confirms gains only when all three hold: the harness's nominal run meets every
limit, every loop break keeps the margins (with the design's exchange delay), and the runs
over the spread pass the required share.
"""

from __future__ import annotations

import math

from lvvactl.tuning.breaks import BREAKS
from lvvactl.tuning.copley import copley_rows
from lvvactl.tuning.margins import Margins
from lvvactl.tuning.proof import Proof
from lvvactl.tuning.robust import VALIDATION_SEED_OFFSET, quantiles
from lvvactl.tuning.search import BOX, GAIN_FIELDS, violations
from lvvactl.tuning.tuner import TuneResult

# figure -> (relative tolerance, absolute tolerance): agree if within either
TOLERANCE = {
    "lift_time_s": (0.05, 2e-4), "response_time_s": (0.10, 3e-4), "close_time_s": (0.05, 2e-4),
    "overshoot_m": (0.0, 1e-5), "peak_current_A": (0.10, 0.05), "peak_voltage_V": (0.10, 1.0),
    "peak_velocity_m_per_s": (0.05, 0.01), "energy_open_J": (0.10, 0.005),
    "energy_close_J": (0.10, 0.005), "energy_cycle_J": (0.10, 0.005),
    "position_error_m": (0.0, 1e-5), "seating_velocity_m_per_s": (0.25, 0.005),
}
CHANGE = ("lift_m", "response_time_s", "lift_time_s", "close_time_s",
          "seating_velocity_m_per_s", "peak_current_A", "peak_voltage_V",
          "peak_velocity_m_per_s", "energy_open_J", "energy_close_J", "energy_cycle_J",
          "position_error_m")


def _num(v: float) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def _why(fig: str, p: Proof, r: TuneResult) -> str:
    """The effect the linear model leaves out that explains this figure's miss."""
    e = p.emulated
    if e["voltage_clips"] > 0 and fig in ("peak_voltage_V", "lift_time_s", "energy_open_J",
                                          "energy_close_J", "energy_cycle_J", "overshoot_m"):
        return f"the 60 V supply clipped the drive for {e['voltage_clips']:.0f} periods"
    if e["current_clips"] > 0 and fig.startswith(("peak_", "energy", "lift")):
        return f"the current limit clipped {e['current_clips']:.0f} periods"
    if fig == "seating_velocity_m_per_s":
        return ("the emulated valve lands on a stiff seat, with the holding current switched "
                "in at the seat band; the linear loop has no seat")
    crack = p.margins.get("crack", {}).get("actuator")
    gas = r.points["crack"].stiffness_N_per_m
    if gas < 0 and fig in ("response_time_s", "peak_current_A", "overshoot_m", "energy_open_J",
                           "energy_cycle_J", "peak_voltage_V", "lift_time_s"):
        state = "unstable" if crack is not None and not crack.stable else "stable"
        return (f"at opening the gas load is a negative spring of {-gas / 1e3:.0f} N/mm "
                f"(linearised closed loop {state} there) over its first "
                f"{r.base.gas.decay_lift_m * 1e3:.2f} mm; the prediction carries it as a force "
                "along the reference, the valve meets it where it actually is")
    if fig.startswith("energy"):
        return "the holding current on the seat, absent from the linear model"
    return "friction, quantisation and the contact model, absent from the linear model"


def agreement(p: Proof, r: TuneResult) -> list[dict]:
    rows = []
    for fig, (rel, ab) in TOLERANCE.items():
        lin, emu = p.linear[fig], p.emulated[fig]
        agree = (math.isfinite(lin) and math.isfinite(emu)
                 and abs(lin - emu) <= max(ab, rel * abs(emu)))
        rows.append({"figure": fig, "linear": _num(lin), "emulated": _num(emu),
                     # a percentage of a figure inside its absolute tolerance says nothing
                     "diff_pct": _num(100 * (lin / emu - 1) if abs(emu) > ab else math.nan),
                     "agree": agree, "note": "" if agree else _why(fig, p, r)})
    for key, st in p.steps.items():
        lf, ef = st["linear"]["figures"], st["emulated"]["figures"]
        agree = (lf.reached == ef.reached and abs(lf.peak_pct - ef.peak_pct) <= 3.0
                 and abs(lf.rise_time_s - ef.rise_time_s) <= 0.1 * ef.rise_time_s)
        note = "" if agree else (
            f"a {st['step']['delta_m'] * 1e6:.0f} um step asks for forces of the order of "
            "the friction (0.25-0.3 N) and a few encoder counts: linear theory does not hold")
        rows.append({"figure": f"{key} step {st['step']['delta_m'] * 1e3:g} mm",
                     "linear": lf.words(), "emulated": ef.words(), "diff_pct": None,
                     "agree": agree, "note": note})
    return rows


DRAWN_SHOWN = ("delay_ticks", "coil_temps_C", "resistance_factors", "inductance_factors",
               "drive_resistance_ohm", "mass_factor", "kf_factor", "gas_factor",
               "supply_factor")


def position_ratio(p: Proof, r: TuneResult) -> dict:
    """The position ratio the gains have (velocity crossover, position open, over the
    position crossover), against the default or asked one, and why they differ."""
    ms = p.margins["hold"]
    fv, fp = ms["velocity"].crossover_hz, ms["position"].crossover_hz
    have = fv / fp if fp and math.isfinite(fv) and math.isfinite(fp) else math.nan
    t = r.options.targets
    asked = "position_ratio" in t.asked
    if asked:
        why = "asked: held fixed in the search (exact crossovers)"
    elif p.label == "before":
        why = "the starting gains' own"
    elif not r.options.search:
        why = "the linear design's"
    else:
        lo, hi = BOX["position_ratio"]
        why = (f"not asked: the default {t.position_ratio:g} is where the linear design "
               f"starts; the search frees the ratios not asked (over {lo:g}-{hi:g}) for the "
               f"objective and found {have:.2f}; --position-ratio {t.position_ratio:g} holds "
               "the default")
    return {"tuned": have, "default": t.position_ratio, "asked": asked, "why": why,
            "velocity_crossover_hz": fv, "position_crossover_hz": fp}


def margins_doc(ms: dict[str, Margins]) -> dict:
    return {name: {**m.as_dict(), "broken_at": BREAKS[name][0], "others": BREAKS[name][1]}
            for name, m in ms.items()}


def margins_met(p: Proof, r: TuneResult) -> bool:
    c = r.options.constraints
    return all(m.meets(c.pm_deg, c.gm_db) for m in p.margins["hold"].values())


def proof_doc(p: Proof, r: TuneResult) -> dict:
    d = p.plant.drive
    si = {**{k: getattr(p.gains, k) for k in GAIN_FIELDS},
          "current_kp_V_per_A": d.current_kp_V_per_A,
          "current_ki_V_per_A_s": d.current_ki_V_per_A_s}
    v = p.verdict
    return {
        "gains": {k: getattr(p.gains, k) for k in GAIN_FIELDS},
        "current_gains": {k: si[k] for k in ("current_kp_V_per_A", "current_ki_V_per_A_s")},
        "copley": copley_rows(si),
        "rise_time_s": p.rise_time_s, "hold_s": p.hold_s,
        "emulated": {k: _num(x) for k, x in p.emulated.items()},
        "linear": {k: _num(x) for k, x in p.linear.items()},
        "exchange_delay_ticks": p.delay_ticks,
        "margins": {op: margins_doc(ms) for op, ms in p.margins.items()},
        "margins_met": margins_met(p, r),
        "delay_cost": {str(k): {n: m.as_dict() for n, m in ms.items()}
                       for k, ms in p.delay_cost.items()},
        "compliance": p.compliance,
        "broken": violations(p.emulated, r.options.constraints),
        "spread": None if v is None else {
            **v.as_dict(r.options.constraints.pm_deg, r.options.constraints.gm_db),
            "quantiles": quantiles(v.figures)},
        "quantisation_noise": p.noise,
        "worst_draws": {name: {"draw": w["draw"], "of": w["of"],
                               "delay_ticks": w["delay_ticks"],
                               "drawn": {k: w["drawn"][k] for k in DRAWN_SHOWN
                                         if k in w["drawn"]},
                               "margins": w["margins"].as_dict()}
                        for name, w in p.worst.items()},
        "position_ratio": position_ratio(p, r),
        "steps": {k: {"delta_m": s["step"]["delta_m"], "window_s": s["step"]["window_s"],
                      "slowest_tau_s": s["step"]["slowest_tau_s"],
                      "linear": {**s["linear"]["figures"].as_dict(),
                                 "words": s["linear"]["figures"].words()},
                      "emulated": {**s["emulated"]["figures"].as_dict(),
                                   "words": s["emulated"]["figures"].words()}}
                  for k, s in p.steps.items()},
        "agreement": agreement(p, r),
    }


def verdict(r: TuneResult) -> dict:
    """Whether the tuned (or, without a search, the linear-design) gains are confirmed."""
    a = r.after
    if a is None:
        return {"confirmed": False, "reason": "no search was asked for" if not
                r.options.search else "the search found no gains that hold"}
    broken = violations(a.emulated, r.options.constraints)
    why = []
    if broken:
        why.append(f"the nominal run breaks: {', '.join(broken)}")
    if a.firmware:
        why.append(f"the firmware would refuse them: {a.firmware}")
    if not margins_met(a, r):
        bad = [k for k, m in a.margins["hold"].items()
               if not m.meets(r.options.constraints.pm_deg, r.options.constraints.gm_db)]
        why.append(f"margins short at: {', '.join(bad)}")
    v = a.verdict
    if v is not None and not v.holds_here:
        why.append(f"the search's draw passes {v.passed}/{v.total}, needs {v.required} "
                   f"(binding: {v.binding})")
    w = v.validation if v is not None else None
    if v is not None and w is None:
        why.append("no fresh draw judged")
    elif w is not None and not w.holds_here:
        lo, hi = w.interval
        why.append(f"the fresh draw passes {w.passed}/{w.total}: its {100 * w.confidence:g} % "
                   f"Clopper-Pearson interval {100 * lo:.2f}-{100 * hi:.2f} % does not clear "
                   f"the asked {w.rate:g} (binding: {w.binding})")
    ok = not why
    if ok and w is not None:
        lo, hi = w.interval
        text = (f"the nominal run meets every limit, every loop break keeps its margins, the "
                f"search's draw passes {v.passed}/{v.total} and the fresh draw "
                f"{w.passed}/{w.total}, whose {100 * w.confidence:g} % Clopper-Pearson "
                f"interval {100 * lo:.2f}-{100 * hi:.2f} % clears {w.rate:g}")
    else:
        text = "; ".join(why) if why else ("the nominal run meets every limit and every "
                                           "loop break keeps its margins")
    return {"confirmed": ok, "reason": text}


def document(r: TuneResult, files: list[str]) -> dict:
    o, lim, rob = r.options, r.limits, r.options.robustness
    plant_d, g_lin = r.linear_design
    doc = {
        "valve": o.valve, "scenario": o.scenario, "objective": o.objective, "seed": o.seed,
        "targets": {**{k: getattr(o.targets, k) for k in ("current_hz", "velocity_hz",
                                                          "zero_ratio", "position_ratio",
                                                          "filter_hz", "pm_deg", "gm_db",
                                                          "delay_ticks")},
                    "asked": sorted(o.targets.asked)},
        "constraints": {k: (_num(v) if not isinstance(v, bool) else v)
                        for k, v in o.constraints.__dict__.items()},
        "robustness": {"mode": rob.mode, "samples": rob.samples, "pass_rate": rob.pass_rate,
                       "limit_margin": rob.limit_margin, "seed": rob.seed,
                       "validation_samples": rob.validation_samples,
                       "validation_seed": rob.seed + VALIDATION_SEED_OFFSET,
                       "confidence": rob.confidence,
                       "search_required": r.spread_required,
                       "spread": r.spread_declared.rows()},
        "limits": {"shortest_rise_by_current_s": lim.by_current_s,
                   "shortest_rise_by_voltage_s": lim.by_voltage_s,
                   "shortest_lift_time_s": lim.shortest_s * lim.lift_time_fraction,
                   "binding": lim.binding},
        "operating_points": {k: dict(op.__dict__) for k, op in r.points.items()},
        "breaks": {k: {"broken_at": a, "others": b} for k, (a, b) in BREAKS.items()},
        "linear_design": {"velocity_hz": r.linear_velocity_hz,
                          "velocity_hz_source": "asked" if "velocity_hz" in o.targets.asked
                          else "the highest crossover the margins allow",
                          "gains": {k: getattr(g_lin, k) for k in GAIN_FIELDS},
                          "current_gains": {
                              "current_kp_V_per_A": plant_d.drive.current_kp_V_per_A,
                              "current_ki_V_per_A_s": plant_d.drive.current_ki_V_per_A_s},
                          "margins": margins_doc(r.linear_margins)},
        "search": None if r.search is None else {
            "shapes_screened": r.search.shapes_screened, "shapes_passed": r.search.shapes_passed,
            "runs": r.search.runs, "feasible_runs": r.search.feasible_runs,
            "spread_checks": r.search.spread_checks, "spread_runs": r.search.spread_runs,
            "broken_by": r.search.binding, "spread_broken_by": r.search.spread_binding},
        "before": proof_doc(r.before, r),
        "after": proof_doc(r.after, r) if r.after else None,
        "breakdown": r.breakdown,
        "verdict": verdict(r), "notes": notes(r), "files": files, "wall_s": r.wall_s,
    }
    if r.after is not None:
        # relative change of the figures that keep their sign (not overshoot or counters)
        doc["change"] = {k: _num(100 * (r.after.emulated[k] / r.before.emulated[k] - 1))
                         for k in r.after.emulated if k in CHANGE and r.before.emulated[k]}
    return clean(doc)


def notes(r: TuneResult) -> list[str]:
    """What the linear view leaves out, measured on this valve."""
    out = []
    p = r.after or r.before
    crack = r.points["crack"]
    if crack.stiffness_N_per_m < 0:
        stable = p.margins["crack"]["actuator"].stable
        out.append(
            f"cracking open, the gas load ({crack.gas_force_N:.1f} N) falls with lift: a "
            f"negative spring of {-crack.stiffness_N_per_m / 1e3:.0f} N/mm; the whole loop "
            f"linearised there is {'stable' if stable else 'UNSTABLE'}. It lasts the first "
            f"{r.base.gas.decay_lift_m * 1e3:.2f} mm of lift, which the feed-forward carries "
            "the valve through; margins are taken at the lift (gas decayed); --crack-stable "
            "makes a stable crack-open loop a constraint.")
    out.append("margins include the CAN exchange delay of the design (--exchange-delay); the "
               "emulated proof runs in process (delay 0) and is compared with a prediction at "
               "delay 0; the spread's runs include the delays of --delay.")
    out.append("the linear prediction runs the controller's own reference and carries the gas "
               "load and dry friction as forces along it; it has no seat, no current or "
               "voltage limit and no quantisation (the 1 um encoder enters the loops as a "
               "noise input n).")
    return out


def clean(obj: object) -> object:
    """JSON has no NaN or infinity: they become null."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "item") and not isinstance(obj, str):  # numpy scalars
        return clean(obj.item())
    return obj
