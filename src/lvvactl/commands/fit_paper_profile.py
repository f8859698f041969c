"""The opening-profile part of `lvvactl fit-paper`: can the paper's lift time, peak velocity,
peak current and energy of a valve be met together by a profile the controller can run?"""

from __future__ import annotations

from lvvactl.hil.bench import current_bound, paper_figures
from lvvactl.hil.scenario import Scenario
from lvvactl.hil.setup import setup_valve
from lvvactl.tuning.batch import Base, apply_case, base_from_scenario
from lvvactl.tuning.limits import demand
from lvvactl.tuning.profile_search import LOOP_BOX, MarginRule, ProfileRun, search_profile

TARGETS = ("peak_current_A", "peak_velocity_m_per_s", "lift_time_s", "energy_cycle_J")
TOLERANCE = 0.10
# issue 22, item 7: the paper's peak current within 15 %, the other three within 10 %
TUNED_TOLERANCE = {"peak_current_A": 0.15, "peak_velocity_m_per_s": 0.10,
                   "lift_time_s": 0.10, "energy_cycle_J": 0.10}
DELAYS_SHOWN = (0, 1)  # the margins of a tuned design, without and with a tick of delay


def tuned_for_paper(base: Base, targets: dict[str, float]) -> dict:
    """The loops and the opening profile searched together against the paper's figures
    (`LOOP_BOX`), every point's gains held to the tune's margins at every loop break
    (`MarginRule`: PM >= 45 deg, GM >= 6 dB): the best all at once, its figures, its margins
    with and without a tick of exchange delay, and whether it meets `TUNED_TOLERANCE`."""
    rule = MarginRule()
    res = search_profile(base, targets, box=LOOP_BOX, rule=rule)
    best = res.best
    if not res.keeps_margins(best):
        return {"found": False, "rule": rule.__dict__}
    margins = {}
    for d in DELAYS_SHOWN:
        ms = rule.margins(base, best.case, d)
        margins[str(d)] = {"least_pm_deg": min(m.phase_margin_deg for m in ms.values()),
                           "least_gm_db": min(min(m.gain_margin_db, m.gain_reduction_db)
                                              for m in ms.values()),
                           "every_break_meets": all(m.meets(rule.pm_deg, rule.gm_db)
                                                    for m in ms.values())}
    return {"found": True, **_run(best, base), "rule": {"pm_deg": rule.pm_deg,
                                                        "gm_db": rule.gm_db,
                                                        "delays": list(rule.delays)},
            "figures": {k: best.figures[k] for k in TARGETS}, "margins_by_delay": margins,
            "meets": all(abs(best.misses[k]) <= t for k, t in TUNED_TOLERANCE.items())}


def _reference_need(base: Base, r: ProfileRun) -> float:
    """The peak current the run's reference itself asks for (m·a_ref + the loads at x_ref,
    over kf: `lvvactl.tuning.limits.demand`), before the loops add their corrections."""
    b = apply_case(base, r.case)
    return demand(b.plant, b.gas, b.gains, b.lift_m, b.rise_time_s).peak_current_A


def _run(r: ProfileRun | None, base: Base) -> dict | None:
    if r is None:
        return None
    return {"case": r.case, "misses_pct": {k: 100 * v for k, v in r.misses.items()},
            "worst_pct": 100 * r.worst, "peak_current_A": r.figures["peak_current_A"],
            "reference_need_A": _reference_need(base, r)}


def _least_reference(base: Base, res) -> dict | None:  # noqa: ANN001
    """Among runs with peak velocity and lift time within 10 %: the one whose reference asks
    for the least current (what the profile shape can do before the loops' corrections)."""
    pool = [r for r in res.runs if r.feasible and all(
        abs(r.misses[k]) <= TOLERANCE for k in ("peak_velocity_m_per_s", "lift_time_s"))]
    if not pool:
        return None
    need = [(_reference_need(base, r), k) for k, r in enumerate(pool)]
    return _run(pool[min(need)[1]], base)


