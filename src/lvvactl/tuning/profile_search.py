"""The opening profile's shape searched against target figures (the paper's, for the bench).

The shape's dimensions: the rise time (the opening duration rise + hold kept, so the engine's
valve timing does not change), the S-curve's jerk share, the crack-then-accelerate move
(`crack_lift_fraction`, `crack_time_fraction`, see `lvvactl.controller.trajectory`) and the
gas-force feed-forward (`gas_ff_A`, its decay taken from the scenario's gas load). Each point
is one emulator cycle (`lvvactl.tuning.batch`, the sweep kernel); points of a scrambled Sobol
sequence over the box, then a second round in a box shrunk around the best. The objective is
the largest relative miss over the targets (minimax: "all at once" is what is asked); a run
that faults or does not land is infeasible. Deterministic for a given seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import qmc

from lvvactl.hil.cycles import as_figures
from lvvactl.tuning.batch import Base, Case, run_chunk

# dimension -> (low, high) of the search box; the crack dims at 0 give the plain S-curve
BOX: dict[str, tuple[float, float]] = {
    "event.rise_time_s": (0.013, 0.019),
    "gains.jerk_fraction": (0.0, 0.8),
    "gains.crack_lift_fraction": (0.0, 0.12),
    "gains.crack_time_fraction": (0.1, 0.6),
    "gains.gas_ff_A_rel": (0.0, 1.2),       # relative to p0*A/kf, the gas force at opening
}


@dataclass
class ProfileRun:
    case: Case
    figures: dict[str, float]
    misses: dict[str, float]       # relative miss per target figure
    feasible: bool

    @property
    def worst(self) -> float:
        return max(abs(m) for m in self.misses.values()) if self.feasible else np.inf


@dataclass
class ProfileSearch:
    targets: dict[str, float]
    runs: list[ProfileRun] = field(default_factory=list)

    @property
    def best(self) -> ProfileRun:
        return min(self.runs, key=lambda r: r.worst)

    def best_without(self, figure: str) -> ProfileRun:
        """The run with the least worst miss over the targets other than `figure`: if it
        meets them, `figure` is the one that cannot be met with them."""
        def worst(r: ProfileRun) -> float:
            if not r.feasible:
                return np.inf
            return max(abs(m) for k, m in r.misses.items() if k != figure)
        return min(self.runs, key=worst)


    def least(self, figure: str, tolerance: float = 0.10) -> ProfileRun | None:
        """The run nearest the target in `figure` among those within `tolerance` of every
        other target (None: no run meets the others)."""
        pool = [r for r in self.runs if r.feasible and all(
            abs(m) <= tolerance for k, m in r.misses.items() if k != figure)]
        return min(pool, key=lambda r: abs(r.misses[figure])) if pool else None


def gas_force_current(base: Base) -> float:
    """p0·A/kf: the current that balances the gas force at opening."""
    return (base.gas.pressure_difference_Pa * base.plant.valve_area_m2
            / base.plant.lumped.force_constant_N_per_A)


def _case(base: Base, point: dict[str, float]) -> Case:
    total = base.rise_time_s + base.hold_s
    case = {k: v for k, v in point.items() if k != "gains.gas_ff_A_rel"}
    case["event.hold_s"] = total - point["event.rise_time_s"]
    case["gains.gas_ff_A"] = point.get("gains.gas_ff_A_rel", 0.0) * gas_force_current(base)
    case["gains.gas_ff_decay_lift_m"] = base.gas.decay_lift_m
    if case.get("gains.crack_lift_fraction", 0.0) < 0.005:  # too small to be a crack move
        case["gains.crack_lift_fraction"] = 0.0
    return case


def _points(n: int, box: dict[str, tuple[float, float]], seed: int) -> list[dict[str, float]]:
    names = list(box)
    u = qmc.Sobol(len(names), scramble=True, seed=seed).random(n)
    lo = np.array([box[k][0] for k in names])
    hi = np.array([box[k][1] for k in names])
    return [dict(zip(names, lo + row * (hi - lo), strict=True)) for row in u]


def _judge(case: Case, row: np.ndarray, targets: dict[str, float]) -> ProfileRun:
    fig = as_figures(row)
    misses = {k: fig[k] / v - 1.0 for k, v in targets.items()}
    ok = fig["flags"] == 0 and fig["seated"] == 1 and all(np.isfinite(list(misses.values())))
    return ProfileRun(case, fig, misses, bool(ok))


def search_profile(base: Base, targets: dict[str, float], n: int = 512, seed: int = 12,
                   box: dict[str, tuple[float, float]] | None = None) -> ProfileSearch:
    """Three rounds of n Sobol points: the box, then boxes a quarter as wide around the best."""
    box = dict(box or BOX)
    out = ProfileSearch(targets)
    baseline = {"event.rise_time_s": base.rise_time_s}
    for rnd in range(3):
        pts = _points(n, box, seed + rnd)
        if rnd == 0:
            pts = [baseline, *pts]  # the base's own profile first: what the search improves on
        cases = [_case(base, p) for p in pts]
        rows = run_chunk(base, cases)
        out.runs += [_judge(c, r, targets) for c, r in zip(cases, rows, strict=True)]
        best = out.best.case
        centre = {k: best.get(k, lo) for k, (lo, hi) in box.items()}
        centre["gains.gas_ff_A_rel"] = best.get("gains.gas_ff_A", 0.0) / max(
            gas_force_current(base), 1e-12)
        box = {k: (max(lo, centre[k] - (hi - lo) / 8), min(hi, centre[k] + (hi - lo) / 8))
               for k, (lo, hi) in box.items()}
    return out
