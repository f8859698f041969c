"""The records of a selection: its criteria, each candidate tried, each step taken."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lvvactl.identify.balances.library import Candidate
from lvvactl.identify.selection.fitting import Fit


@dataclass(frozen=True)
class Criteria:
    min_gain: float = 0.05       # share of a balance's held-out residual an effect must remove
    min_z: float = 4.0           # |θ|/σ of its strongest parameter
    min_effect: float = 0.005    # its RMS against the drive's (F_mag or u) RMS
    collinear_r2: float = 0.98   # a column this well explained by others adds nothing new
    max_effects: int = 8
    occam: float = 0.75          # a simpler effect explaining this share of the best's goes first
    grid: int = 13               # points of a nonlinear parameter's log-spaced search
    pin_min: float = 0.1         # a balance held only by terms below this share of its drive
    holdout_tol: float = 1e-3    # a held-out record's error may not rise by more (relative)


@dataclass(frozen=True)
class Member:
    """A candidate at a nonlinear value: what a fit's drive gain and bounds need."""

    cand: Candidate
    nl: float | None


@dataclass
class Trial:
    cand: Candidate
    nl: float | None
    X: dict[str, np.ndarray]     # this candidate's columns per block
    fit: Fit                     # chosen + this candidate
    gains: dict[str, float]
    score: float                 # Σ of its blocks' held-out gains: what ranks it
    effect: float = 0.0          # RMS of its contribution / drive RMS (largest block)
    z: float = 0.0
    gain: float = 0.0            # its largest block gain: what must pass min_gain
    nl_sigma: float | None = None  # jackknife standard error of the nonlinear value
    nl_score: float = 0.0        # the score over the blocks it is an effect in: what a
    #                              nonlinear value is searched on (search._best_nl)


@dataclass
class Step:
    """One accepted effect, and the model as it stands after it (pruning included)."""

    key: str
    nl: float | None
    gains: dict[str, float]
    score: float
    members: list[Trial]         # the chosen effects after this step, in order
    fit: Fit                     # their joint fit
    alternatives: list[str] = field(default_factory=list)
    dropped: list[str] = field(default_factory=list)


@dataclass
class Selection:
    base: Fit
    chosen: list[Trial]
    steps: list[Step]
    ranking: list[dict]
    flags: dict[str, str]
    stop_reason: str
    final: Fit
    held: dict[str, str] = field(default_factory=dict)   # candidates held at declared values
    competition: dict = field(default_factory=dict)      # the best-subset search (subsets.py)
    scale_groups: dict[str, list[str]] = field(default_factory=dict)   # fitted -> one scale


def split_theta(members: list, theta: np.ndarray) -> dict[str, np.ndarray]:
    """θ of a joint fit, cut per effect in the order the columns were stacked."""
    out, k = {}, 0
    for t in members:
        n = len(t.cand.params)
        out[t.cand.key] = theta[k:k + n]
        k += n
    return out
