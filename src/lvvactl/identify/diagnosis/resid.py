"""Residual analysis of the final model, as MATLAB's `resid` does, and what structure is left.

For each balance's residual e (kept, decimated samples; a fitted drive gain divided out):
- the noise floor: the noise the record's own channels carry through the same processing (the
  encoder's quantisation, current, voltage and pressure noise, each as white noise through the
  position filter, the derivatives, the balance, the masks and the decimator: Monte Carlo
  realisations of the exact chain), at the levels known before any residual is formed (declared,
  the encoder's step, or estimated from the raw channels where the valve is still:
  balances/noise.py), never fitted to the residual it judges;
- whiteness: the residual's excess power in 16 bands of the decimator's passband over that
  floor (a one-sided portmanteau, false-alarm rate 1 % per balance); "white" only when the
  statistic is below its limit; its autocorrelation at lags 1..25 is reported beside the
  floor's, as `resid` plots it;
- independence: its cross-correlation with the current, the voltage, the position and the
  velocity at lags −25..25, with 99 % bounds from both autocorrelations (Bartlett-windowed),
  judged family-wise over every lag and signal;
- structure: the share of the residual's energy that a function of the position, velocity or
  current (16 bins), or a sinusoid at its strongest frequency, explains in segments held out
  (10 contiguous folds): noise fitted elsewhere explains nothing held out.
A finding counts when it is significant and at least `size_min` (the size an effect must have to
be named: 0.5 % of the balance's drive); the verdict names it: the share of the residual
energy, the signal, where (a frequency, or the position, velocity or current at which the
residual is largest). A balance is "white and uncorrelated" only if nothing counts; one that is
not white by an excess below that size is said so, and nothing is named for it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from lvvactl.identify.balances.balance import kf_scale_of
from lvvactl.identify.balances.filters import chibar2_quantile, normal_quantile, sosfiltfilt
from lvvactl.identify.balances.signals import derivative, derivative_e
from lvvactl.identify.diagnosis.structure import PASSBAND, structure

if TYPE_CHECKING:
    from lvvactl.identify.balances.blocks import Analysis
    from lvvactl.identify.balances.signals import Signals

LAGS = 25
BANDS = 16
REALISATIONS = 6
ALPHA = 0.01
# a residual with less than this share of its floor's power says the channels' levels are too
# high (the floor is not the record's: a declared noise too large); it is not judged white
FLOOR_ABOVE = 0.5


def analyse_residuals(a: Analysis, final: dict[str, np.ndarray], size_min: float = 0.005,
                      seed: int = 0) -> dict:
    """Per balance: noise floor, whiteness, independence, structure; and `unexplained`."""
    sig = a.sig
    out: dict = {"balances": {}, "unexplained": [], "regions": []}
    pos = np.flatnonzero(sig.keep)
    states = {k: _kept(sig, getattr(sig, k)) for k in ("x", "v", "i")}
    inputs = dict(states)
    shapes = {**states, "a": _kept(sig, sig.a)}
    if sig.u is not None:
        inputs["u"] = _kept(sig, sig.u)
    noise = _noise(a, list(final), np.random.default_rng(seed))
    for b, e in final.items():
        size = size_min * float(np.sqrt(np.mean(a.drive[b] ** 2)))
        white = _whiteness(e, pos, noise[b], a.noise, sig.keep.size, size, sig.fs / sig.q)
        indep = _independence(e, pos, inputs, sig.keep.size, white.pop("rho_e"), size)
        struct = structure(e, shapes, sig.t_kept, sig.fs / sig.q, size, b)
        masks = [d.pop("region") for d in struct]
        # an excess above the floor too small to be an effect is said, not named unexplained
        # (an excess measured against a floor above the residual is no measure: not small)
        ok = ((white["white"] or (white["excess_small"] and not white["floor_above_residual"]))
              and indep["uncorrelated"] and not struct)
        out["balances"][b] = {"white": white["white"], "uncorrelated": indep["uncorrelated"],
                              "size_min": size, "whiteness": white, "independence": indep,
                              "structure": struct, "clean": ok}
        if not ok:
            out["unexplained"].append(_verdict(b, white, indep, struct,
                                               float(np.sqrt(np.mean(a.drive[b] ** 2)))))
            # where it lies, for the vetoes' stability test (not part of the report's data),
            # and the signal the balance's largest structure lies along, for their form test
            # (every form's signal refused the published friction of the real EMPS rig, whose
            # residual left lies along the velocity too, but less than along the position)
            t = sig.t_kept
            along = (struct[0]["state"],) if struct else ()
            out["regions"].append((struct[0]["state"], masks[0], b, along) if struct else
                                  ("t", t >= np.median(t), b, along))
    out["clean"] = not out["unexplained"]
    return out


def _kept(sig: Signals, y: np.ndarray) -> np.ndarray:
    return y[:: sig.q][: sig.keep.size][sig.keep]


def _full(e: np.ndarray, pos: np.ndarray, n: int) -> np.ndarray:
    """A kept-sample series on the decimated time axis, zero where samples were masked."""
    z = np.zeros(n)
    z[pos] = e
    return z


def _acov(z: np.ndarray, lags: int) -> np.ndarray:
    """Autocovariance over lags 0..lags of a gapped series (zeros: not counted)."""
    on = (z != 0.0).astype(float)
    out = np.empty(lags + 1)
    for k in range(lags + 1):
        pairs = max(float(on[: z.size - k] @ on[k:]), 1.0)
        out[k] = float(z[: z.size - k] @ z[k:]) / pairs
    return out


def _bands(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Power in BANDS equal bands up to 0.4 of the (decimated) rate: the decimator's passband."""
    P = np.abs(np.fft.rfft(z)) ** 2
    f = np.arange(P.size) / max(2 * (P.size - 1), 1)
    idx = np.minimum((f / PASSBAND * BANDS).astype(int), BANDS)
    ok = idx < BANDS
    return np.bincount(idx[ok], P[ok], BANDS), np.bincount(idx[ok], None, BANDS)


