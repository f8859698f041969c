"""The paper fit's report: one JSON document, a text table, and a figure (paper vs emulated per
figure, before and after the best explanation)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from lvvactl.identify.paper.effects import FORWARD
from lvvactl.identify.paper.fit import Fit, ValveFit
from lvvactl.identify.paper.fit import _weighted as _weighted_of

EFFECTS = {f.key: f for f in FORWARD}


def rms_pct(fit: Fit, vf: ValveFit) -> float:
    """RMS of the relative misses over the valve's figures [%] (an upper-bound figure counts
    only its excess)."""
    m = [max(fit.misses[f.name], 0.0) if f.upper_bound else fit.misses[f.name]
         for f in vf.figures]
    return 100.0 * math.sqrt(float(np.mean(np.square(m))))


def _within(vf: ValveFit, fit: Fit) -> int:
    return sum(abs(_weighted_of(f, fit.misses[f.name])) <= 1.0 for f in vf.figures)


def describe(fit: Fit | None) -> str:
    if fit is None:
        return "none"
    return " + ".join(f"{EFFECTS[k].title}: {EFFECTS[k].param} = {v:.4g} ± {s:.2g} "
                      f"{EFFECTS[k].unit}" for k, v, s in zip(fit.keys, fit.values, fit.sigma,
                                                             strict=True))


def to_doc(fits: list[ValveFit], timing: dict) -> dict:
    valves = {}
    for vf in fits:
        best = vf.best
        figs = []
        for f in vf.figures:
            figs.append({"figure": f.name, "paper": f.value, "condition": {
                "lift_m": f.condition.lift_m, "pressure_difference_Pa": f.condition.pressure_Pa},
                "tolerance_pct": f.tolerance_pct, "upper_bound": f.upper_bound,
                "before": vf.before.emulated[f.name], "before_miss_pct":
                100 * vf.before.misses[f.name],
                "after": best.emulated[f.name] if best else None,
                "after_miss_pct": 100 * best.misses[f.name] if best else None})
        valves[vf.valve] = {
            "figures": figs,
            "error_before": {"weighted_ssr": vf.before.cost, "rms_miss_pct":
                             rms_pct(vf.before, vf), "within_target": _within(vf, vf.before)},
            "error_after": ({"weighted_ssr": best.cost, "rms_miss_pct": rms_pct(best, vf),
                             "within_target": _within(vf, best)} if best else None),
            "best": best.as_dict(EFFECTS) if best else None,
            "best_text": describe(best),
            "best_single": vf.best_single.as_dict(EFFECTS) if vf.best_single else None,
            "best_pair": vf.best_pair.as_dict(EFFECTS) if vf.best_pair else None,
            "singles": [s.as_dict(EFFECTS) for s in vf.singles],
            "pairs": [p.as_dict(EFFECTS) for p in vf.pairs],
            "unexplained": vf.unexplained(),
            "outside_target_under_best": ({f.name: 100 * best.misses[f.name]
                                           for f in vf.figures if abs(_weighted_of(
                                               f, best.misses[f.name])) > 1.0} if best else {}),
            "n_figures": len(vf.figures),
        }
    return {"valves": valves, "timing": timing,
            "method": "scipy least_squares over one-cycle emulator runs (hil.paper_runs); "
                      "residual = relative miss / target; uncertainty from the Jacobian; "
                      "best = lowest AIC among effects that help and stay physical"}


def format_text(doc: dict) -> str:
    lines = ["lvvactl fit-paper: the paper's figures as the record, the emulator as the model"]
    for valve, d in doc["valves"].items():
        eb, ea = d["error_before"], d["error_after"]
        lines += ["", f"{valve}: {d['n_figures']} figures; best explanation: {d['best_text']}",
                  f"  error before: RMS miss {eb['rms_miss_pct']:.1f} %, {eb['within_target']}"
                  f"/{d['n_figures']} within target" + (
                      f"; after: RMS miss {ea['rms_miss_pct']:.1f} %, {ea['within_target']}/"
                      f"{d['n_figures']} within target" if ea else "; nothing helps"),
                  f"  {'figure':34} {'paper':>9} {'before':>9} {'miss':>7} {'after':>9} "
                  f"{'miss':>7}  target"]
        for f in d["figures"]:
            after = (f"{f['after']:>9.4g} {f['after_miss_pct']:>+6.1f}%" if f["after"]
                     is not None else f"{'-':>9} {'-':>7}")
            tag = "  UNEXPLAINED" if f["figure"] in d["unexplained"] else ""
            target = f"<{f['paper']:g}" if f["upper_bound"] else f"±{f['tolerance_pct']:g}%"
            lines.append(f"  {f['figure']:34} {f['paper']:>9.4g} {f['before']:>9.4g} "
                         f"{f['before_miss_pct']:>+6.1f}% {after}  {target}{tag}")
        lines.append(f"  {'effect':34} {'value ± uncertainty [unit]':44} {'SSR':>7}  verdict "
                     f"(SSR before {eb['weighted_ssr']:.2f})")
        for s in d["singles"] + d["pairs"]:
            name = "+".join(e["key"] for e in s["effects"])
            val = ", ".join(f"{e['value']:.4g} ± {e['sigma']:.2g} {e['unit']}"
                            for e in s["effects"])
            lines.append(f"  {name:34} {val:44} {s['cost']:>7.2f}  {s['verdict']}")
        if d["unexplained"]:
            lines.append("  unexplained (no candidate, single or pair, brings it within its "
                         "target): " + ", ".join(f"{k} (least {v:.1f}x its target)"
                                                 for k, v in d["unexplained"].items()))
        else:
            lines.append("  every figure is within its target under some candidate")
        if d["outside_target_under_best"]:
            lines.append("  outside its target under the best explanation: " + ", ".join(
                f"{k} {v:+.1f} %" for k, v in d["outside_target_under_best"].items()))
    t = doc["timing"]
    lines += ["", f"fit: {t['total_s']:.1f} s wall, {t['evaluations']} evaluations "
              f"({t['runs']} emulator cycles); slowest single candidate "
              f"{t['slowest_single_s']:.1f} s"]
    return "\n".join(lines)


def figure(doc: dict, path: Path) -> Path:
    """Per valve: emulated / paper for every figure, before and after, with the targets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    valves = list(doc["valves"].items())
    fig, axes = plt.subplots(len(valves), 1, figsize=(14, 3.8 * len(valves)), squeeze=False)
    for ax, (valve, d) in zip(axes[:, 0], valves, strict=True):
        figs = d["figures"]
        k = np.arange(len(figs))
        before = [f["before"] / f["paper"] for f in figs]
        after = [f["after"] / f["paper"] if f["after"] is not None else np.nan for f in figs]
        bound = np.array([bool(f.get("upper_bound")) for f in figs])
        tol = np.array([(f["tolerance_pct"] or 10) / 100 for f in figs])
        ax.bar(k - 0.2, before, 0.4, label="emulated, the paper's model", color="0.6")
        best = textwrap.fill(f"with the best explanation: {d['best_text']}", 48)
        ax.bar(k + 0.2, after, 0.4, label=best, color="tab:blue")
        if (~bound).any():
            ax.errorbar(k[~bound], np.ones(int((~bound).sum())), yerr=tol[~bound], fmt="k_",
                        capsize=4, label="paper ± target")
        if bound.any():   # a bound is a ceiling, not a value with a tolerance (issue 20)
            ax.scatter(k[bound], np.ones(int(bound.sum())), marker="v", s=60, color="k",
                       zorder=3, label="paper's upper bound (anything below meets it)")
        ax.set_xticks(k, [f["figure"].replace(" @ ", "\n@ ") for f in figs], rotation=60,
                      ha="right", fontsize=7)
        ax.set_ylabel("emulated / paper")
        ax.set_title(f"{valve}: RMS miss {d['error_before']['rms_miss_pct']:.1f} % -> " + (
            f"{d['error_after']['rms_miss_pct']:.1f} %" if d["error_after"] else "no help"))
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        ax.axhline(1.0, color="k", lw=0.5)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
