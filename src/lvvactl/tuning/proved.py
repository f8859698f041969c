"""`sweep spread --gains DIR`: the spread check a tune report proved, run again from its bundle.

The report's spread figures are the search's draw judged as `proof.prove` judges it: the
draws of `SpreadCheck` (the tuned plant's declared spread with tune's options laid over it,
tune's seed and sample count, or every corner), each run with the tuned gains and trigger as
the case `gains_case` makes of them, every loop break's margins on each draw, every limit
less `limit_margin`, and the 5/50/95 % points over the draws whose margins held (the others
are not run). `ProvedCheck` builds exactly those cases, so that the sweep's rows are the
report's runs, and reads the sweep's figures the way the report did.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lvvactl.hil.bundle import PERCENTILES, QUANTILE_FIGURES, Limits, SpreadOptions, ValveBundle
from lvvactl.hil.cycles import as_figures, label
from lvvactl.tuning.batch import Base, Case
from lvvactl.tuning.constraints import Constraints, violations
from lvvactl.tuning.report_text import quantile_cell
from lvvactl.tuning.robust import Robustness, SpreadCheck, quantiles
from lvvactl.tuning.search import gains_case
from lvvactl.tuning.spread import Spread

FIGURES = tuple(f"{stem}_{unit}" for stem, unit in QUANTILE_FIGURES)


def constraints_of(limits: Limits) -> Constraints:
    """The bundle's limits as the tuner's Constraints (a cap absent: none)."""
    return Constraints(**{k: v for k, v in asdict(limits).items() if v is not None})


def spread_of(o: SpreadOptions) -> Spread:
    return Spread(o.mass_sd, tuple(o.temp_C) if o.temp_C else None, o.kf_sd, o.gas_spread,
                  o.supply_spread, tuple(o.delay_ticks) if o.delay_ticks else None)


@dataclass
class Outcome:
    """The sweep's figures read as the report read its own."""

    draws: int
    passed: int
    margins_met: int
    limits_met: int
    quantiles: dict[str, dict[str, float] | None]
    differs: list[str]  # what printed differently from the report (empty: the same)

    def as_dict(self) -> dict:
        return {"draws": self.draws, "passed": self.passed, "margins_met": self.margins_met,
                "limits_met": self.limits_met, "quantiles": self.quantiles,
                "same_as_report": not self.differs, "differs": self.differs}