def profile_section(sc: Scenario, valves: list[str]) -> tuple[dict, str]:
    """Per valve: the search's best all at once, and for each target the least miss with the
    other three within 10 %; with the least current any profile needs (the physical bound)."""
    paper = paper_figures()["operating_point"]
    doc: dict = {}
    lines = ["Opening-profile search against the paper's figures (rise with rise + hold kept, "
             "jerk, crack-then-accelerate, gas-force feed-forward; 1537 emulator cycles each)"]
    for name in valves:
        spec = paper[name]
        targets = {k: float(spec[k]["value"]) for k in TARGETS}
        base = base_from_scenario(sc, name)
        res = search_profile(base, targets)
        valve = sc.valve(name)
        bound = current_bound(setup_valve(valve, sc.path), spec, valve.gas)
        alone = {k: _run(res.least(k, TOLERANCE), base) for k in TARGETS}
        doc[name] = {"targets": targets, "bench_profile": _run(res.runs[0], base),
                     "best_all_at_once": _run(res.best, base), "least_with_others_within_10pct":
                     alone, "least_current_any_profile_A": bound.current_A}
        b = res.best
        lines += [f"{name}: the bench's profile misses by up to {100 * res.runs[0].worst:.0f} %;"
                  f" the best found, all at once, by up to {100 * b.worst:.0f} % ("
                  + ", ".join(f"{k} {100 * v:+.1f} %" for k, v in b.misses.items()) + ")"]
        for k in TARGETS:
            r = res.least(k, TOLERANCE)
            if r is None:
                lines.append(f"  {k}: no profile found meets the other three within 10 %")
            elif abs(r.misses[k]) <= TOLERANCE:
                lines.append(f"  {k}: met with the other three ({100 * r.misses[k]:+.1f} %)")
            else:
                lines.append(f"  {k}: with the other three within 10 % it misses by "
                             f"{100 * r.misses[k]:+.1f} %: cannot be met with them")
                if k == "peak_current_A":
                    lines.append(f"    that run's reference alone asks for "
                                 f"{_reference_need(base, r):.2f} A (m*a_ref + loads at "
                                 f"x_ref); the loops' corrections make it "
                                 f"{r.figures['peak_current_A']:.2f} A")
        kin = _least_reference(base, res)
        doc[name]["least_reference_need"] = kin
        if kin is not None:
            m = kin["misses_pct"]
            lines.append(f"  least current a reference asks for with peak velocity and lift "
                         f"time within 10 %: {kin['reference_need_A']:.2f} A (peak velocity "
                         f"{m['peak_velocity_m_per_s']:+.1f} %, lift time {m['lift_time_s']:+.1f}"
                         f" %, energy {m['energy_cycle_J']:+.1f} %; its closed-loop peak "
                         f"{kin['peak_current_A']:.2f} A: the loops' corrections)")
        lines.append(f"  least peak current of any profile (physics, hil.least_current): "
                     f"{bound.current_A:.2f} A against the paper's "
                     f"{targets['peak_current_A']:.2f} A")
        tuned = doc[name]["tuned_for_paper"] = tuned_for_paper(base, targets)
        if not tuned["found"]:
            lines.append("  tuned for the paper (loops and profile together, PM >= 45 deg, "
                         "GM >= 6 dB at every break): no point keeps the margins")
            continue
        m = tuned["misses_pct"]
        g = ", ".join(f"{k.split('.')[1].rstrip('*')} x{v:.3g}" for k, v in tuned["case"].items()
                      if k.endswith("*"))
        mg = "; ".join(f"{d} tick(s) of delay: least PM {v['least_pm_deg']:.1f} deg, GM "
                       f"{v['least_gm_db']:.1f} dB" for d, v in tuned["margins_by_delay"].items())
        lines.append("  tuned for the paper (loops and profile together, every point's gains "
                     "held to PM >= 45 deg, GM >= 6 dB at every loop break): " + ", ".join(
                         f"{k} {m[k]:+.1f} %" for k in TARGETS)
                     + (" -- meets the paper (peak current within 15 %, the rest within 10 %)"
                        if tuned["meets"] else " -- does not meet the paper's figures")
                     + f"; gains {g}; {mg}")
    return doc, "\n".join(lines)
