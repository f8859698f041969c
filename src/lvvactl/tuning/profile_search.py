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
# and the loops with it (issue 22, item 7): the position and velocity loops' gains and the
# acceleration feed-forward as factors on the valve's own ('*': multiplies the field). Their
# corrections at cracking were what the profile alone could not take out (+0.6 A); every
# point whose gains break a margin (`MarginRule`) is infeasible
LOOP_BOX: dict[str, tuple[float, float]] = {
    **BOX,
    "gains.pos_gain_1_per_s*": (0.2, 1.5),
    "gains.vel_gain_A_s_per_m*": (0.2, 1.5),
    "gains.vel_integrator_gain_A_per_m*": (0.05, 1.5),
    "gains.acc_ff_A_s2_per_m*": (0.7, 1.3),
}
LOOP_KEYS = ("gains.pos_gain_1_per_s*", "gains.vel_gain_A_s_per_m*",
             "gains.vel_integrator_gain_A_per_m*")


@dataclass(frozen=True)
class MarginRule:
    """Every loop break's phase and gain margins (`lvvactl.tuning.screen.screen_margins`, the
    tune's own screen) at the valve's holding point, with each exchange delay given; the
    tune's defaults (PM 45 deg, GM 6 dB, the plant files' delay range [0, 0] ticks)."""

    pm_deg: float = 45.0
    gm_db: float = 6.0
    delays: tuple[int, ...] = (0,)

    def margins(self, base: Base, case: Case, delay: int) -> dict:
        from lvvactl.tuning.batch import apply_case
        from lvvactl.tuning.linear import operating_points
        from lvvactl.tuning.loops import plant_part
        from lvvactl.tuning.screen import screen_margins

        b = apply_case(base, case)
        hold = operating_points(b.plant, b.gas, b.lift_m)["hold"]
        return screen_margins(plant_part(b.plant, hold, b.gains.control_rate_hz), b.gains,
                              delay)

    def holds(self, base: Base, case: Case) -> bool:
        return all(m.meets(self.pm_deg, self.gm_db) for d in self.delays
                   for m in self.margins(base, case, d).values())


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
    # with a rule, a run counts only if its gains keep every margin: checked lazily, in the
    # order a question asks for runs (≈ 5 ms a check), and remembered
    rule: MarginRule | None = None
    base: Base | None = None
    _kept: dict[int, bool] = field(default_factory=dict, repr=False)

    def keeps_margins(self, r: ProfileRun) -> bool:
        if self.rule is None or not r.feasible:
            return r.feasible
        if id(r) not in self._kept:
            assert self.base is not None
            self._kept[id(r)] = self.rule.holds(self.base, r.case)
        return self._kept[id(r)]

    def _first(self, runs: list[ProfileRun], key) -> ProfileRun | None:  # noqa: ANN001
        return next((r for r in sorted(runs, key=key) if self.keeps_margins(r)), None)

    @property
    def best(self) -> ProfileRun:
        return self._first([r for r in self.runs if r.feasible], lambda r: r.worst) or min(
            self.runs, key=lambda r: r.worst)

    def best_without(self, figure: str) -> ProfileRun:
        """The run with the least worst miss over the targets other than `figure`: if it
        meets them, `figure` is the one that cannot be met with them."""
        def worst(r: ProfileRun) -> float:
            if not r.feasible:
                return np.inf
            return max(abs(m) for k, m in r.misses.items() if k != figure)
        return self._first([r for r in self.runs if r.feasible], worst) or min(self.runs,
                                                                              key=worst)

    def least(self, figure: str, tolerance: float = 0.10) -> ProfileRun | None:
        """The run nearest the target in `figure` among those within `tolerance` of every
        other target (None: no run meets the others)."""
        pool = [r for r in self.runs if r.feasible and all(
            abs(m) <= tolerance for k, m in r.misses.items() if k != figure)]
        return self._first(pool, lambda r: abs(r.misses[figure]))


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
                   box: dict[str, tuple[float, float]] | None = None,
                   rule: MarginRule | None = None) -> ProfileSearch:
    """Three rounds of n Sobol points: the box, then boxes a quarter as wide around the best
    (with `rule`, the best whose gains keep every margin)."""
    box = dict(box or BOX)
    out = ProfileSearch(targets, rule=rule, base=base)
    baseline = {"event.rise_time_s": base.rise_time_s}
    for rnd in range(3):
        pts = _points(n, box, seed + rnd)
        if rnd == 0:
            pts = [baseline, *pts]  # the base's own profile first: what the search improves on
        cases = [_case(base, p) for p in pts]
        rows = run_chunk(base, cases)
        out.runs += [_judge(c, r, targets) for c, r in zip(cases, rows, strict=True)]
        best = out.best.case
        centre = {k: best.get(k, 1.0 if k.endswith("*") else lo) for k, (lo, hi) in box.items()}
        centre["gains.gas_ff_A_rel"] = best.get("gains.gas_ff_A", 0.0) / max(
            gas_force_current(base), 1e-12)
        box = {k: (max(lo, centre[k] - (hi - lo) / 8), min(hi, centre[k] + (hi - lo) / 8))
               for k, (lo, hi) in box.items()}
    return out
