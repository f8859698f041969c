"""Vetoes before anything is written: an effect enters the updated model only if the data
prove it, not because it lowers the equation error.

An equation error can fall while the model gets worse: a term that trades off against the
others, or absorbs an effect outside the library (a periodic encoder error taken for a gas-area
change shrinks the force residual while the simulated position error grows six-fold). So every
effect of the selection is judged, beside the others, by what it does to
- the held-out error: the balances' error on segments left out of the fit (its weighted sum);
- the held-out record's error, when one is given (`--holdout`);
- the simulation (output) error: the model driven by the record's input, as the updated file
  would make it, against the record (`simulate` in balances/).
With the effect and without it (the others refitted), the held-out errors must fall, and the
simulation error must not rise beyond what its change varies between ten segments of the
record (a one-sided paired t-test at 1 %: an open-loop replay drifts, and an effect far below
that drift, a 4 µm encoder wobble, moves it by chance either way) and by a size that matters
(a compared channel's relative error up by min_effect, 0.5 points); an effect that fails one is
rejected and said to be ("rejected: better balance, worse simulation by X"), the one whose
removal helps most first, and the rest judged again without it. Effects the plant
cannot hold (not written: a value out of its bounds, a term the plant has no parameter for) are
judged by the held-out errors only: they are reported, never written.

Beside an "unexplained" verdict an effect must also survive on its own where it entered:
added to the model as given with only the kept effects chosen before it, it must lower the
held-out errors; a term that helps only as part of a set is not written (`alone`). And its
value must not hang on the part of the record the model cannot explain (`stable`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from lvvactl.identify.balances.filters import normal_quantile, student_t_quantile
from lvvactl.identify.selection.fitting import Fit, hac_fit
from lvvactl.identify.selection.search import TrialSearch
from lvvactl.identify.selection.trials import Selection, Step, Trial, split_theta
from lvvactl.identify.selection.update import GAS_KEY

# members, θ, σ -> the simulation errors per way of driving (simulate.simulation_errors), and
# the outcome of writing them (key -> changes, or why not written)
Simulate = Callable[[list, np.ndarray, np.ndarray], tuple[dict | None, dict]]
HoldoutJudge = Callable[[list, np.ndarray], dict[str, float]]
TIE = 1e-9     # relative: a change this small is no change (rounding in the replay)
ALPHA = 0.01   # family-wise level of the stability test
STATE_NAMES = {"x": "position", "v": "velocity", "i": "current", "t": "time"}
SIGNAL_OF = {"ai": "i"}   # the structure's binned signal -> the state it is a function of
FUNCTION_R2 = 0.99   # a column this well reproduced by bins of a signal is made of that signal
FUNCTION_BINS = 64
# Beside an unexplained residual, the energy left unexplained in a balance may be at most this
# share of what the kept terms acting there removed from it. Measured on an outside bench's 160
# records (issue 19, helper-18's simulator): right terms beside its leftovers 0.001-0.02
# (mass, R, L, kf, springs, gas area, viscous, a current delay, in pairs), stand-ins for
# effects outside the library 0.11-1650 (a viscous term for Dahl friction 0.51-0.65, a tight
# spot for LuGre 0.11 and 11, a directional damping for a cubic or piecewise spring 0.19-8.9,
# a mass for backlash 2.2-4.6). A Coulomb friction beside that bench's stiction (0.5-0.68) is
# not written either: the record cannot tell it from a stand-in.
DOMINANCE = 0.05
# Against a residual with no dependence on a state found, only a colour above the noise floor
# (a logger's or a drive's own leftover as often as a missing effect): a fourth outside bench
# (helper-24) wrote stand-ins there at 0.12-0.95 (a secondary circuit on a null record 0.95,
# viscous damping for a v|v| drag 0.16-0.27, a pressure delay for a sensor's lag 0.33-0.54)
# beside right terms at 0.001-0.09 (Coulomb 0.05, kf with mass 0.09); a right gas area on the
# third bench at 0.23 is then UNEXPLAINED, not written.
FLOOR_DOMINANCE = 0.1


def _stack(w: np.ndarray, blocks: int) -> np.ndarray:
    return np.concatenate([w] * blocks)


def _made_of(cols: np.ndarray, w: np.ndarray) -> bool:
    """Whether every column is (to FUNCTION_R2) a function of the signal w (binned)."""
    edges = np.unique(np.quantile(w, np.linspace(0, 1, FUNCTION_BINS + 1)))
    idx = np.clip(np.searchsorted(edges, w, side="right") - 1, 0, max(edges.size - 2, 0))
    nb = max(edges.size - 1, 1)
    for c in cols.T:
        if not np.any(c):
            continue
        means = np.bincount(idx, c, nb) / np.maximum(np.bincount(idx, None, nb), 1)
        res = c - means[idx]
        if 1.0 - float(res @ res) / max(float(c @ c), 1e-300) < FUNCTION_R2:
            return False
    return True


def sim_cost(sim: dict | None) -> float | None:
    """One number for a simulation: the squared relative errors of the channels it compares
    (position and current driven by the voltage or in closed loop; the position driven by the
    current), as the segments' test sums them."""
    if not sim:
        return None
    mode, row = next(iter(sim.items()))
    return row["x_rel"] ** 2 if mode == "current" else row["x_rel"] ** 2 + row["i_rel"] ** 2