def _noise(a: Analysis, blocks: list[str], rng: np.random.Generator) -> dict[str, dict]:
    """Per balance and channel, the band powers and autocovariance of its unit noise after
    the whole chain (mean of REALISATIONS draws)."""
    sig, m = a.sig, a.ctx.model
    h = 1.0 / sig.fs
    n = sig.x.size
    pos = np.flatnonzero(sig.keep)
    s = kf_scale_of(m, sig.x)
    acc: dict = {b: {} for b in blocks}
    for _ in range(REALISATIONS):
        nx = rng.uniform(-0.5, 0.5, n) * math.sqrt(12.0)   # unit variance, as quantisation
        ni, nu, npr = (rng.normal(0.0, 1.0, n) for _ in range(3))
        gx = sosfiltfilt(sig._sos, nx)
        vx = derivative(gx, h)  # the recipe's own differences (balances/signals.py)
        chains = {"force": {"position": m.mass * derivative(vx, h), "current": -m.kf * s * ni}}
        if sig.p is not None:
            chains["force"]["pressure"] = m.area * npr
        if "voltage" in blocks:
            # the voltage balance's own stencil (signals.derivative_e) for ẋ and di/dt
            chains["voltage"] = {"position": -(m.kb or 0.0) * s * derivative_e(gx, h),
                                 "voltage": nu, "current": -(m.r_eq or 0.0) * ni
                                 - (m.l_eq or 0.0) * derivative_e(ni, h)}
        todo = [(b, k, col) for b in blocks for k, col in chains[b].items()]
        # every chain's column through the filter in one call (the same numbers as one by one)
        for (b, k, _col), kept in zip(todo, sig.par_many([c for *_, c in todo]), strict=True):
            z = _full(kept, pos, sig.keep.size)
            band, _ = _bands(z)
            d = acc[b].setdefault(k, {"bands": 0.0, "acov": 0.0})
            d["bands"] = d["bands"] + band / REALISATIONS
            d["acov"] = d["acov"] + _acov(z, LAGS) / REALISATIONS
    return acc


