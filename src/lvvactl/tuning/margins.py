"""Gain and phase margins that can be trusted, cross-checked by closed-loop poles.

`control.margin`/`stability_margins` on a discretised loop whose plant is a free mass have
returned nonsense here: the drive's PI pole at z = 1 meets the zero the back-EMF puts at z = 1
(a free mass takes no DC current), and the polynomial or fallback method then reports a gain
margin at ω = 0 that does not exist (0.56 for the exhaust current loop, whose loop gain at DC
is +12.9: phase 0°). So:

1. the frequency response is evaluated from the state-space form (no polynomial
   cancellation) on a dense log grid up to the Nyquist frequency;
2. gain crossovers |L| = 1 give the phase margins, phase crossovers ∠L = −180° (mod 360°) the
   candidate critical gains k = 1/|L|;
3. each critical gain is confirmed by the closed loop's poles (Nyquist's count, done by
   eigenvalues): stable just inside it, unstable just beyond; the nominal loop must be
   stable for any margin to mean anything.
python-control's own answer is kept beside ours in the record, for the report and the tests.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import control
import numpy as np

GRID_POINTS = 3000
LOW_HZ = 0.2  # below any loop's crossover here; above the z = 1 pole-zero pair
EPS = 0.01  # the pole check probes critical gains at 1 ± 1 %


@dataclass(frozen=True)
class Margins:
    loop: str
    stable: bool  # closed loop at the nominal gain
    phase_margin_deg: float  # smallest over the gain crossovers (inf: none)
    crossover_hz: float  # where that margin is taken
    gain_margin_db: float  # gain increase to instability (inf: none)
    gain_reduction_db: float  # gain decrease to instability (inf: none; conditionally stable)
    phase_crossover_hz: float
    bandwidth_hz: float  # closed loop L/(1+L), −3 dB below its low-frequency level
    verified: bool  # the pole check confirmed every critical gain
    control_gm_db: float  # python-control's stability_margins, for comparison
    control_pm_deg: float

    def meets(self, pm_deg: float, gm_db: float) -> bool:
        return (self.stable and self.phase_margin_deg >= pm_deg and self.gain_margin_db >= gm_db
                and self.gain_reduction_db >= gm_db)

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


def frequency_grid(dt: float, n: int = GRID_POINTS) -> np.ndarray:
    """rad/s from LOW_HZ to just below the Nyquist frequency of a loop sampled every dt."""
    return 2 * math.pi * np.geomspace(LOW_HZ, 0.4999 / dt, n)


def response(sys: control.LTI, omega: np.ndarray) -> np.ndarray:
    """Complex SISO response from the state-space form (solves, never polynomials)."""
    ss = control.ss(sys)
    A, B, C, D = (np.asarray(m) for m in (ss.A, ss.B, ss.C, ss.D))
    s = np.exp(1j * omega * ss.dt) if ss.isdtime() else 1j * omega
    if not A.size:
        return np.full(omega.size, D[0, 0], complex)
    M = s[:, None, None] * np.eye(A.shape[0]) - A  # one (zI − A) a frequency, solved at once
    X = np.linalg.solve(M, np.broadcast_to(B[:, :1], (s.size, A.shape[0], 1)))
    return (C[:1] @ X)[:, 0, 0] + D[0, 0]


def _hidden(A: np.ndarray, B: np.ndarray, C: np.ndarray, lam: complex) -> bool:
    """PBH test: the mode λ cannot be reached from the loop's input or seen at its output."""
    eye = np.eye(A.shape[0])
    scale = max(1.0, float(np.abs(A).max()))
    obs = np.linalg.svd(np.vstack([lam * eye - A, C]), compute_uv=False)[-1]
    ctrl = np.linalg.svd(np.hstack([lam * eye - A, B]), compute_uv=False)[-1]
    return min(obs, ctrl) < 1e-7 * scale


