"""Uncertainty that covers a residual that is not white (selection/uncertainty.py), and the
parameter disagreement between two records of one rig, in σ."""

from __future__ import annotations

import numpy as np
import pytest

from lvvactl.hil import synth
from lvvactl.identify.balances.filters import normal_quantile
from lvvactl.identify.pipeline import Options, validate
from lvvactl.identify.selection.fitting import hac_fit


def _ar1(rng: np.random.Generator, n: int, rho: float) -> np.ndarray:
    w = rng.normal(size=n)
    e = np.empty(n)
    e[0] = w[0] / np.sqrt(1 - rho**2)
    for k in range(1, n):
        e[k] = rho * e[k - 1] + w[k]
    return e


def test_newey_west_intervals_cover_under_correlated_errors() -> None:
    """A slow regressor and AR(1) errors (ρ = 0.9, as a residual with an effect left in it):
    the white-noise least-squares σ is several times too small (its 95 % interval covers the
    truth far less often); Newey-West's covers it near 95 % (at least 88 % over 300 draws, the
    binomial spread and the estimator's small-sample bias allowed for)."""
    rng = np.random.default_rng(12)
    n = 3000
    slow = np.convolve(rng.normal(size=n + 49), np.ones(50) / 50, "valid")
    A = np.column_stack([np.ones(n), slow / slow.std()])
    cover_hac = cover_ols = 0
    for _ in range(300):
        y = A @ [0.5, 2.0] + _ar1(rng, n, 0.9)
        th, sd, _ = hac_fit([A], [y])
        r = y - A @ th
        ols = np.sqrt(np.diag(np.linalg.inv(A.T @ A)) * (r @ r) / (n - 2))
        cover_hac += abs(th[1] - 2.0) < 1.96 * sd[1]
        cover_ols += abs(th[1] - 2.0) < 1.96 * ols[1]
    assert cover_hac / 300 >= 0.88
    assert cover_ols / 300 < 0.6


def _record(tmp_path, name: str, viscous: float, seed: int):
    synth.EFFECTS[name] = synth.Effect({"extra_forces": {"viscous_N_s_per_m": viscous}})
    try:
        return synth.write_csv(tmp_path / f"{name}_{seed}.csv",
                               synth.make_record(name, 2.0, seed))
    finally:
        del synth.EFFECTS[name]


@pytest.mark.parametrize("other, agree", [(3.0, True), (4.5, False)])
def test_two_records_of_one_rig_are_held_against_each_other(tmp_path, other, agree) -> None:
    """The same damper on another record (another noise seed) agrees within the family-wise
    limit; a damper half as large again on the held-out record disagrees by many σ, and the
    report says so."""
    from lvvactl.identify.diagnosis.report import summary, to_text

    res = validate(_record(tmp_path, "_a", 3.0, 4), "exhaust",
                   opts=Options(out_dir=None, simulate=False),
                   holdout=_record(tmp_path, "_b", other, 5))
    c = res.holdout["consistency"]
    (row,) = [r for r in c["parameters"] if r["effect"] == "viscous"]
    assert row["here"] == pytest.approx(3.0, rel=0.05)
    assert row["there"] == pytest.approx(other, rel=0.05)
    z = abs(row["here"] - row["there"]) / np.hypot(row["sigma_here"], row["sigma_there"])
    assert row["disagreement_sigma"] == pytest.approx(z)
    assert c["limit_sigma"] == pytest.approx(normal_quantile(1 - 0.01 / (2 * len(
        c["parameters"]))))
    assert c["agree"] is agree
    assert ("THE RECORDS DISAGREE" in to_text(summary(res))) is not agree


def test_the_reported_sigma_is_the_larger_of_both(validated) -> None:
    res = validated("viscous")
    u = res.uncertainty
    assert np.allclose(res.selection.final.sigma, np.maximum(u["jackknife"], u["hac"]))
    assert u["hac_lags"] >= 1


SEEDS = 20
EFFECT, KEY, TRUTH = "constant", "constant", -3.0     # a constant force of -3 N


