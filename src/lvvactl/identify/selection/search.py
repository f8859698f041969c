"""Trying one candidate beside those chosen: its joint fit (a fitted drive gain divided out),
held-out gains, size and significance; and the search of a nonlinear parameter (a grid on a log
scale, or one of whole samples for a delay) with its jackknife uncertainty."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from lvvactl.identify.balances.library import Candidate, Context
from lvvactl.identify.selection import scales
from lvvactl.identify.selection.checks import bounds_problem, drive_gain
from lvvactl.identify.selection.fitting import Engine, Fit
from lvvactl.identify.selection.trials import Criteria, Member, Trial

Judge = Callable[[list, np.ndarray], dict[str, float]]
COARSE = 8       # points of the first pass over a long grid at one-sample spacing
FULL_GRID = 40   # grids up to this many points are searched whole
CONFLICT = -0.02  # a balance's held-out residual this much worse: the effect is not a candidate
SCREEN_KEEP = 3   # values of a screened grid searched with their exact columns
BLOCK = {"force": 0, "voltage": 1}


def _vertex(g: np.ndarray, y: np.ndarray) -> float:
    """Minimum of y over the grid g, refined by a parabola through its neighbours."""
    j = int(np.argmin(y))
    if 0 < j < g.size - 1:
        den = y[j - 1] - 2 * y[j] + y[j + 1]
        if den > 0:
            step = 0.5 * (y[j - 1] - y[j + 1]) / den
            return float(g[j] + step * (g[j + 1] - g[j]))
    return float(g[j])


def blocks_of(X: dict[str, np.ndarray]) -> list[str]:
    return [b for b, m in X.items() if m.shape[1] and np.any(m != 0.0)]


class TrialSearch:
    """The fits a selection is made of."""

    def __init__(self, engine: Engine, ctx: Context, cands: Sequence[Candidate],
                 drive_rms: dict[str, float], crit: Criteria,
                 progress: Callable[[str], None] | None = None,
                 terms: scales.Terms | None = None, status: dict[str, str] | None = None,
                 judge: Judge | None = None, every: Sequence[Candidate] | None = None) -> None:
        self.e, self.ctx, self.cands, self.crit = engine, ctx, list(cands), crit
        # every candidate the record allows, whatever --only/--exclude keep: for scale groups
        self.every = list(every) if every is not None else None
        self.scale_groups: dict[str, list[str]] = {}   # fitted key -> the keys one scale with it
        self.drive = drive_rms
        self.say = progress or (lambda s: None)
        self.terms, self.status, self.judge = terms, status or {}, judge
        self._gain_cache: dict = {}
        self._free_cache: dict = {}
        self.held: dict[str, str] = {}
        self.refused: dict[str, str] = {}   # candidates refused for their bounds or grid

    def fit(self, members: list, X: dict[str, np.ndarray]) -> Fit:
        """The joint fit of `members` (columns X), its errors with the drive gain divided out."""
        fit = self.e.fit(X)
        if any(m.cand.drive is not None for m in members):
            fit.normalise(self.e.y, drive_gain(self.ctx, members, fit.theta, self.e.blocks,
                                               self._gain_cache))
        return fit

    def _X(self, cand: Candidate, nl: float | None) -> dict[str, np.ndarray]:
        key = (cand.key, None if nl is None else float(nl))
        return self.e.columns(key, lambda: cand.build(self.ctx, nl))

    def _join(self, chosen: list[Trial], extra: dict[str, np.ndarray] | None = None
              ) -> dict[str, np.ndarray]:
        parts = [t.X for t in chosen] + ([extra] if extra is not None else [])
        return {b: np.column_stack([p[b] for p in parts]) if parts else np.zeros((self.e.n, 0))
                for b in self.e.blocks}

    def _trial(self, cand: Candidate, nl: float | None, chosen: list[Trial], ref: Fit) -> Trial:
        X = self._X(cand, nl)
        fit = self.fit([*chosen, Member(cand, nl)], self._join(chosen, X))
        touched = blocks_of(X)
        gains = {b: 1.0 - fit.sse_cv[b] / max(ref.sse_cv[b], 1e-300) for b in self.e.blocks}
        worst = min(gains[b] for b in touched) if touched else -1.0
        # a joint effect that explains both balances outranks one explaining either alone;
        # one that makes a balance worse is not a candidate at all
        ok = bool(touched) and worst > CONFLICT
        score = sum(max(gains[b], 0.0) for b in touched) if ok else -1.0
        gain = max(gains[b] for b in touched) if ok else -1.0
        k = X[self.e.blocks[0]].shape[1]
        th, sd = fit.theta[-k:], fit.sigma[-k:]
        z = float(np.max(np.abs(th) / np.maximum(sd, 1e-300)))
        # its size is what it changes in the model's prediction, not its own column's size: a
        # term that mostly trades off against those already chosen changes little
        sizes = {b: float(np.sqrt(np.mean((fit.pred[b] - ref.pred[b]) ** 2)))
                 / max(self.drive[b], 1e-300) for b in touched}
        effect = max(sizes.values()) if touched else 0.0
        # a nonlinear value is the shape of the effect where it is one: a balance it changes
        # by less than an effect's size (min_effect of the drive) only fits that balance's
        # leftover with it. A shorted turn's force columns (0.08 % of the drive, c·M/R2 at
        # z = 2) took 1 % of the force residual and pulled τ2 from 0.180 to 0.172 ms (truth
        # 0.2) once the acceleration's differences no longer hid that leftover
        big = [b for b in touched if sizes[b] >= self.crit.min_effect]
        nl_score = sum(max(gains[b], 0.0) for b in big) if ok and big else score
        return Trial(cand, nl, X, fit, gains, score, effect, z, gain, nl_score=nl_score)

    def _best_nl(self, cand: Candidate, chosen: list[Trial], ref: Fit) -> Trial:
        if cand.nonlinear is None:
            return self._trial(cand, None, chosen, ref)
        nl = cand.nonlinear
        grid = nl.grid(self.ctx, self.crit.grid)
        if cand.approx is not None and grid.size > SCREEN_KEEP:
            grid = self._screen(cand, grid, ref)
        if nl.step is not None and grid.size > FULL_GRID:
            return self._coarse_fine(cand, grid, chosen, ref)
        trials = [self._trial(cand, float(g), chosen, ref) for g in grid]
        if nl.discrete or cand.approx is not None:   # codes, or a screened few: the best
            ok = [not self._own_bounds(t) for t in trials]
            return max(zip(ok, trials, strict=True), key=lambda p: (p[0], p[1].score))[1]
        # the best value whose fit is physical, if any is
        ok = [not self._own_bounds(t) for t in trials]
        k = int(np.argmax([t.nl_score if ok[j] or not any(ok) else -np.inf
                           for j, t in enumerate(trials)]))
        if nl.points is not None and 0 < k < len(grid) - 1:
            # a grid made coarse for its columns' cost: its half-steps about the best point
            # too, so the parabola below runs over spacings it can follow
            grid, trials, ok, k = self._halve(cand, grid, trials, ok, k, chosen, ref)
        if 0 < k < len(grid) - 1:  # parabola through the three best points (log grid: in log)
            s = [trials[j].nl_score for j in (k - 1, k, k + 1)]
            den = s[0] - 2 * s[1] + s[2]
            if den < 0:
                step = 0.5 * (s[0] - s[2]) / den
                if nl.log:
                    best = float(np.exp(np.log(grid[k]) + step * np.log(grid[1] / grid[0])))
                else:
                    best = float(grid[k] + step * (grid[1] - grid[0]))
                t = self._trial(cand, best, chosen, ref)
                if t.nl_score >= trials[k].nl_score and (not self._own_bounds(t) or not ok[k]):
                    return t
        return trials[k]

    def _halve(self, cand: Candidate, grid: np.ndarray, trials: list[Trial], ok: list[bool],
               k: int, chosen: list[Trial], ref: Fit
               ) -> tuple[np.ndarray, list[Trial], list[bool], int]:
        """The best grid point's neighbours and the points half-way to them (in log on a log
        grid): five evenly spaced points about it, the best of them at the middle if it can be."""
        log = cand.nonlinear.log
        mid = [float(np.sqrt(grid[j] * grid[j + 1]) if log else 0.5 * (grid[j] + grid[j + 1]))
               for j in (k - 1, k)]
        g = np.array([grid[k - 1], mid[0], grid[k], mid[1], grid[k + 1]])
        tr = [trials[k - 1], self._trial(cand, mid[0], chosen, ref), trials[k],
              self._trial(cand, mid[1], chosen, ref), trials[k + 1]]
        good = [not self._own_bounds(t) for t in tr]
        j = int(np.argmax([t.nl_score if good[m] or not any(good) else -np.inf
                           for m, t in enumerate(tr)]))
        return g, tr, good, j

    def _screen(self, cand: Candidate, grid: np.ndarray, ref: Fit) -> np.ndarray:
        """The SCREEN_KEEP values of a long grid whose cheap columns (on the kept samples)
        explain most of what the model so far leaves; the rest are not built."""
        left = {b: self.e.y[b] - ref.pred[b] for b in self.e.blocks}
        z = np.concatenate([self.e.w[b] * left[b] for b in self.e.blocks])
        zz = max(float(z @ z), 1e-300)

        def score(g: float) -> float:
            cols = cand.approx(self.ctx, g)
            A = np.column_stack([np.concatenate([
                self.e.w[b] * (col[BLOCK[b]] if col[BLOCK[b]] is not None else
                               np.zeros(self.e.n)) for b in self.e.blocks]) for col in cols])
            # the share explained, by the normal equations (a few columns, many rows)
            G, c = A.T @ A, A.T @ z
            coef = np.linalg.lstsq(G, c, rcond=None)[0]
            return float(c @ coef) / zz

        scores = {float(g): score(float(g)) for g in grid}
        nl = cand.nonlinear
        if nl.refine is not None:     # the finer codes about the best
            top = max(scores, key=scores.get)
            scores |= {float(g): score(float(g)) for g in nl.refine(self.ctx, top)}
        elif not nl.discrete:     # refined between the best point's neighbours
            j = int(np.argmax([scores[float(g)] for g in grid]))
            lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
            fine = np.geomspace(lo, hi, 15) if nl.log else np.linspace(lo, hi, 15)
            scores |= {float(g): score(float(g)) for g in fine}
        best = sorted(scores, key=scores.get, reverse=True)[:SCREEN_KEEP]
        return np.array(sorted(best))

    def _coarse_fine(self, cand: Candidate, grid: np.ndarray, chosen: list[Trial],
                     ref: Fit) -> Trial:
        """A grid at one-sample spacing searched coarse, then fine about the best coarse
        point: the score of a shift is smooth at the scale of several samples."""
        coarse = grid[np.unique(np.linspace(0, grid.size - 1, COARSE).round().astype(int))]
        tried = {float(g): self._trial(cand, float(g), chosen, ref) for g in coarse}
        rank = lambda t: (not self._own_bounds(t), t.score)  # noqa: E731
        best = max(tried.values(), key=rank)
        span = float(np.max(np.diff(coarse)))
        for g in grid[np.abs(grid - best.nl) <= span]:
            if float(g) not in tried:
                tried[float(g)] = self._trial(cand, float(g), chosen, ref)
        best = max(tried.values(), key=rank)
        h = float(np.min(np.diff(grid)))
        side = [tried.get(float(g)) for g in (best.nl - h, best.nl + h)]
        if all(side):  # a parabola through the best sample and its two neighbours
            s = [side[0].score, best.score, side[1].score]
            den = s[0] - 2 * s[1] + s[2]
            if den < 0:
                t = self._trial(cand, best.nl + 0.5 * (s[0] - s[2]) / den * h, chosen, ref)
                if rank(t) >= rank(best):
                    return t
        return best

    def _nl_sigma(self, t: Trial, chosen: list[Trial]) -> float:
        """Jackknife of the nonlinear value: its best grid value with each segment left out."""
        if t.cand.nonlinear.discrete or t.cand.approx is not None:
            return 0.0   # a code, or a screened grid: below what the search resolves
        grid = t.cand.nonlinear.grid(self.ctx, self.crit.grid)
        if t.cand.nonlinear.step is not None and grid.size > FULL_GRID:  # about the value
            grid = grid[np.argsort(np.abs(grid - t.nl))[:9]]
            grid.sort()
        others = [c for c in chosen if c is not t]
        train = np.array([self.e.fit(self._join(others, self._X(t.cand, float(g)))).sse_train
                          for g in grid])                      # grid × folds (weighted)
        g = np.log(grid) if t.cand.nonlinear.log else grid
        best = np.array([_vertex(g, train[:, k]) for k in range(train.shape[1])])
        sd = float(np.sqrt((self.e.K - 1) / self.e.K * np.sum((best - best.mean()) ** 2)))
        if sd < 0.1 * float(np.min(np.abs(np.diff(g)))):
            return 0.0  # every segment picks one grid point: below what the grid resolves
        return float(t.nl * sd) if t.cand.nonlinear.log else sd  # log-scale σ to absolute

    def _own_bounds(self, t: Trial) -> str:
        """Its own parameters outside their range (the rest of the joint fit aside)."""
        k = len(t.cand.params)
        return bounds_problem(self.ctx, [t], t.fit.theta[-k:])

    def _refine(self, chosen: list[Trial], fit: Fit, held_out: dict | None) -> Fit | None:
        """Each nonlinear value searched again with every other chosen effect in (an early
        delay was found before the effects beside it were): kept if the joint fit is better,
        physical, and the held-out record no worse. Returns the new fit, or None."""
        changed = False
        for k, t in enumerate(chosen):
            if t.cand.nonlinear is None:
                continue
            others = chosen[:k] + chosen[k + 1:]
            ref = self.fit(others, self._join(others))
            new = self._best_nl(t.cand, others, ref)
            trial = [*others[:k], new, *others[k:]]
            new_fit = self.fit(trial, self._join(trial))
            cost = lambda f: sum(self.e.w[b] ** 2 * f.sse_cv[b] for b in self.e.blocks)  # noqa: E731
            better = cost(new_fit) < cost(fit)
            if new.nl == t.nl or not better or bounds_problem(self.ctx, trial, new_fit.theta) \
                    or self._held_out_rise(held_out, trial, new_fit):
                continue
            chosen[k], fit, changed = new, new_fit, True
            self.say(f"re-searched {t.cand.key}'s {t.cand.nonlinear.name} with the others in: "
                     f"{t.nl:.4g} -> {new.nl:.4g} {t.cand.nonlinear.unit}")
        return fit if changed else None

    def _held_out_rise(self, before: dict[str, float] | None, chosen: list[Trial],
                       fit: Fit) -> str:
        """An effect that makes the held-out record's error worse is refused."""
        if before is None:
            return ""
        after = self.judge(chosen, fit.theta)
        for b, e0 in before.items():
            if after[b] > e0 * (1.0 + self.crit.holdout_tol):
                return (f"the held-out record's {b} error rises {100 * e0:.2f} -> "
                        f"{100 * after[b]:.2f} %")
        return ""
