"""One PNG: per balance, the residual before and after against time, velocity, position and
current, and
the residual analysis of the final model (resid.py): its autocorrelation beside the noise
floor's with the 99 % bounds, its cross-correlation with the inputs and states with theirs, its
power per frequency band against the floor, and the share of it held-out structure along
position, velocity, current and time explains."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from lvvactl.identify.diagnosis.resid import BANDS, LAGS
from lvvactl.identify.diagnosis.result import Result
from lvvactl.identify.diagnosis.structure import FORMS, PASSBAND, SHARE_MIN
from lvvactl.identify.selection.normalised import final_residual

LABEL = {"force": "force residual [N]", "voltage": "voltage residual [V]"}
MAX_POINTS = 3000


def _gaps(t: np.ndarray, *ys: np.ndarray) -> tuple[np.ndarray, ...]:
    """Break the lines where masked samples were left out (rest, contact)."""
    if t.size < 3:
        return (t, *ys)
    cut = np.flatnonzero(np.diff(t) > 1.5 * np.median(np.diff(t))) + 1
    return (np.insert(t, cut, np.nan), *(np.insert(y, cut, np.nan) for y in ys))


def residual_figure(res: Result, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, sel = res.analysis, res.selection
    sig = a.sig
    t, v, x, i = sig.t_kept, sig.par(sig.v), sig.par(sig.x), sig.par(sig.i)
    # every sample on the time axis; at most MAX_POINTS in the scatter plots (what they show
    # is a dependence, which that many already resolve)
    pick = np.unique(np.linspace(0, t.size - 1, min(t.size, MAX_POINTS)).astype(int))
    blocks = list(a.y)
    final = final_residual(a, sel.chosen, sel.final.theta)
    fig, axes = plt.subplots(2 * len(blocks), 4, figsize=(16, 7.0 * len(blocks)),
                             squeeze=False)
    for ax in axes.flat:   # few ticks: each is several artists, and they cost the most time
        ax.locator_params(nbins=4)
    found = ", ".join(tr.cand.key for tr in sel.chosen) or "nothing added"
    left = "; ".join(u["text"] for u in res.resid.get("unexplained", [])) or "nothing unexplained"
    left = "\n".join(textwrap.wrap(left, 190))
    fig.suptitle(f"{Path(res.rec.path).name} against {res.model_path.name}: {found}\n{left}",
                 fontsize=9)
    for k, b in enumerate(blocks):
        before, after = a.y[b], final[b]
        row = axes[2 * k]
        for ax, (abscissa, xlabel, scale) in zip(
                row, ((t, "time [s]", 1.0), (v, "velocity [m/s]", 1.0),
                      (x, "position [mm]", 1e3), (i, "current [A]", 1.0)), strict=True):
            if ax is row[0]:
                tg, bg, ag = _gaps(abscissa, before, after)
                ax.plot(tg, bg, color="0.6", lw=0.6, label="before")
                ax.plot(tg, ag, color="C3", lw=0.6, label="after")
                ax.legend(loc="upper right", fontsize=8)
            else:
                style = {"s": 2, "alpha": 0.4, "linewidths": 0, "rasterized": True}
                ax.scatter(abscissa[pick] * scale, before[pick], color="0.6", **style)
                ax.scatter(abscissa[pick] * scale, after[pick], color="C3", **style)
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(LABEL[b])
            ax.grid(alpha=0.3)
        row[0].set_title(f"{b}: RMS {np.sqrt(np.mean(before**2)):.4g} -> "
                         f"{np.sqrt(np.mean(after**2)):.4g}", fontsize=10)
        for u in res.resid.get("unexplained", []):
            if u["balance"] == b and "band" in u:
                col = {"position": 2, "velocity": 1, "current": 3}.get(u["signal"])
                if col is not None:
                    scale = 1e3 if u["signal"] == "position" else 1.0
                    lo, hi = u["band"]
                    row[col].axvspan(lo * scale, hi * scale, color="C1", alpha=0.2)
                    row[col].set_title(f"unexplained: {u['where']}", fontsize=8)
        r = res.resid.get("balances", {}).get(b)
        if r:
            _resid_row(axes[2 * k + 1], b, r, sig.fs / sig.q)
    # fixed margins: tight_layout draws the whole figure once more to measure it
    fig.subplots_adjust(left=0.06, right=0.98, top=1 - 0.85 / (7.0 * len(blocks)), bottom=0.04,
                        hspace=0.45, wspace=0.28)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _resid_row(row, b: str, r: dict, fs: float) -> None:  # noqa: ANN001
    w, ind = r["whiteness"], r["independence"]
    lags = np.arange(1, LAGS + 1)
    ax = row[0]
    ax.vlines(lags, 0.0, w["acf"], color="C0", lw=3, label="residual")
    ax.plot(lags, w["acf_noise_floor"], "k.-", lw=0.8, label="noise floor")
    ax.fill_between(lags, np.array(w["acf_noise_floor"]) - w["acf_bound"],
                    np.array(w["acf_noise_floor"]) + w["acf_bound"], color="0.85")
    verdict = ("white" if r["white"] else "NOT white" if r["whiteness"].get("judged", True)
               else "NOT JUDGED: floor an upper bound")
    ax.set_title(f"{b}: autocorrelation ({verdict})",
                 fontsize=10)
    ax.set_xlabel("lag [samples]")
    ax.legend(fontsize=8)
    ax = row[1]
    shifts = np.arange(-LAGS, LAGS + 1)
    for j, (k, d) in enumerate(ind["signals"].items()):
        ax.plot(shifts, d["xcorr"], ".-", lw=0.8, color=f"C{j}", label=k)
        ax.axhline(d["bound"], color=f"C{j}", lw=0.5, ls="--")
        ax.axhline(-d["bound"], color=f"C{j}", lw=0.5, ls="--")
    ax.set_title(f"cross-correlation ({'uncorrelated' if r['uncorrelated'] else 'CORRELATED'}"
                 "; 99 % bounds dashed)", fontsize=10)
    ax.set_xlabel("lag [samples]")
    ax.legend(fontsize=8)
    ax = row[2]
    edges = fs * PASSBAND * np.arange(BANDS + 1) / BANDS
    z = np.asarray(w["band_excess"])
    ax.vlines(0.5 * (edges[1:] + edges[:-1]), 0.0, z, lw=6,
              colors=np.where(z > 3.0, "C3", "C0"))
    ax.axhline(3.0, color="k", lw=0.5, ls="--")
    ax.set_title("power per band against the noise floor [sd]", fontsize=10)
    ax.set_xlabel("frequency [Hz]")
    ax = row[3]
    found = {d["form"]: d["share"] for d in r["structure"]}
    ax.barh(list(FORMS), [100 * found.get(n, 0.0) for n in FORMS], color="C3")
    ax.axvline(100 * SHARE_MIN, color="k", lw=0.5, ls="--")
    ax.tick_params(axis="y", labelsize=7)
    ax.set_title("structure held out [% of residual energy]", fontsize=10)