def sim_rise(with_: dict, without: dict) -> float:
    """The largest rise of a compared channel's relative error (a fraction)."""
    mode, a = next(iter(with_.items()))
    b = without[mode]
    keys = ("x_rel",) if mode == "current" else ("x_rel", "i_rel")
    return max(a[k] - b[k] for k in keys)


def sim_segments(sim: dict) -> np.ndarray:
    """Per contiguous segment, its part of the compared channels' squared relative errors."""
    mode, row = next(iter(sim.items()))
    x = np.asarray(row["x_rel2_segments"])
    return x if mode == "current" else x + np.asarray(row["i_rel2_segments"])


def worse_beyond_spread(with_: dict, without: dict) -> tuple[bool, float]:
    """Whether the simulation with an effect is worse than without it beyond what the change
    varies between the record's segments: a one-sided paired t-test at ALPHA over the
    segments (a rise within the spread is no proof either way). Returns it and t."""
    d = sim_segments(with_) - sim_segments(without)
    k = d.size
    sd = float(np.std(d, ddof=1)) if k > 1 else 0.0
    if sd <= 0.0:
        return bool(np.sum(d) > 0.0), math.inf if np.sum(d) > 0 else -math.inf
    t = float(np.mean(d) / (sd / math.sqrt(k)))
    return t > student_t_quantile(1.0 - ALPHA, k - 1), t


def sim_text(sim: dict) -> str:
    mode, row = next(iter(sim.items()))
    parts = [f"position {100 * row['x_rel']:.3g} %"]
    if mode != "current":
        parts.append(f"current {100 * row['i_rel']:.3g} %")
    return ", ".join(parts)


@dataclass
class Vetted:
    kept: list[Trial]
    fit: Fit
    rejected: dict[str, str] = field(default_factory=dict)
    applied: list[str] = field(default_factory=list)    # the vetoes that could be applied
    after: dict | None = None                           # the kept set's simulation


