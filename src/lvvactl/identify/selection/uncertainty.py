"""Standard errors that hold when the residual is not white, and whether two records of one rig
say the same.

Every ± the report prints or writes is `robust`'s: the largest of three estimates of the fitted
parameters' covariance, each computed from the residual the final fit actually leaves:

- the jackknife over the K contiguous held-out segments (fitting.py): correlation inside a
  segment and a record whose behaviour drifts are allowed for, but with ten segments it is
  itself uncertain (a χ² of nine degrees of freedom);
- Newey-West on the parameters' influence series ψ_t = H⁻¹·Σ_b a_b,t·e_b,t (the sample's
  share of the estimate), Bartlett weights to L lags, L chosen from the data: the longer of
  Andrews' (1991) AR(1) plug-in bandwidth on ψ itself and twice the reach of the residual's own
  correlation (hac_bandwidth), at most n/4. Negative autocorrelations (the derivative filters
  leave some) never bring it below the independent-sample figure (L = 0);
- the stationary form H⁻¹·Σ_b Σ_k w_k γ_b(k)·A_bᵀ(k)A_b·H⁻¹: each balance's residual taken as
  one process, its autocovariance γ_b (same lags, same weights) over the columns' own lagged
  products. The two sandwich estimates judge a sample's error by the residual at that very
  sample, and an effect the model lacks leaves the residual smallest where the fitted term is
  largest (the fit has taken that part); this one spreads the residual's energy evenly.

Each is fitted with its columns scaled to unit RMS (a whisper of ridge on unscaled columns
erases one that is small in its units). The effective number of independent samples of a
parameter is n·(σ₀/σ)², σ₀ its figure were the samples independent (L = 0). What none of the
three can see: a misfit the same in every segment, in every band and at every sample (a
bench's physics that differs from the model's in a way the fit absorbs whole), which leaves no
trace in the residual; only another record (below) or the simulation error can show it.

With a held-out record of the same rig (`--holdout`), the same effects (at the same nonlinear
values) are fitted on it too: each parameter's disagreement between the records is
|θ₁ − θ₂| / √(σ₁² + σ₂²), judged family-wise at 1 % over the parameters. Records that disagree
say the model is not the whole story (or the rig changed between them), whatever each fit's
error alone.
"""

from __future__ import annotations

import numpy as np

from lvvactl.identify.balances.filters import normal_quantile
from lvvactl.identify.selection.fitting import Engine, Fit, hac_bandwidth
from lvvactl.identify.selection.trials import Trial

ALPHA = 0.01
METHOD = ("the largest of the jackknife over held-out segments, Newey-West on the parameters' "
          "influence series (Bartlett, lags from the data) and the residual's stationary "
          "autocovariance over the columns")