def _whiteness(e: np.ndarray, pos: np.ndarray, noise: dict, levels: dict, n: int, size: float,
               fs: float) -> dict:
    """The residual's power per band against the floor its channels' noise makes (levels known
    before the residual: balances/noise.py). One-sided: model error only adds power, so a band
    counts by its excess z⁺ = max(z, 0), and Σ z⁺² is judged against its own distribution under
    noise alone (a binomial mixture of χ², filters.chibar2_quantile) at ALPHA: the false-alarm
    rate of a balance. z's spread holds the floor's own errors: the Monte Carlo of the chain
    (REALISATIONS draws) and the levels' estimates (their relative standard errors)."""
    z0 = _full(e - e.mean(), pos, n)
    P, nb = _bands(z0)
    names = [c for c in noise if c in levels]
    A = np.column_stack([noise[c]["bands"] for c in names])
    var = np.array([levels[c].rms ** 2 for c in names])
    rel = np.array([levels[c].rel_sd for c in names])
    neff = np.maximum(nb * pos.size / n, 1.0)      # masked samples widen the spectral window
    limit = chibar2_quantile(1 - ALPHA, BANDS)
    rms = float(np.sqrt(np.mean(e**2)))

    def against(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The band floor, z per band, the statistic and the excess [unit RMS] of the
        residual against channel levels `v` (variances)."""
        F = np.maximum(A @ v, 1e-300)
        level_err = np.sqrt((A * v * rel) ** 2 @ np.ones(len(names))) / F
        sd = F * np.sqrt(1.0 / neff + 1.0 / (REALISATIONS * neff) + level_err**2)
        zk = (P - F) / sd
        over = np.maximum(P - F, 0.0)
        return (F, zk, float(np.sum(np.maximum(zk, 0.0) ** 2)),
                rms * math.sqrt(float(over[zk > 3.0].sum() / P.sum())))   # significant bands

    F, zk, stat, excess = against(var)
    # a level estimated over a record whose valve never rests is only an upper bound
    # (balances/noise.py): the floor lies between the one without those channels (their
    # quantisation step at most) and this one. "white" only if the residual is white against
    # the lowest floor; "not white" when it is not against the highest; between, the test
    # cannot tell model error from noise (helper-34: 0.07 A taken for a current whose
    # logger had 0.0104 A, 1.95 V for 0.02 V, and an undeclared effect passed as "white")
    bounded = [c for c in names if "upper bound" in levels[c].source]
    lowest = np.array([levels[c].resolution ** 2 / 12.0 if c in bounded else var[k]
                       for k, c in enumerate(names)])
    stat_lo, excess_lo = stat, excess
    if bounded:
        _, _, stat_lo, excess_lo = against(lowest)
    judged = not bounded or stat >= limit or stat_lo < limit
    # a floor far above the residual: levels too high (a declared noise 3x the logger's hid
    # a current ADC's nonlinearity: "white", statistic 0, a wrong gain written: outside
    # attack); the residual cannot then be judged white, only said below its floor
    # (against the lowest floor the levels allow: an upper-bound level is no reason)
    F_lo = np.maximum(A @ lowest, 1e-300)
    F_sum = float(F_lo.sum())
    sd_sum = float(np.sqrt(np.sum((F_lo * np.sqrt(1.0 / neff)) ** 2)))
    above = (float(P.sum()) < FLOOR_ABOVE * F_sum
             and float(P.sum()) < F_sum - float(normal_quantile(1 - ALPHA)) * sd_sum)
    if above:
        judged = False
    white = judged and stat_lo < limit
    floor = rms * math.sqrt(float(F.sum() / P.sum()))
    k = int(np.argmax(zk))
    g = _acov(z0, LAGS)
    gn = np.column_stack([noise[c]["acov"] for c in names]) @ var
    return {"white": bool(white), "judged": bool(judged), "statistic": stat, "limit": limit,
            "relation": "<" if stat < limit else ">=",
            "statistic_lowest_floor": stat_lo, "upper_bound_channels": bounded,
            "floor_above_residual": bool(above),
            "excess_rms_lowest_floor": excess_lo,
            # small only if small against the lowest floor the levels allow
            "excess_small": bool(excess_lo < size), "band_excess": zk.tolist(),
            "worst_band_hz": [fs * PASSBAND * k / BANDS, fs * PASSBAND * (k + 1) / BANDS],
            "excess_rms": excess, "noise_floor_rms": floor, "residual_rms": rms,
            "channel_noise_rms": {c: float(levels[c].rms) for c in names},
            "channel_noise_source": {c: levels[c].source for c in names},
            "acf": (g[1:] / g[0]).tolist(), "acf_noise_floor": (gn[1:] / max(gn[0], 1e-300)
                                                                ).tolist(),
            "acf_bound": float(normal_quantile(1 - ALPHA / 2) / math.sqrt(pos.size)),
            "rho_e": g / g[0]}


def _independence(e: np.ndarray, pos: np.ndarray, inputs: dict[str, np.ndarray], n: int,
                  rho_e: np.ndarray, size: float) -> dict:
    """Cross-correlation with each input or state over lags −25..25, Bartlett bounds; a peak
    counts if beyond the family-wise bound and its part of the residual is at least `size`."""
    z = _full(e - e.mean(), pos, n)
    z_norm = math.sqrt(float(z @ z))
    rms = float(np.sqrt(np.mean(e**2)))
    out: dict = {"signals": {}}
    z_fw = float(normal_quantile(1 - ALPHA / (2 * len(inputs) * (2 * LAGS + 1))))
    taper = 1.0 - np.arange(LAGS + 1) / (LAGS + 1)
    worst = {"signal": "", "lag": 0, "over_bound": 0.0, "rms": 0.0}
    for k, w in inputs.items():
        wz = _full(w - w.mean(), pos, n)
        rho_w = _acov(wz, LAGS)
        rho_w = rho_w / max(rho_w[0], 1e-300)
        P = max(1.0 + 2.0 * float(np.sum(taper[1:] * rho_e[1:] * rho_w[1:])), 1.0 / LAGS)
        sd = math.sqrt(P / e.size)
        denom = max(z_norm * math.sqrt(float(wz @ wz)), 1e-300)
        r = np.array([float(z[max(t, 0): n + min(t, 0)] @ wz[max(-t, 0): n - max(t, 0)])
                      for t in range(-LAGS, LAGS + 1)]) / denom
        j = int(np.argmax(np.abs(r)))
        over = float(abs(r[j]) / (z_fw * sd))
        out["signals"][k] = {"xcorr": r.tolist(), "max_over_bound": over, "worst_lag": j - LAGS,
                             "bound": float(normal_quantile(1 - ALPHA / 2) * sd)}
        part = abs(r[j]) * rms                # the residual's part along that signal
        if over > 1.0 and part >= size and over > worst["over_bound"]:
            worst = {"signal": k, "lag": j - LAGS, "over_bound": over, "rms": part}
    out["uncorrelated"] = not worst["signal"]
    out["worst"] = worst
    return out


UNIT = {"force": "N", "voltage": "V"}


def _verdict(b: str, white: dict, indep: dict, struct: list[dict], drive: float) -> dict:
    """One line: what is left in balance b, how much of the residual, where."""
    u = UNIT.get(b, "")
    if struct:
        s = struct[0]
        how = (f"{100 * s['share']:.0f} % of the {b} residual energy ({s['rms']:.3g} {u} RMS, "
               f"{100 * s['rms'] / max(drive, 1e-300):.2g} % of the drive)")
        text = f"unexplained: {how}, correlated with {s['signal']}, {s['where']}"
        also = next((o for o in struct[1:] if o["state"] != s["state"]
                     and o["form"] not in (s["form"], "position and direction")), None)
        if also is not None:     # a second form of another kind: what else it looks like
            text += f"; also {100 * also['share']:.0f} % {also['form']}, {also['where']}"
        return {"balance": b, "share": s["share"], "signal": s["signal"], "form": s["form"],
                "at": s["at"], "unit": s["unit"], "rms": s["rms"], "where": s["where"],
                **({"band": s["band"]} if "band" in s else {}),
                **({"direction": s["direction"]} if "direction" in s else {}),
                "text": text}
    rms = white["residual_rms"]
    if not white["judged"] and white.get("floor_above_residual"):
        levels = ", ".join(f"{k} {v:.3g}" for k, v in white["channel_noise_rms"].items())
        text = (f"unexplained: whether the {b} residual ({rms:.3g} {u} RMS) is noise cannot be "
                f"judged: it lies below the noise floor its channels' levels make "
                f"({white['noise_floor_rms']:.3g} {u}; {levels}), which are then too high to "
                "judge by; check the noise the column map declares (`noise:`)")
        return {"balance": b, "share": 0.0, "signal": "time", "form": "not judged", "at": 0.0,
                "unit": "", "rms": 0.0, "where": "over the record", "text": text}
    if not white["judged"]:
        # what is certainly left: the excess over the highest floor the levels allow (often 0)
        chans = ", ".join(white["upper_bound_channels"])
        text = (f"unexplained: whether the {b} residual ({rms:.3g} {u} RMS) is noise cannot be "
                f"judged: its noise floor is only an upper bound ({chans} noise estimated over "
                "the whole record, the valve being still too little; white against that floor "
                f"({white['statistic']:.1f} < {white['limit']:.1f}), not against the floor "
                f"without it ({white['statistic_lowest_floor']:.1f} >= {white['limit']:.1f})); "
                "declare the channels' noise in the column map (`noise:`)")
        return {"balance": b, "share": (white["excess_rms"] / rms) ** 2, "signal": "time",
                "form": "not judged", "at": 0.0, "unit": "", "rms": white["excess_rms"],
                "where": "over the record", "text": text}
    if not white["white"]:
        share = (white["excess_rms"] / rms) ** 2
        lo, hi = white["worst_band_hz"]
        where = f"at {lo:.4g}-{hi:.4g} Hz"
        how = (f"{100 * share:.0f} % of the {b} residual energy above the noise floor "
               f"({white['excess_rms']:.3g} {u} RMS, "
               f"{100 * white['excess_rms'] / max(drive, 1e-300):.2g} % of the drive)")
        if white["upper_bound_channels"]:  # the floor lies between two: so does the excess
            top = white["excess_rms_lowest_floor"]
            how = (f"{100 * share:.0f}-{100 * (top / rms) ** 2:.0f} % of the {b} residual "
                   f"energy above the noise floor ({white['excess_rms']:.3g}-{top:.3g} {u} "
                   f"RMS; the floor's {', '.join(white['upper_bound_channels'])} noise only an "
                   "upper bound)")
        text = f"unexplained: {how}, correlated with time, {where}"
        return {"balance": b, "share": share, "signal": "time", "form": "above the floor",
                "at": 0.5 * (lo + hi), "unit": "Hz", "rms": white["excess_rms"],
                "where": where, "text": text}
    w = indep["worst"]
    share = (w["rms"] / rms) ** 2
    where = f"at a lag of {w['lag']} samples"
    text = (f"unexplained: {100 * share:.0f} % of the {b} residual energy ({w['rms']:.3g} {u} "
            f"RMS), correlated with {w['signal']} {where}")
    return {"balance": b, "share": share, "signal": w["signal"], "form": "cross-correlation",
            "at": w["lag"], "unit": "lag", "rms": w["rms"], "where": where, "text": text}