class ProvedCheck:
    """The cases of the check a bundle's valve was proved by, and their reading."""

    def __init__(self, vb: ValveBundle, base: Base, report: Path) -> None:
        sp = vb.entry.spread
        self.vb, self.base, self.report = vb, base, report
        self.limits = constraints_of(vb.entry.limits)
        self.spread = spread_of(sp.options)
        rob = Robustness(mode=sp.mode, samples=sp.samples, pass_rate=sp.pass_rate,
                         limit_margin=sp.limit_margin, spread=self.spread, seed=sp.seed)
        # the draws only: the second and the fresh draw are not what the figures came from
        self.check = SpreadCheck(base, rob, self.limits, validate=False)
        self.tuned: Case = gains_case(base.gains, base.rise_time_s, base.hold_s)
        # each draw with the tuned gains and trigger laid over it, as `SpreadCheck.judge` runs
        self.cases: list[Case] = [{**c, **self.tuned} for c in self.check.cases]
        self.columns: list[dict] = self.check.drawn

    def read(self, figures: np.ndarray) -> Outcome:
        """Margins on every draw, limits (less the margin) on the runs, as the report."""
        n = len(self.cases)
        _, _, margins_ok = self.check.margins_of(self.tuned, np.arange(n))
        limits_ok = np.array([not violations(as_figures(row), self.check.tight)
                              for row in figures], bool)
        # the report runs only the draws whose margins held: the others have no figures
        run = np.where(margins_ok[:, None], figures, np.nan)
        q = quantiles(run)
        ok = margins_ok & limits_ok
        theirs = self._cells(None)
        differs = [f"{label(fig)} {cell} (report {theirs[fig]})"
                   for fig, cell in self._cells(q).items() if cell != theirs[fig]]
        sp = self.vb.entry.spread
        for name, mine, theirs in (("draws", n, sp.draws), ("passed", int(ok.sum()), sp.passed),
                                   ("margins met", int(margins_ok.sum()), sp.margins_met)):
            if mine != theirs:
                differs.append(f"{name} {mine} (report {theirs})")
        return Outcome(n, int(ok.sum()), int(margins_ok.sum()), int(ok.sum()), q, differs)

    def _cells(self, q: dict | None) -> dict[str, str]:
        """Each figure's p5/p50/p95 as the report prints it (q None: the report's own)."""
        sp = self.vb.entry.spread
        out = {}
        for fig in FIGURES:
            mine = q.get(fig) if q is not None else {
                f"p{p}": sp.quantile(fig, p) for p in PERCENTILES}
            if mine is not None and any(v is None for v in mine.values()):
                mine = None
            out[fig] = quantile_cell(mine, fig)
        return out

    def heading(self) -> str:
        sp, t = self.vb.entry.spread, self.vb.trigger
        drawn = (f"{sp.samples} samples (seed {sp.seed})" if sp.mode == "sample"
                 else "every corner")
        given = {k: v for k, v in asdict(sp.options).items() if v is not None}
        opts = ", ".join(f"{k} {':'.join(map(str, v)) if isinstance(v, list) else v}"
                         for k, v in given.items()) or "none"
        c = self.limits
        return (f"checking what {self.report} proved: {self.vb.name}'s tuned gains, drive "
                f"Cp/Ci and trigger (rise {t.rise_time_s * 1e3:.2f} ms, hold "
                f"{t.hold_s * 1e3:.2f} ms) over the search's draw, {drawn}, the plant file's "
                f"spread with tune's options ({opts}); every loop break's margins (PM >= "
                f"{c.pm_deg:g} deg, GM >= {c.gm_db:g} dB) and every limit less "
                f"{sp.limit_margin:.0%}")

    def text(self, o: Outcome) -> str:
        sp = self.vb.entry.spread
        rows = [("pass (margins and limits)", f"{o.passed}/{o.draws}",
                 f"{sp.passed}/{sp.draws}"),
                ("margins met / limits met", f"{o.margins_met}/{o.limits_met}",
                 f"{sp.margins_met}/{sp.limits_met}")]
        mine, theirs = self._cells(o.quantiles), self._cells(None)
        rows += [(f"{label(f)} p5/p50/p95", mine[f], theirs[f]) for f in FIGURES]
        lines = [self.heading(), f"  {'':34s}{'this sweep':>26s}{'report':>26s}"]
        lines += [f"  {a:34s}{b:>26s}{c:>26s}" for a, b, c in rows]
        lines.append("  the same figures as the report" if not o.differs else
                     "  DIFFERS from the report: " + "; ".join(o.differs))
        return "\n".join(lines)


def not_proved(vb: ValveBundle, report: Path, samples: int | None, seed: int | None,
               spread: Spread, scenario: tuple[str, str]) -> str | None:
    """Why a spread sweep with these settings (`samples`, `seed`: None unless given;
    `scenario`: the sweep's scenario file and the one tune ran, resolved) is not the check the
    report proved (None: it is), each setting named against the report's."""
    sp = vb.entry.spread
    why = []
    if scenario[0] != scenario[1]:  # another lift, gas load or trigger time than tune's
        why.append(f"--scenario {scenario[0]} (tune ran {scenario[1]})")
    if sp.mode == "corners" and samples is not None:
        why.append(f"the report judged every corner, --samples {samples} draws samples")
    if sp.mode == "sample" and samples is not None and samples != sp.samples:
        why.append(f"--samples {samples} (the report's {sp.samples})")
    if sp.mode == "sample" and seed is not None and seed != sp.seed:
        why.append(f"--seed {seed} (the report's {sp.seed})")
    if spread != spread_of(sp.options):
        why.append("spread options other than tune's")
    if not why:
        return None
    return (f"not what {report} proved ({'; '.join(why)}): the tuned gains, drive and trigger "
            "over this sweep's own draw")
