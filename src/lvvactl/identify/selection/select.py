"""Forward selection: add the candidate that best explains the held-out residual, while it pays.

Before any fit, pairs of candidates that are one scale of a balance (scales.py: the mass and
the force constant in a force-only balance) are resolved: one is fitted, the other held at its
declared value and named. Each round, a candidate that would leave a balance with no term the
record holds is not tried at all.

Each round every candidate still open is tried beside the effects already chosen. It is set
aside, not fitted, when its columns lie (nearly) in the span of the chosen ones: the record then
cannot tell it from them, and the report says so. Of the rest, the one removing most of the
held-out residual wins; if another candidate is nearly collinear with the winner (given what is
chosen) and explains about as much, the simpler of the two is taken and the other named as
indistinguishable. A winner is accepted only if it removes at least `min_gain` of the held-out
residual of a balance, its parameter is several standard errors from zero, its force (or
voltage) is not negligible against the drive's, every parameter of the joint fit stays in its
physical range (and off its bounds and its grid's edges), and, with a held-out record, that
record's error does not rise; otherwise the search stops (or sets it aside) and says why.
Errors are taken with any fitted drive gain divided out (checks.py).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from lvvactl.identify.balances.library import Candidate
from lvvactl.identify.selection import scales
from lvvactl.identify.selection.checks import bounds_problem, grid_edge
from lvvactl.identify.selection.fitting import r_squared, residualise
from lvvactl.identify.selection.search import CONFLICT, TrialSearch, blocks_of
from lvvactl.identify.selection.subsets import Subsets
from lvvactl.identify.selection.trials import Criteria, Selection, Step, Trial

__all__ = ["Criteria", "Selection", "Selector", "Step", "Trial"]

WORKERS = 2      # candidates tried at once (the machine's cores)


class Selector(TrialSearch):
    def _collinear(self, cand: Candidate, chosen: list[Trial]) -> str | None:
        if not chosen:
            return None
        X = self._X(cand, cand._probe(self.ctx))
        S = self.e.stacked(self._join(chosen))
        r2 = r_squared(self.e.stacked(X), S)
        if np.max(r2) < self.crit.collinear_r2:
            return None
        single = [(float(np.max(r_squared(self.e.stacked(X), self.e.stacked(t.X)))), t.cand.key)
                  for t in chosen]
        names = [k for r, k in sorted(single, reverse=True) if r > 0.5] or [
            " + ".join(t.cand.key for t in chosen)]
        return f"nearly collinear with {', '.join(names[:2])} (R² = {np.max(r2):.4f})"

    def _one_scale(self, flags: dict[str, str]) -> None:
        """Hold one of each group of candidates that are one scale of a balance, or one
        column under two names (a mass and an encoder scale in a force-only balance). The
        groups are found among every candidate the record allows (`every`), whatever
        --only/--exclude keep, so a scale pair is named as such even when one of it is left
        out; of the members still tried one is fitted, the rest held."""
        if self.terms is None:
            return
        # a scale is a parameter's, not a searched shape's: only candidates without a
        # nonlinear value can rescale a model term (and their columns are built once, here)
        every = [c for c in (self.every or self.cands) if c.nonlinear is None]
        cols = {c.key: self.e.stacked(self._X(c, None)) for c in every}
        by_key = {c.key: c for c in every}
        tried = {c.key for c in self.cands}
        pairs = scales.one_scale_pairs(self.terms, cols, self.crit.pin_min)
        # one column under two names, both rescaling a model term: one scale too
        scaling = set(scales.scalers(self.terms, cols))
        pairs += [(a, b, ["same column"]) for a, b in scales.same_columns(cols)
                  if a in scaling and b in scaling]
        for keys, freed in scales.groups(pairs):
            order = sorted(keys, key=lambda k: (k not in tried, scales.STATUS_ORDER[
                self.status.get(k, "default")], by_key[k].rank))
            fit_key = order[0]
            balances = " and ".join(sorted(b for b in freed if b != "same column")) or \
                " and ".join(self.e.blocks)
            kind = ("the same column under two names" if freed == {"same column"} else
                    "the record determines only their ratio")
            for hold in order[1:]:
                left = "" if hold in tried else " (left out by --only/--exclude)"
                why = (f"held: one scale with {', '.join(k for k in order if k != hold)} in the "
                       f"{balances} balance ({kind}){left}; {hold}'s value is kept as the model "
                       f"file declares it ({self.status.get(hold, 'default')}), {fit_key} "
                       f"({self.status.get(fit_key, 'default')}) is fitted, relative to it")
                self.held[hold] = why
                flags[hold] = why
                self.say(f"{hold} {why}")
            if fit_key in tried:
                self.scale_groups[fit_key] = [k for k in order if k != fit_key]
        self.cands = [c for c in self.cands if c.key not in self.held]

    def _held_together(self, members: list[Trial]) -> list[str]:
        """Why these effects cannot be fitted together: a balance they would leave without a
        scale (or held too weakly), or two of them one scale."""
        if self.terms is None or not members:
            return []
        S = self.e.stacked(self._join(members))
        free = scales.unheld(self.terms, S, self.crit.pin_min)
        return [f"the {b} balance would keep no term the record holds" for b in free]

    def _unidentifiable(self, cand: Candidate, chosen: list[Trial]) -> str | None:
        if self.terms is None:
            return None
        key = (cand.key, tuple(t.cand.key for t in chosen))
        if key not in self._free_cache:
            X = self._X(cand, cand._probe(self.ctx))
            S0 = self.e.stacked(self._join(chosen))
            S = np.column_stack([S0, self.e.stacked(X)])
            if key[1] not in self._free_cache:   # what the chosen set alone leaves free
                self._free_cache[key[1]] = set(scales.unheld(self.terms, S0, self.crit.pin_min))
            freed = set(scales.unheld(self.terms, S, self.crit.pin_min)) - self._free_cache[key[1]]
            beside = f" beside {', '.join(k for k in key[1])}" if chosen else ""
            self._free_cache[key] = (
                f"not identifiable{beside}: the {' and '.join(sorted(freed))} balance would "
                "keep no term the record holds (all its terms could shrink together)"
            ) if freed else None
        return self._free_cache[key]

    def run(self) -> Selection:
        flags: dict[str, str] = {}
        self._one_scale(flags)
        base = self.fit([], self._join([]))
        chosen: list[Trial] = []
        steps: list[Step] = []
        ranking: list[dict] = []
        dropped: set[str] = set()
        pool: dict[str, Trial] = {}
        lookalikes: dict[str, tuple[str, float]] = {}  # alt -> (the pick it looked like, R²)
        stop = "no candidate left"
        held_out = self.judge([], np.zeros(0)) if self.judge else None
        while len(chosen) < self.crit.max_effects:
            ref = self.fit(chosen, self._join(chosen)) if chosen else base
            done = {t.cand.key for t in chosen} | dropped
            todo = []
            for c in (c for c in self.cands if c.key not in done):
                why = self._collinear(c, chosen) or self._unidentifiable(c, chosen)
                if why:
                    flags[c.key] = why
                    continue
                todo.append(c)
            # two at a time: the filters and the balances' kernels release the interpreter
            with ThreadPoolExecutor(max_workers=WORKERS) as workers:
                trials = list(workers.map(self._best_nl, todo, [chosen] * len(todo),
                                          [ref] * len(todo)))
            for t in trials:   # one physics in every balance: helping one, hurting another
                worse = [b for b, g in t.gains.items() if g < CONFLICT and b in blocks_of(t.X)]
                better = [b for b, g in t.gains.items() if g >= self.crit.min_gain]
                if worse and better:
                    flags[t.cand.key] = (
                        "conflict: " + ", ".join(f"{100 * t.gains[b]:.0f} % of the held-out "
                                                 f"{b} residual removed" for b in better)
                        + ", but " + ", ".join(f"the {b} residual {-100 * t.gains[b]:.0f} % "
                                               "worse" for b in worse)
                        + " with the same parameters: not this effect")
            if not chosen:
                ranking = [{"key": t.cand.key, "title": t.cand.title, "explains": t.gain,
                            "gains": t.gains, "z": t.z, "effect": t.effect}
                           for t in sorted(trials, key=lambda t: -t.gain)]
            if not trials:
                break
            pick, verdict = self._pick(trials, chosen)
            for t in trials:      # the effects worth taking at some round: the subsets' pool
                if t is not pick and t.score > 0 and not self._verdict(t, chosen):
                    pool[t.cand.key] = t
            if pick is None:
                stop = verdict
                break
            alike = self._lookalikes(pick, trials, chosen)
            alts = [t.cand.key for t, _ in alike]
            before = list(chosen)
            chosen.append(pick)
            gone = self._prune(chosen)
            for t, _why in gone:
                chosen.remove(t)
            fit = self.fit(chosen, self._join(chosen)) if gone else pick.fit
            rise = self._held_out_rise(held_out, chosen, fit)
            if rise:
                chosen[:] = before
                dropped.add(pick.cand.key)
                flags[pick.cand.key] = f"refused: {rise}"
                self.say(f"refused {pick.cand.key}: {rise}")
                continue
            held_out = self.judge(chosen, fit.theta) if self.judge else None
            self.say(f"chose {pick.cand.key} (removes {100 * pick.gain:.1f} % of the held-out "
                     "residual)")
            for t, r2 in alike:
                flags[t.cand.key] = (f"indistinguishable from {pick.cand.key} on this record "
                                     "(nearly collinear); reported as that")
                lookalikes.setdefault(t.cand.key, (pick.cand.key, r2))
            gone_keys = []
            for t, why in gone:
                dropped.add(t.cand.key)
                gone_keys.append(t.cand.key)
                flags[t.cand.key] = why
                self.say(f"dropped {t.cand.key}: {why}")
            steps.append(Step(pick.cand.key, pick.nl, pick.gains, pick.gain, list(chosen), fit,
                              alts, gone_keys))
        else:
            stop = f"reached the limit of {self.crit.max_effects} effects"
        final = self.fit(chosen, self._join(chosen)) if chosen else base
        refit = self._refine(chosen, final, held_out)
        if refit is not None:
            final = refit
            steps.append(Step("refit", None, {}, 0.0, list(chosen), final))
        lookalike = {k for k, v in flags.items() if v.startswith("indistinguishable from")}
        comp = Subsets(self).run(chosen, [t for k, t in pool.items() if k not in lookalike
                                          and k not in {c.cand.key for c in chosen}
                                          and k not in dropped], final, lookalikes)
        if comp.taken is not None and comp.taken.keys != comp.forward:
            gone = sorted(comp.forward - comp.taken.keys)
            chosen, final = list(comp.taken.members), comp.taken.fit
            steps.append(Step("best subset", None, {}, 0.0, list(chosen), final, [], gone))
            self.say(f"best subset over {comp.searched} explanations: "
                     f"{comp.taken.label()} (the forward search had {sorted(comp.forward)})")
        for k, why in comp.undecided.items():
            flags[k] = why
        for k, why in comp.same.items():
            flags.setdefault(k, why)
        for k, why in self.refused.items():   # the last round's reason
            if k not in flags or flags[k].startswith("refused"):
                flags[k] = why
        for t in chosen:
            flags.pop(t.cand.key, None)
            if t.cand.nonlinear is not None:
                t.nl_sigma = self._nl_sigma(t, chosen)
        sel = Selection(base, chosen, steps, ranking, flags, stop, final, dict(self.held))
        sel.competition = comp.summary()
        sel.scale_groups = dict(self.scale_groups)
        return sel

    def _pick(self, trials: list[Trial], chosen: list[Trial]) -> tuple[Trial | None, str]:
        """Simplest of those explaining nearly as much as the best, that passes the tests."""
        trials = sorted(trials, key=lambda t: -t.score)
        top = trials[0].score
        near = sorted((t for t in trials if t.score >= self.crit.occam * top),
                      key=lambda t: t.cand.rank)
        order = near + [t for t in trials if t not in near]
        first = ""
        for t in order:
            verdict = self._verdict(t, chosen)
            if not verdict:
                return t, ""
            if verdict.startswith("unphysical") or "search grid" in verdict:
                self.refused[t.cand.key] = f"refused: {verdict}"   # flagged, not only passed
            first = first or f"best remaining, {t.cand.key}: {verdict}"
        return None, first

    def _prune(self, chosen: list[Trial]) -> list[tuple[Trial, str]]:
        """Effects a later one has made redundant: removing them costs (almost) nothing."""
        if len(chosen) < 2:
            return []
        full = self.fit(chosen, self._join(chosen))
        new = chosen[-1]
        worst: tuple[float, Trial] | None = None
        for t in chosen[:-1]:
            rest = [c for c in chosen if c is not t]
            if bounds_problem(self.ctx, rest, self.fit(rest, self._join(rest)).theta):
                continue  # not a model to fall back to
            without = self.fit(rest, self._join(rest))
            blocks = blocks_of(t.X)
            keep_gain = max(1.0 - full.sse_cv[b] / max(without.sse_cv[b], 1e-300) for b in blocks)
            if keep_gain < 0.5 * self.crit.min_gain and (worst is None or keep_gain < worst[0]):
                worst = (keep_gain, t)
        if worst is None:
            return []
        return [(worst[1], f"made redundant by {new.cand.key}: keeping it removes only "
                           f"{100 * max(worst[0], 0):.1f} % of the held-out residual")]

    def _lookalikes(self, best: Trial, rest: list[Trial], chosen: list[Trial]
                    ) -> list[tuple[Trial, float]]:
        """The trials nearly collinear with `best` given what is chosen, with their R²."""
        S = self.e.stacked(self._join(chosen))
        B = residualise(self.e.stacked(best.X), S)
        out = []
        for t in rest:
            if t is best:
                continue
            C = residualise(self.e.stacked(t.X), S)
            r2 = float(np.max(r_squared(C, B)))
            if t.score > 0 and r2 > self.crit.collinear_r2:
                out.append((t, r2))
        return out

    def _verdict(self, t: Trial, chosen: list[Trial]) -> str:
        c = self.crit
        if t.gain < c.min_gain:
            return (f"removes only {100 * max(t.gain, 0):.1f} % of the held-out residual "
                    f"(needs {100 * c.min_gain:.0f} %)")
        if t.z < c.min_z:
            return f"its parameter is only {t.z:.1f} standard errors from zero (needs {c.min_z:g})"
        if t.effect < c.min_effect:
            return (f"its size is {100 * t.effect:.2f} % of the drive's (needs "
                    f"{100 * c.min_effect:.1f} %)")
        problem = bounds_problem(self.ctx, [*chosen, t], t.fit.theta)
        if problem:
            return f"unphysical in the joint fit: {problem}"
        return grid_edge(self.ctx, t, c.grid)
