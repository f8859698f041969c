"""Selection over competing explanations: the forward search's answer against the subsets of
every effect that passed its tests at some round, scored alike.

A greedy forward search can be led off by its first step: a declared model whose mass is low and
resistance high looks, one effect at a time, most like a current-sensor gain (it acts in both
balances), and the mass and the resistance then come in beside it. So once the forward search
(with its backward pruning) has stopped, a stepwise exchange search starts from its answer over
the effects it found worth taking at some round (the pool, at most MAX_POOL): the answer's own
subsets (backward elimination, down to three fewer), each of its effects exchanged for one of
the pool's, and one of the pool's added; the best of those becomes the centre, until none is
better (at most MAX_SUBSETS fits; the size of the search is reported). Each subset is fitted
jointly and is an explanation only if every effect in it is physical (bounds), significant
(|θ|/σ ≥ min_z) and of a size that matters (‖X·θ‖ ≥ min_effect of the drive): a term that trades
off to nearly nothing is not part of an explanation. Explanations are scored by BIC with the
record's effective number of samples: n_eff = N/τ, τ the residual's integrated autocorrelation
time (Bartlett-weighted), so correlated leftovers do not count as independent evidence: BIC = Σ
over balances of n_eff,b·ln(SSE_b/n) + k·ln(n_eff), each balance with its own noise level (a fit
that buys a little in one balance with much in the other is no better). Two explanations whose
BIC differ by less than 2·ln(99) (a Bayes factor below 99:1, by BIC's approximation) are not
distinguishable by this record. The lowest BIC is taken (of explanations with the same
prediction, to rounding, the simpler names); if another explanation alike to it is not nested in
it (nor it in the other) and predicts differently, the record cannot say which: only the effects
they share are kept, the others are reported "not distinguishable by this record" with what
would tell them apart (where their predictions differ most). A subset that fails only by an
effect's size is no explanation to take, but one alike to the taken is still its rival: the
size limit says what is worth naming, not which of two alike explanations is true.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from lvvactl.identify.selection.checks import bounds_problem
from lvvactl.identify.selection.fitting import Fit
from lvvactl.identify.selection.trials import Trial

MAX_POOL = 8
MAX_SUBSETS = 160
SMALL = "% of the drive's"   # how a size refusal ends
DELTA_BIC = 2.0 * math.log(99.0)     # posterior odds 99:1 between two explanations
SAME = 1e-6                          # predictions this close (of the drive) are one explanation


@dataclass
class Explanation:
    members: list[Trial]
    fit: Fit
    k: int                       # linear parameters (a searched nonlinear one counts too)
    bic: float = math.inf
    why_not: str = ""            # '' when it is an explanation (every member passes)
    small: bool = False          # it fails only by a member's size (physical, significant)

    @property
    def keys(self) -> frozenset[str]:
        return frozenset(t.cand.key for t in self.members)

    def label(self) -> str:
        return "{" + ", ".join(sorted(self.keys)) + "}" if self.members else "{}"


@dataclass
class Competition:
    searched: int                                  # subsets fitted
    pool: list[str]
    n_eff: float
    best: Explanation | None = None
    taken: Explanation | None = None
    alike: list[Explanation] = field(default_factory=list)
    undecided: dict[str, str] = field(default_factory=dict)   # key -> why not written
    same: dict[str, str] = field(default_factory=dict)        # key -> another name for it
    forward: frozenset[str] = frozenset()
    bounded: bool = False                          # the subsets were more than MAX_SUBSETS

    def summary(self) -> dict:
        return {"searched_subsets": self.searched, "pool": self.pool,
                "n_eff": self.n_eff, "criterion": "BIC with n_eff",
                "not_distinguishable_within": DELTA_BIC, "bounded": self.bounded,
                "forward": sorted(self.forward),
                "taken": sorted(self.taken.keys) if self.taken else [],
                "best": {"effects": sorted(self.best.keys), "bic": self.best.bic}
                if self.best else None,
                "alike": [{"effects": sorted(e.keys), "bic": e.bic,
                           "delta_bic": e.bic - self.best.bic} for e in self.alike],
                "undecided": dict(self.undecided), "same": dict(self.same)}


def effective_samples(e: dict[str, np.ndarray], lags: int = 50) -> float:
    """Σ over balances of n/τ, τ = 1 + 2·Σ (1 − k/(L+1))·ρ_k, the residual's integrated
    autocorrelation time (Bartlett-weighted over L lags, never below 1)."""
    out = 0.0
    for r in e.values():
        r = r - r.mean()
        den = float(r @ r)
        if den <= 0.0:
            out += r.size
            continue
        L = min(lags, r.size // 4)
        rho = np.array([float(r[: r.size - k] @ r[k:]) / den for k in range(1, L + 1)])
        tau = max(1.0 + 2.0 * float(np.sum((1.0 - np.arange(1, L + 1) / (L + 1)) * rho)), 1.0)
        out += r.size / tau
    return out


class Subsets:
    """The bounded search over the pool's subsets, with the search's fits."""

    def __init__(self, search) -> None:  # noqa: ANN001  (a TrialSearch; circular import)
        self.s = search

    def _params(self, members: list[Trial]) -> int:
        return sum(len(t.cand.params) + (t.cand.nonlinear is not None) for t in members)

    def explain(self, members: list[Trial], n_eff: float) -> Explanation:
        s = self.s
        fit = s.fit(members, s._join(members))
        ex = Explanation(list(members), fit, self._params(members))
        # each balance its own (unknown) noise level: the log-likelihood is a sum over them,
        # so no balance's error can be traded for a small gain in the other's
        n = s.e.n
        share = n_eff / (n * len(s.e.blocks))
        ex.bic = sum(share * n * math.log(max(fit.sse[b], 1e-300) / n) for b in s.e.blocks) \
            + ex.k * math.log(max(n_eff, 2.0))
        ex.why_not = self._why_not(members, fit)
        ex.small = ex.why_not.endswith(SMALL)
        return ex

    def _why_not(self, members: list[Trial], fit: Fit) -> str:
        s, c = self.s, self.s.crit
        problem = bounds_problem(s.ctx, members, fit.theta)
        if problem:
            return problem
        k = 0
        for t in members:
            n = len(t.cand.params)
            th, sd = fit.theta[k:k + n], fit.sigma[k:k + n]
            z = float(np.max(np.abs(th) / np.maximum(sd, 1e-300)))
            size = max(float(np.sqrt(np.mean((t.X[b] @ th) ** 2))) / max(s.drive[b], 1e-300)
                       for b in s.e.blocks)
            if z < c.min_z:
                return f"{t.cand.key} is {z:.1f} standard errors from zero"
            if size < c.min_effect:
                return f"{t.cand.key}'s size is {100 * size:.2f} {SMALL}"
            k += n
        return ""

    def _neighbours(self, around: list[Trial], items: list[Trial]) -> list[list[Trial]]:
        """Subsets near `around`: its own subsets down to three fewer, each of its effects (or
        two of them) exchanged for one of the pool's, one of the pool's added, and each of the
        pool's alone."""
        keys = {t.cand.key for t in around}
        out = [list(c) for n in range(len(around), max(len(around) - 3, -1), -1)
               for c in itertools.combinations(around, n)]
        others = [t for t in items if t.cand.key not in keys]
        out += [[*(c for c in around if c is not t), o] for t in around for o in others]
        if len(around) < self.s.crit.max_effects:
            out += [[*around, o] for o in others]
        # two of the answer exchanged for one of the pool, and each of the pool alone: where
        # the forward search's first step was an alias (a constant force taken before a gas
        # area explaining 93 % of the held-out residual against its 71 %, as the simpler, then
        # a viscous term beside it), the one effect that explains both is two steps away and
        # an exchange of one never judged it (outside bench: the gas area written as a
        # constant force and a viscous term, no UNEXPLAINED line)
        out += [[*(c for c in around if c is not t and c is not u), o]
                for t, u in itertools.combinations(around, 2) for o in others]
        out += [[o] for o in others]
        return out

    def run(self, chosen: list[Trial], pool: list[Trial], final: Fit,
            lookalikes: dict[str, tuple[str, float]] | None = None) -> Competition:
        """A stepwise exchange search from the forward answer: its neighbourhood explained and
        scored, the best taken as the new centre, until none is better (or MAX_SUBSETS).
        `lookalikes`: effects the forward search found nearly collinear with the one it took
        (alt -> (taken, R²))."""
        s = self.s
        residual = {b: s.e.y[b] - final.pred[b] for b in s.e.blocks}
        n_eff = effective_samples(residual)
        by_key = {t.cand.key: t for t in chosen}
        for t in sorted(pool, key=lambda t: -t.score):
            if t.cand.key not in by_key and len(by_key) < len(chosen) + MAX_POOL:
                by_key[t.cand.key] = t
        items = list(by_key.values())
        comp = Competition(0, [t.cand.key for t in items if t not in chosen], n_eff,
                           forward=frozenset(t.cand.key for t in chosen))
        seen: dict[frozenset, Explanation] = {}
        centre = list(chosen)
        while True:
            fresh = False
            for combo in self._neighbours(centre, items):
                key = frozenset(t.cand.key for t in combo)
                if key in seen:
                    continue
                if comp.searched >= MAX_SUBSETS:
                    comp.bounded = True
                    break
                seen[key] = ex = Explanation(combo, Fit(np.zeros(0), np.zeros(0), {}, {}, {}),
                                             0, math.inf, "")
                if s._held_together(combo):
                    ex.why_not = "not identifiable together"
                    continue
                seen[key] = self.explain(combo, n_eff)
                comp.searched += 1
                fresh = True
            explained = [e for e in seen.values() if not e.why_not]
            if not explained:
                return comp
            best = min(explained, key=lambda e: e.bic)
            if not fresh or comp.bounded or best.keys == frozenset(
                    t.cand.key for t in centre):
                break
            centre = best.members
        # the criterion's choice; of the same prediction the simpler name
        alike = sorted((e for e in explained if e.bic - best.bic <= DELTA_BIC),
                       key=lambda e: (round(e.bic, 6), e.k, sum(t.cand.rank for t in e.members)))
        comp.best, comp.alike = best, alike
        taken = alike[0]
        rivals = []
        for e in alike[1:]:
            if e.keys <= taken.keys or taken.keys <= e.keys:
                continue       # nested: the criterion has weighed the extra terms
            if self.same_prediction(e, taken):
                for k in e.keys - taken.keys:
                    comp.same.setdefault(k, (
                        f"the same prediction as {taken.label()} in every balance of this record "
                        f"(another name for one explanation): reported as that, the simpler"))
            else:
                rivals.append(e)
        # a rival that explains the record alike but whose effect falls just short of the size
        # an effect must have is still a rival: the size limit says what is worth naming, not
        # which of two alike explanations is true (a larger gas area at 0.49 % of the drive
        # against a seal at 0.51 %, predicting alike to 0.04 %, left the seal written)
        rivals += [e for e in seen.values() if e.small and e.members
                   and e.bic - taken.bic <= DELTA_BIC and not (e.keys <= taken.keys
                                                               or taken.keys <= e.keys)
                   and not self.same_prediction(e, taken)]
        why = f"explain it alike (BIC within {DELTA_BIC:.1f})"
        swapped = self._overturned(taken, seen, comp.forward, lookalikes or {})
        if swapped is not None and swapped[0] not in rivals:
            e, alt, pick, r2 = swapped
            rivals.append(e)
            gain = max(1.0 - taken.fit.sse_cv[b] / max(e.fit.sse_cv[b], 1e-300)
                       for b in self.s.e.blocks)
            why = (f"explain it alike: {alt} and {pick} are nearly collinear on this record "
                   f"(R² = {r2:.4f}); {alt} removes only {100 * gain:.1f} % more of the "
                   f"held-out residual than {pick} (an effect must remove "
                   f"{100 * self.s.crit.min_gain:.0f} %), though BIC puts them "
                   f"{e.bic - taken.bic:.1f} apart: what tells them apart is the small part of "
                   "their columns the record holds apart, which also carries what the model "
                   "misses")
        if rivals:
            shared = set(taken.keys).intersection(*(e.keys for e in rivals))
            for e in (taken, *rivals):
                for t in e.members:
                    if t.cand.key not in shared and t.cand.key not in comp.undecided:
                        others = " or ".join(r.label() for r in (taken, *rivals))
                        comp.undecided[t.cand.key] = (
                            f"not distinguishable by this record: {others} {why}; "
                            + self.tell_apart(taken, rivals[0]))
            taken = self.explain([t for t in taken.members if t.cand.key in shared], n_eff)
        comp.taken = taken
        return comp

    def _overturned(self, taken: Explanation, seen: dict[frozenset, Explanation],
                    forward: frozenset[str], lookalikes: dict[str, tuple[str, float]]
                    ) -> tuple[Explanation, str, str, float] | None:
        """The forward search's own answer where the subsets' criterion overturned its choice
        between two lookalikes (taken holds `alt`, the forward search had its `pick`) by less
        than an effect must remove to be taken at all (`min_gain` of a balance's held-out
        residual): the explanation with the pick in the alt's place, if it is one. Between
        nearly collinear columns the choice rests on the small part of them the record holds
        apart, and BIC weighs it as if the model were right: a pressure-loaded seal and a
        larger gas area (R² 0.997 over an outside bench's record, whose gas and friction
        physics are not the model's) were 18 BIC apart with every held-out segment for the
        seal, the seal removing 1 % more of the held-out residual, and the truth was the gas
        area: the seal was written at 65 times its declared coefficient, with no UNEXPLAINED
        line (issue 19). A mass that the forward search had taken for an encoder scale
        (R² 0.9995, the project's own record) is overturned by much more, and stands."""
        for alt, (pick, r2) in lookalikes.items():
            if alt in taken.keys and pick not in taken.keys and pick in forward:
                e = seen.get((taken.keys - {alt}) | {pick})
                if e is None or (e.why_not and not e.small):
                    continue
                gain = max(1.0 - taken.fit.sse_cv[b] / max(e.fit.sse_cv[b], 1e-300)
                           for b in self.s.e.blocks)
                if gain < self.s.crit.min_gain:
                    return e, alt, pick, r2
        return None

    def same_prediction(self, a: Explanation, b: Explanation) -> bool:
        """Whether two explanations predict every balance alike, to rounding (a structural
        identity, as scales.ABSORBED: the same columns under two names)."""
        s = self.s
        return all(float(np.sqrt(np.mean((a.fit.pred[b_] - b.fit.pred[b_]) ** 2)))
                   <= SAME * max(s.drive[b_], 1e-300) for b_ in s.e.blocks)

    def tell_apart(self, a: Explanation, b: Explanation) -> str:
        """Where the two explanations' predictions differ most: what a record would need."""
        s = self.s
        worst, where = 0.0, ""
        for blk in s.e.blocks:
            d = a.fit.pred[blk] - b.fit.pred[blk]
            rel = float(np.sqrt(np.mean(d**2))) / max(s.drive[blk], 1e-300)
            if rel > worst:
                worst, where = rel, blk
        if worst < 1e-6:
            return ("their predictions are the same in every balance this record has"
                    + ("; a record of the coil voltage would tell them apart (their back-EMF "
                       "or circuit terms differ)" if "voltage" not in s.e.blocks else ""))
        d = np.abs(a.fit.pred[where] - b.fit.pred[where])
        sig = s.ctx.sig
        states = {"position": (sig.par(sig.x), 1e3, "mm"), "velocity": (sig.par(sig.v), 1.0,
                                                                         "m/s"),
                  "current": (sig.par(sig.i), 1.0, "A")}
        name, at, unit, gap = "", 0.0, "", 0.0
        for nm, (w, scale, u) in states.items():
            edges = np.unique(np.quantile(w, np.linspace(0, 1, 9)))
            idx = np.clip(np.searchsorted(edges, w, side="right") - 1, 0, edges.size - 2)
            m = np.bincount(idx, d, edges.size - 1) / np.maximum(
                np.bincount(idx, None, edges.size - 1), 1)
            j = int(np.argmax(m))
            g = float(m[j] / max(d.mean(), 1e-300))
            if g > gap:
                name, at, unit, gap = nm, 0.5 * float(edges[j] + edges[j + 1]) * scale, u, g
        return (f"they differ most in the {where} balance ({100 * worst:.2f} % of its drive), "
                f"where the {name} is near {at:.3g} {unit}: a record with more of that motion "
                "would tell them apart")
