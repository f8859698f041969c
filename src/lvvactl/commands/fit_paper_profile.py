"""The opening-profile part of `lvvactl fit-paper`: can the paper's lift time, peak velocity,
peak current and energy of a valve be met together by a profile the controller can run?"""

from __future__ import annotations

from lvvactl.hil.bench import current_bound, paper_figures
from lvvactl.hil.scenario import Scenario
from lvvactl.hil.setup import setup_valve
from lvvactl.tuning.batch import base_from_scenario
from lvvactl.tuning.profile_search import ProfileRun, search_profile

TARGETS = ("peak_current_A", "peak_velocity_m_per_s", "lift_time_s", "energy_cycle_J")
TOLERANCE = 0.10


def _run(r: ProfileRun | None) -> dict | None:
    if r is None:
        return None
    return {"case": r.case, "misses_pct": {k: 100 * v for k, v in r.misses.items()},
            "worst_pct": 100 * r.worst}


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
        alone = {k: _run(res.least(k, TOLERANCE)) for k in TARGETS}
        doc[name] = {"targets": targets, "bench_profile": _run(res.runs[0]),
                     "best_all_at_once": _run(res.best), "least_with_others_within_10pct":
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
        lines.append(f"  least peak current of any profile (physics, hil.least_current): "
                     f"{bound.current_A:.2f} A against the paper's "
                     f"{targets['peak_current_A']:.2f} A")
    return doc, "\n".join(lines)