def andrews_lags(psi: np.ndarray) -> int:
    """Andrews' (1991) AR(1) plug-in bandwidth for Bartlett weights over the columns of psi
    (each standardised): 1.1447·(α̂·n)^(1/3), α̂ = Σ 4ρ²s⁴/((1−ρ)⁶(1+ρ)²) / Σ s⁴/(1−ρ)⁴."""
    n = psi.shape[0]
    x = psi - psi.mean(0)
    x = x / np.maximum(x.std(0), 1e-300)
    d = np.einsum("ij,ij->j", x[:-1], x[:-1])
    rho = np.clip(np.einsum("ij,ij->j", x[1:], x[:-1]) / np.maximum(d, 1e-300), -0.97, 0.97)
    s2 = np.mean((x[1:] - rho * x[:-1]) ** 2, axis=0)
    num = float(np.sum(4 * rho**2 * s2**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)))
    den = float(np.sum(s2**2 / (1 - rho) ** 4))
    alpha = num / den if den > 0 else 0.0
    return int(min(max(np.ceil(1.1447 * (alpha * n) ** (1.0 / 3.0)), 1), max(n // 4, 1)))


def _lagged(u: np.ndarray, v: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Σ_k weights[k]·(u[k:]ᵀv[:n−k] + its transpose for k ≥ 1), k = 0..len(weights)−1: every
    lag's cross-products at once through the FFT (p² transforms of 2n points, whatever the
    number of lags: a long record with a long correlation reach stays in milliseconds)."""
    n = u.shape[0]
    m = 1 << int(np.ceil(np.log2(max(2 * n, 2))))
    U, V = np.fft.rfft(u, m, axis=0), np.fft.rfft(v, m, axis=0)
    C = np.fft.irfft(U[:, :, None] * np.conj(V[:, None, :]), m, axis=0)[: weights.size]
    S = np.tensordot(weights, C, axes=1)
    return S + (S - weights[0] * C[0]).T


def _bartlett(lags: int) -> np.ndarray:
    return 1.0 - np.arange(lags + 1) / (lags + 1.0)


def robust(A: list[np.ndarray], z: list[np.ndarray], jackknife: np.ndarray | None = None
           ) -> dict:
    """θ and its σ for blocks sharing one time axis (rows A[b], targets z[b]): the largest of
    the jackknife's (if given), Newey-West's on the influence series and the stationary form
    (module docstring); with each one, the lags and the effective independent samples."""
    n, p = A[0].shape
    scale = np.sqrt(sum(np.sum(a**2, axis=0) for a in A) / (n * len(A)))
    scale[scale == 0.0] = 1.0
    As = [a / scale for a in A]
    H = sum(a.T @ a for a in As)
    ridge = 1e-9 * max(float(np.trace(H)) / max(p, 1), 1e-300) * np.eye(p)
    Hi = np.linalg.inv(H + ridge)
    theta = Hi @ sum(a.T @ y for a, y in zip(As, z, strict=True))
    res = [y - a @ theta for a, y in zip(As, z, strict=True)]
    g = sum(a * r[:, None] for a, r in zip(As, res, strict=True))
    lags = int(min(max(andrews_lags(g @ Hi), hac_bandwidth(sum(res))), max(n // 4, 1)))
    dof = n / max(n - p, 1)

    def var(S: np.ndarray) -> np.ndarray:
        return np.maximum(np.diag(Hi @ S @ Hi), 0.0) * dof

    w = _bartlett(min(lags, n - 1))
    white = var(g.T @ g)
    nw = np.maximum(var(_lagged(g, g, w)), white)
    M = np.zeros((p, p))
    for a, r in zip(As, res, strict=True):
        spec = np.abs(np.fft.rfft(r, 1 << int(np.ceil(np.log2(2 * n))))) ** 2
        gam = np.fft.irfft(spec)[: w.size] / n           # the residual's autocovariance
        M += _lagged(a, a, w * gam)
    stationary = var(M)
    parts = {"newey_west": np.sqrt(nw) / scale, "stationary": np.sqrt(stationary) / scale,
             "independent": np.sqrt(white) / scale}
    sigma = np.maximum(parts["newey_west"], parts["stationary"])
    if jackknife is not None:
        sigma = np.maximum(sigma, jackknife)
    n_eff = n * (parts["independent"] / np.maximum(sigma, 1e-300)) ** 2
    return {"theta": theta / scale, "sigma": sigma, "lags": lags, "n": n,
            "n_eff": np.minimum(n_eff, n), **parts}


def honest(engine: Engine, X: dict[str, np.ndarray], fit: Fit) -> dict:
    """A fit's σ over the engine's balances (robust), the jackknife's and the others kept."""
    if fit.theta.size == 0:
        z = np.zeros(0)
        return {"sigma": fit.sigma, "jackknife": fit.sigma, "hac": z, "newey_west": z,
                "stationary": z, "independent": z, "lags": 0, "n": engine.n, "n_eff": z}
    blocks = engine.blocks
    r = robust([engine.w[b] * X[b] for b in blocks], [engine.w[b] * engine.y[b] for b in blocks],
               fit.sigma)
    return {**r, "jackknife": fit.sigma.copy(),
            "hac": np.maximum(r["newey_west"], r["stationary"])}


def between_records(members: list[Trial], theta: np.ndarray, sigma: np.ndarray,
                    other, folds: int) -> dict:  # noqa: ANN001  (an Analysis)
    """The same effects fitted on another record of the rig: per parameter its value there,
    its σ (the larger of jackknife and Newey-West) and the disagreement in σ."""
    if not members:
        return {"parameters": [], "agree": True, "limit_sigma": None}
    eng = Engine(other.sig, other.y, folds)
    X = {b: np.column_stack([eng.columns((t.cand.key, t.nl), t.cand.build(other.ctx, t.nl))[b]
                             for t in members]) for b in eng.blocks}
    fit2 = eng.fit(X)
    sd2 = honest(eng, X, fit2)["sigma"]
    rows, k = [], 0
    for t in members:
        for name, unit in t.cand.params:
            z = abs(theta[k] - fit2.theta[k]) / max(float(np.hypot(sigma[k], sd2[k])), 1e-300)
            rows.append({"effect": t.cand.key, "name": name, "unit": unit,
                         "here": float(theta[k]), "sigma_here": float(sigma[k]),
                         "there": float(fit2.theta[k]), "sigma_there": float(sd2[k]),
                         "disagreement_sigma": float(z)})
            k += 1
    limit = float(normal_quantile(1.0 - ALPHA / (2.0 * max(len(rows), 1))))
    return {"parameters": rows, "limit_sigma": limit,
            "agree": all(r["disagreement_sigma"] <= limit for r in rows)}