def _disturbed(tmp_path, kind: str, seed: int):
    """The emulator's record of a constant force (−3 N) with, on the current channel, either AR(1)
    noise (ρ = 0.995 at 15 kHz: a 13 ms correlation, 10 mA) or an effect the library does not
    have: a slow wander the wiring picks up, 8 mA at a frequency (0.5-2 Hz) and phase drawn per
    seed, so that what it does to the estimate differs from record to record as noise does."""
    from scipy.signal import lfilter

    d = synth.make_record(EFFECT, 2.0, 300 + seed)
    rng = np.random.default_rng(700 + seed)
    n = d["t"].size
    if kind == "ar1":
        rho, sd = 0.995, 0.01
        e = lfilter([sd * np.sqrt(1 - rho**2)], [1.0, -rho], rng.normal(size=n + 3000))[3000:]
        d["i"] = d["i"] + e
    else:
        f, ph = rng.uniform(0.5, 2.0), rng.uniform(0.0, 2 * np.pi)
        d["i"] = d["i"] + 0.008 * np.sin(2 * np.pi * f * d["t"] + ph)
    return synth.write_csv(tmp_path / f"{kind}_{seed}.csv", d)


@pytest.mark.parametrize("kind", ["ar1", "unmodelled"])
def test_printed_sigma_covers_the_truth_under_coloured_noise_and_a_missing_effect(
        tmp_path, kind) -> None:
    """Over 20 records (noise seeds) the truth (−3 N) lies within 2σ of the estimate in at
    least 80 % of them with the ± the report prints (for a right σ 95 %; 80 % allows the
    binomial spread of 20 draws, P(≤ 15 of 20 | 0.95) = 0.3 %, and the emulator's own small
    bias); with the figure that takes the samples as independent (White's, what a
    least-squares σ from the residual gives) the same bar fails (45 % and 60 % of the 20 when
    written): the samples a correlated residual leaves are worth far fewer."""
    z_printed, z_independent = [], []
    for seed in range(SEEDS):
        res = validate(_disturbed(tmp_path, kind, seed), "exhaust",
                       opts=Options(out_dir=None, simulate=False))
        keys = [t.cand.key for t in res.selection.chosen]
        assert KEY in keys, keys
        k = sum(len(t.cand.params) for t in res.selection.chosen[: keys.index(KEY)])
        err = res.selection.final.theta[k] - TRUTH
        z_printed.append(abs(err) / res.selection.final.sigma[k])
        z_independent.append(abs(err) / res.uncertainty["independent"][k])
    covered = np.mean(np.array(z_printed) <= 2.0)
    naive = np.mean(np.array(z_independent) <= 2.0)
    print(f"{kind}: printed ± covers {covered:.0%}, independent-sample σ {naive:.0%}")
    assert covered >= 0.8, z_printed
    assert naive < 0.8, z_independent     # the same bar fails with the white-noise figure


def test_sigma_holds_for_columns_of_any_unit() -> None:
    """A column a million times smaller in its units than the other (an eddy current's M²/R²
    beside a viscous term): the figure the report prints is fitted on scaled columns and covers
    the truth as for any column; Newey-West on the raw columns (fitting.hac_fit, what the ±
    were before) has its whisper of ridge erase the small one, estimate and σ with it (the
    outside bench's viscous + Coulomb record had a σ of 4e-7 for a viscous 4.17 ± 0.76)."""
    from lvvactl.identify.selection.uncertainty import robust

    rng = np.random.default_rng(3)
    n = 2000
    slow = np.convolve(rng.normal(size=n + 49), np.ones(50) / 50, "valid")
    A = np.column_stack([1e-6 * slow / slow.std(), rng.normal(size=n)])
    truth = np.array([2e6, 0.5])
    cover_new = cover_old = 0
    for _ in range(200):
        y = A @ truth + _ar1(rng, n, 0.9)
        r = robust([A], [y])
        th_old, sd_old, _ = hac_fit([A], [y])
        cover_new += abs(r["theta"][0] - truth[0]) < 2.0 * r["sigma"][0]
        cover_old += abs(th_old[0] - truth[0]) < 2.0 * sd_old[0]
    assert cover_new / 200 >= 0.9
    assert cover_old / 200 < 0.1


def test_lag_sums_through_the_fft_are_the_direct_ones() -> None:
    """The Bartlett sums over every lag at once (FFT) equal the lag-by-lag products."""
    from lvvactl.identify.selection.uncertainty import _lagged

    rng = np.random.default_rng(5)
    u, v, w = rng.normal(size=(400, 3)), rng.normal(size=(400, 3)), rng.uniform(size=30)
    S = w[0] * (u.T @ v)
    for k in range(1, 30):
        G = u[k:].T @ v[:-k]
        S += w[k] * (G + G.T)
    assert np.allclose(_lagged(u, v, w), S, rtol=1e-10, atol=1e-10)