class Vetoes:
    """The vetoes of one record: its search (to refit subsets), its replay and held-out record."""

    def __init__(self, search: TrialSearch, simulate: Simulate | None,
                 holdout: HoldoutJudge | None, before: dict | None,
                 say: Callable[[str], None] | None = None,
                 writable: Callable[[list, np.ndarray, np.ndarray], dict] | None = None
                 ) -> None:
        self.s, self.simulate, self.holdout = search, simulate, holdout
        self.say = say or (lambda m: None)
        self._fits: dict[tuple, Fit] = {}
        self.unwritable: dict[str, str] = {}   # found, not written: why
        self.found_values: dict[str, dict] = {}   # and what they were fitted at
        self.writable = writable
        self._sims: dict[tuple, tuple[dict | None, dict]] = {}
        if simulate is not None:
            self._sims[()] = (before, {})
        self.applied = ["held-out segments"] + (["held-out record"] if holdout else []) + (
            ["simulation"] if simulate is not None else [])

    @staticmethod
    def _key(members: list) -> tuple:
        return tuple(sorted((t.cand.key, t.nl) for t in members))

    def fit(self, members: list) -> Fit:
        k = self._key(members)
        if k not in self._fits:
            self._fits[k] = self.s.fit(members, self.s._join(members))
        return self._fits[k]

    def _simulate_many(self, sets: list[list]) -> None:
        todo = [m for m in sets if self._key(m) not in self._sims]
        if self.simulate is None or not todo:
            return
        # the compiled replay releases the interpreter: two at a time on two cores
        with ThreadPoolExecutor(max_workers=2) as pool:
            runs = list(pool.map(lambda m: self.simulate(m, self.fit(m).theta,
                                                         self.fit(m).sigma), todo))
        for m, r in zip(todo, runs, strict=True):
            self._sims[self._key(m)] = r

    def sim(self, members: list) -> tuple[dict | None, dict]:
        self._simulate_many([members])
        return self._sims.get(self._key(members), (None, {}))

    def _cv(self, fit: Fit) -> float:
        return sum(self.s.e.w[b] ** 2 * fit.sse_cv[b] for b in self.s.e.blocks)

    def _why(self, t: Trial, with_: list, without: list, how: str, replay: bool = True) -> str:
        """Why `t` fails beside `without` (with_ = without + t), or ''; `replay`: the
        simulation judged too."""
        fw, fo = self.fit(with_), self.fit(without)
        cw, co = self._cv(fw), self._cv(fo)
        if cw >= co * (1.0 - TIE):
            return (f"rejected: it does not lower the held-out error {how} (weighted sum "
                    f"{co:.4g} -> {cw:.4g})")
        if self.holdout is not None:
            hw, ho = self.holdout(with_, fw.theta), self.holdout(without, fo.theta)
            for b, e0 in ho.items():
                if hw[b] > e0 * (1.0 + self.s.crit.holdout_tol):
                    return (f"rejected: better balance, worse on the held-out record {how}: "
                            f"its {b} error {100 * e0:.3g} -> {100 * hw[b]:.3g} %")
        if not replay:
            return ""
        sw, outcome = self.sim(with_)
        if t.cand.key in self.unwritable or (isinstance(outcome.get(t.cand.key), str)
                                             and t.cand.key != GAS_KEY):
            return ""     # not written (reported why): the replay cannot judge it
        so, _ = self.sim(without)
        cw_s, co_s = sim_cost(sw), sim_cost(so)
        if cw_s is None or co_s is None:
            return ""
        worse, t = worse_beyond_spread(sw, so)
        # and by a size that matters: a compared channel's error up by at least what an effect
        # must be to be named (min_effect: 0.5 points of relative error)
        if worse and sim_rise(sw, so) >= self.s.crit.min_effect:
            return (f"rejected: better balance, worse simulation by "
                    f"{100 * (cw_s / co_s - 1.0):.3g} % {how} ({sim_text(so)} -> "
                    f"{sim_text(sw)}; t = {t:.1f} over the record's segments)")
        return ""

    def _drop_unwritable(self, kept: list) -> list:
        """Effects the model file cannot hold (a value beyond its bound, no parameter for it)
        are reported, not written; the file is written with the others fitted without them,
        so what it holds is one consistent model (a partner fitted beside a term the file
        lacks would be wrong in it)."""
        while kept and self.writable is not None:
            fit = self.fit(kept)
            outcome = self.writable(kept, fit.theta, fit.sigma)
            gone = [t for t in kept if isinstance(outcome.get(t.cand.key), str)
                    and t.cand.key != GAS_KEY]
            if not gone:
                break
            th = split_theta(kept, fit.theta)
            for t in gone:
                self.unwritable.setdefault(t.cand.key, outcome[t.cand.key])
                derived = t.cand.derived(th[t.cand.key], t.nl) if t.cand.derived else {}
                self.found_values.setdefault(t.cand.key, {
                    "title": t.cand.title, "nl": t.nl, "derived": derived,
                    "params": [{"name": n, "unit": u, "value": float(v)}
                               for (n, u), v in zip(t.cand.params, th[t.cand.key],
                                                    strict=True)]})
                self.say(f"{t.cand.key} found, not written: {outcome[t.cand.key]}")
            kept = [t for t in kept if t not in gone]
        return kept

    def run(self, sel: Selection) -> Vetted:
        """Leave-one-out vetoes over the selection, the worst offender removed first."""
        kept = self._drop_unwritable(list(sel.chosen))
        rejected: dict[str, str] = {}
        while kept:
            self._simulate_many([kept] + [[c for c in kept if c is not t] for t in kept])
            fails = []
            for t in kept:
                rest = [c for c in kept if c is not t]
                why = self._why(t, kept, rest, "beside " + (", ".join(c.cand.key for c in rest)
                                                           or "the model as given"))
                if why:
                    sim_rest = sim_cost(self.sim(rest)[0])
                    fails.append((sim_rest if sim_rest is not None else self._cv(
                        self.fit(rest)), t, why))
            if not fails:
                break
            _, worst, why = min(fails, key=lambda f: f[0])
            kept.remove(worst)
            rejected[worst.cand.key] = why
            self.say(f"{worst.cand.key} {why}")
        return self._result(kept, rejected)

    def alone(self, vetted: Vetted) -> Vetted:
        """Beside an unexplained residual: each kept effect must also pay where it entered,
        added to the model as given with only the kept effects chosen before it (a term that
        helps only as part of a set, or once a later one is in, is not proven), in the held-out
        errors. Not in the replay: two effects of one circuit (a saturation and an eddy
        current) can each worsen an open-loop replay alone and better it together, which the
        leave-one-out veto judges."""
        prior: list = []
        kept, rejected = [], dict(vetted.rejected)
        for t in vetted.kept:
            why = self._why(t, [*prior, t], prior, "where it entered, beside " + (
                ", ".join(c.cand.key for c in prior) or "the model as given"), replay=False)
            if why:
                rejected[t.cand.key] = why.replace("rejected: ", "rejected beside an "
                                                   "unexplained residual: ", 1)
                self.say(f"{t.cand.key} {rejected[t.cand.key]}")
                continue
            kept.append(t)
            prior = kept
        if len(kept) == len(vetted.kept):
            return vetted
        return self.run_from(kept, rejected)

    @staticmethod
    def _slices(kept: list) -> list[tuple[object, slice]]:
        """Each kept term with its columns' slice in the joined design."""
        out, k = [], 0
        for t in kept:
            n = len(t.cand.params)
            out.append((t, slice(k, k + n)))
            k += n
        return out

    def stable(self, vetted: Vetted, regions: list[tuple[str, np.ndarray, str, tuple]],
               states: dict[str, np.ndarray]) -> Vetted:
        """Beside an unexplained residual, a term is written only if its value does not hang
        on the part of the record the model cannot explain: all kept terms are fitted on the
        whole record and again without the region where the residual's structure lies. A term
        whose value moves, without the region, by more than its Newey-West error there
        (family-wise at ALPHA over the parameters tested) and by a force or voltage over the
        record at least the size an effect must have (min_effect of the drive), is standing in
        for what happens in the region: a Coulomb friction taking up a tight spot's band is
        one. A term only refitting a small local misfit moves little, and stays.

        A term acting in that balance built of the very signal the structure lies along (its
        candidate's `built_of`: a structural fact, not a correlation; an acceleration is nearly
        proportional to the current where the drive dominates, and a right mass must stay) is
        not written either: the record shows the balance depending on that signal in a way the
        term's form does not (a sensor whose gain differs by the current's sign came out as
        one current gain, with the residual along the current; a Dahl friction as Coulomb
        and viscous terms, the residual along the velocity). Its form is what is wrong, so
        the term stands in for an effect outside the library (outside tester, issue 19)."""
        kept = list(vetted.kept)
        if not kept:
            return vetted
        X = self.s._join(kept)
        blocks = self.s.e.blocks
        w, y = self.s.e.w, self.s.e.y
        rejected = dict(vetted.rejected)
        th_all, _, _ = hac_fit([w[b] * X[b] for b in blocks], [w[b] * y[b] for b in blocks])
        slices = self._slices(kept)
        for state, region, balance, along_all in regions:
            for form in along_all:
                signal = SIGNAL_OF.get(form, form)   # a structure along |i| is made of i too
                if signal not in states or balance not in X:
                    continue
                for t, sl in slices:
                    cols = X[balance][:, sl]
                    if signal in t.cand.built_of and np.any(cols) and \
                            t.cand.key not in rejected:
                        along = STATE_NAMES.get(signal, signal)
                        rejected[t.cand.key] = (
                            f"rejected beside an unexplained residual: its form does not fit "
                            f"the record: the {balance} residual left is structured along "
                            f"{along}, the very signal this term is made of (a stand-in for "
                            f"a dependence on {along} outside the library)")
                        self.say(f"{t.cand.key} {rejected[t.cand.key]}")
            inside = np.asarray(region, bool)
            if min(inside.sum(), (~inside).sum()) < max(20 * X[blocks[0]].shape[1], 50):
                continue     # too few samples on one side to tell two values apart
            th_out, sd_out, _ = hac_fit([w[b] * X[b][~inside] for b in blocks],
                                        [w[b] * y[b][~inside] for b in blocks])
            tested = [(t, sl) for t, sl in slices
                      if not (state in states
                              and _made_of(self.s.e.stacked(self.s._X(t.cand, t.nl)),
                                           _stack(states[state], len(blocks))))]
            if not tested:
                continue
            m = sum(sl.stop - sl.start for _, sl in tested)
            crit = normal_quantile(1.0 - ALPHA / (2.0 * m))
            for t, sl in tested:
                key = t.cand.key
                d = th_all[sl] - th_out[sl]
                z = np.abs(d) / np.maximum(sd_out[sl], 1e-300)
                size = max(float(np.sqrt(np.mean((X[b][:, sl] @ d) ** 2)))
                           / max(self.s.drive[b], 1e-300) for b in blocks)
                j = int(np.argmax(z))
                if z[j] > crit and size >= self.s.crit.min_effect and key not in rejected:
                    name, unit = t.cand.params[j]
                    along = STATE_NAMES.get(state, state)
                    where = "the record's second half" if state == "t" else \
                        f"where the unexplained structure lies along {along}"
                    rejected[key] = (
                        f"rejected beside an unexplained residual: its value hangs on what the "
                        f"model cannot explain: {name} = {th_all[sl][j]:.4g} {unit} from the "
                        f"whole record, {th_out[sl][j]:.4g} ± {sd_out[sl][j]:.2g} without "
                        f"{where} ({z[j]:.1f} σ, > {crit:.2f}; {100 * size:.2g} % of the drive)")
                    self.say(f"{key} {rejected[key]}")
        return self._without_rejected(vetted, rejected)

    def dominant(self, vetted: Vetted, unexplained: list[dict],
                 rms: Callable[[list, np.ndarray], dict[str, float]]) -> Vetted:
        """Beside an unexplained residual, the terms acting in its balance are written only if
        what they explain dwarfs what is left (DOMINANCE): a term that removes about as much as
        stays unexplained may be part of the missing effect taken up in a form the library
        has (a viscous term removes half of a Dahl friction and leaves the other half), and
        the record cannot say which part of its value is its own. `rms(members, θ)` is each
        balance's residual RMS as the report gives it (normalised.errors)."""
        kept = list(vetted.kept)
        if not kept or not unexplained:
            return vetted
        rejected = dict(vetted.rejected)
        before = rms([], self.fit([]).theta)
        after = rms(kept, vetted.fit.theta)
        X = self.s._join(kept)
        for u in unexplained:
            b = u["balance"]
            if b not in X:
                continue
            limit = FLOOR_DOMINANCE if u.get("form") == "above the floor" else DOMINANCE
            acting = [t for t, sl in self._slices(kept) if np.any(X[b][:, sl])
                      and t.cand.key not in rejected]
            removed = before[b] ** 2 - after[b] ** 2
            left = float(u["rms"]) ** 2
            if not acting or left <= limit * max(removed, 0.0):
                continue
            share = left / removed if removed > 0 else math.inf
            unit = "V" if b == "voltage" else "N"
            for t in acting:
                rejected[t.cand.key] = (
                    f"not written beside an unexplained residual: the {b} residual left "
                    f"unexplained ({float(u['rms']):.3g} {unit} RMS) is "
                    f"{100 * share:.3g} % of the energy the {b} terms "
                    f"({', '.join(c.cand.key for c in acting)}) removed (at most "
                    f"{100 * limit:g} %): they may stand in for the effect the library "
                    f"lacks")
                self.say(f"{t.cand.key} {rejected[t.cand.key]}")
        return self._without_rejected(vetted, rejected)

    def _without_rejected(self, vetted: Vetted, rejected: dict[str, str]) -> Vetted:
        """`vetted` as it is if no kept term was rejected, else the vetoes run again on the
        rest (a term's partners refitted without it)."""
        kept = vetted.kept
        if not any(t.cand.key in rejected for t in kept):
            return vetted
        return self.run_from([t for t in kept if t.cand.key not in rejected], rejected)

    def run_from(self, kept: list, rejected: dict[str, str]) -> Vetted:
        sel = Selection(self.fit([]), kept, [], [], {}, "", self.fit(kept) if kept else
                        self.fit([]))
        out = self.run(sel)
        out.rejected = {**rejected, **out.rejected}
        return out

    def _result(self, kept: list, rejected: dict[str, str]) -> Vetted:
        after = self.sim(kept)[0] if kept else None
        return Vetted(kept, self.fit(kept), rejected, list(self.applied), after)


def apply(sel: Selection, v: Vetted) -> None:
    """The selection as the vetoes leave it: the kept effects, their joint fit, a stage for
    what was removed, and each rejection among the flags."""
    if not v.rejected and len(v.kept) == len(sel.chosen):
        return
    gone = [k for k in v.rejected if k in {t.cand.key for t in sel.chosen}]
    gone += [t.cand.key for t in sel.chosen if t not in v.kept and t.cand.key not in gone]
    sel.chosen = list(v.kept)
    sel.final = v.fit
    if gone:
        sel.steps.append(Step("vetoed", None, {}, 0.0, list(v.kept), v.fit, [], gone))
    for k, why in v.rejected.items():
        sel.flags[k] = why