def closed_loop_stable(sys: control.LTI, k: float = 1.0) -> bool:
    """Poles of u = r − k·y around the loop sys (discrete or continuous).

    A mode on the stability boundary that the loop can neither drive nor see (the free mass's
    position inside the current and velocity loops) is left out: feedback cannot move it and
    it is not what a margin of this loop is about. A hidden mode beyond the boundary is an
    instability like any other.
    """
    ss = control.ss(sys)
    A, B, C, D = (np.asarray(m) for m in (ss.A, ss.B, ss.C, ss.D))
    den = 1.0 + k * D[0, 0]
    if abs(den) < 1e-12:
        return False
    if not A.size:
        return True
    Acl = A - k * (B @ C) / den
    for lam in np.linalg.eigvals(Acl):
        size = abs(lam) if ss.isdtime() else lam.real + 1.0
        if size < 1.0 - 1e-9:
            continue
        if size <= 1.0 + 1e-6 and _hidden(Acl, B[:, :1], C[:1], lam):
            continue
        return False
    return True


def _crossings(y: np.ndarray) -> np.ndarray:
    """Indices k where y changes sign between k and k+1."""
    return np.flatnonzero(np.signbit(y[:-1]) != np.signbit(y[1:]))


def _interp(x: np.ndarray, y: np.ndarray, k: int) -> float:
    """Where the line through (x[k], y[k]), (x[k+1], y[k+1]) meets zero."""
    return float(x[k] - y[k] * (x[k + 1] - x[k]) / (y[k + 1] - y[k]))


def margins(sys: control.LTI, loop: str) -> Margins:
    dt = sys.dt if sys.isdtime() else 1e-5
    w = frequency_grid(dt)
    L = response(sys, w)
    lw = np.log(w)
    mag_db = 20 * np.log10(np.abs(L))
    phase = np.unwrap(np.angle(L))
    stable = closed_loop_stable(sys)
    pm, wc = math.inf, math.nan
    for k in _crossings(mag_db):
        wk = math.exp(_interp(lw, mag_db, k))
        ph = float(np.interp(math.log(wk), lw[k:k + 2], phase[k:k + 2]))
        m = (math.degrees(ph) + 180.0) % 360.0
        m = m - 360.0 if m > 180.0 else m
        if m < pm:
            pm, wc = m, wk
    up, down, w180, verified = math.inf, 0.0, math.nan, True
    shifted = (phase + math.pi) / (2 * math.pi)  # integer at every −180° crossing
    wave = np.sin(math.pi * shifted)  # changes sign exactly where `shifted` passes an integer
    for k in _crossings(wave):
        wk = math.exp(_interp(lw, wave, k))
        gain = 10 ** (float(np.interp(math.log(wk), lw[k:k + 2], mag_db[k:k + 2])) / 20)
        crit = 1.0 / gain
        if stable:
            verified &= (closed_loop_stable(sys, crit * (1 - EPS if crit > 1 else 1 + EPS))
                         and not closed_loop_stable(sys, crit * (1 + EPS if crit > 1 else
                                                                 1 - EPS)))
        if crit > 1 and crit < up:
            up, w180 = crit, wk
        elif crit < 1 and crit > down:
            down = crit
    T = L / (1 + L)
    lvl = abs(T[0]) / math.sqrt(2)
    below = np.flatnonzero(np.abs(T) < lvl)
    bw = float(w[below[0]]) / (2 * math.pi) if below.size else math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            gm_c, pm_c, *_ = control.stability_margins(sys)
        except Exception:  # noqa: BLE001 - only a comparison figure
            gm_c, pm_c = math.nan, math.nan
    nan = math.nan
    return Margins(
        loop=loop, stable=stable, phase_margin_deg=pm if stable else nan,
        crossover_hz=wc / (2 * math.pi), gain_margin_db=20 * math.log10(up) if stable else nan,
        gain_reduction_db=(-20 * math.log10(down) if down > 0 else math.inf) if stable else nan,
        phase_crossover_hz=w180 / (2 * math.pi), bandwidth_hz=bw, verified=verified,
        control_gm_db=20 * math.log10(gm_c) if gm_c and gm_c > 0 else math.inf,
        control_pm_deg=float(pm_c))
