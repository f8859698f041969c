"""Figures of a tuning run (PNG): the lift cycle and steps (linear against emulated), the lift
before and after with the supply's limits; the loop figures are `plots_loops`."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lvvactl.hil.figures import drive_limits, limit_lines  # noqa: E402
from lvvactl.tuning.plots_loops import loop_figures, save_figure  # noqa: E402
from lvvactl.tuning.proof import Proof  # noqa: E402
from lvvactl.tuning.steptest import SETTLING_BAND  # noqa: E402
from lvvactl.tuning.tuner import TuneResult  # noqa: E402


def _step_label(name: str, f) -> str:  # noqa: ANN001 - a steptest.StepFigures
    return f"{name}: {f.words()}"


def step_axes(r: TuneResult) -> plt.Figure:
    """Linear against emulated: the lift cycle (position, current) and the steps at lift."""
    p = r.after or r.before
    fig, axes = plt.subplots(2, 2, figsize=(13, 9.5))
    tr, sim = p.trace, p.linear_signals
    t0 = r.base.trigger_s
    for ax, ch, scale, text in ((axes[0, 0], "x", 1e3, "position [mm]"),
                                (axes[1, 0], "i", 1.0, "drive current [A]")):
        ax.plot((tr["t"] - t0) * 1e3, tr[ch] * scale, label="emulated", lw=1.2)
        ax.plot((sim["t"] - t0) * 1e3, sim[ch] * scale, "--", label="linear", lw=1.0)
        ax.set_ylabel(text)
        ax.set_xlabel("time from trigger [ms]")
        ax.grid(alpha=0.3)
    limits = drive_limits(tr)   # the tuned valve's drive, not the paper's
    limit_lines(axes[1, 0], "i", limits)
    axes[1, 0].set_ylim(-1.08 * limits["i"][0], 1.08 * limits["i"][0])
    axes[0, 0].plot((sim["t"] - t0) * 1e3, sim["ref_x"] * 1e3, ":", color="k", lw=0.8,
                    label="reference")
    for ax in axes[:, 0]:
        ax.legend(fontsize=8)
    axes[0, 0].set_title(f"{p.label}: lift cycle")
    for key, ax in (("small", axes[0, 1]), ("tiny", axes[1, 1])):
        st = p.steps.get(key)
        if st is None:
            ax.set_visible(False)
            continue
        d = st["step"]["delta_m"]
        for name, ls in (("emulated", "-"), ("linear", "--")):
            ax.plot(st[name]["t"] * 1e3, st[name]["x"] / d, ls,
                    label=_step_label(name, st[name]["figures"]))
        ax.axhline(1.0, color="k", lw=0.6)
        ax.axhspan(1 - SETTLING_BAND, 1 + SETTLING_BAND, color="C2", alpha=0.15,
                   label="±2 % settling band")
        ax.set_title(f"{p.label}: {d * 1e3:g} mm step at lift\nwindow "
                     f"{st['step']['window_s'] * 1e3:.0f} ms = 6 x the slowest closed-loop "
                     f"mode's {st['step']['slowest_tau_s'] * 1e3:.1f} ms", fontsize=9)
        ax.set_xlabel("time from step [ms]")
        ax.set_ylabel("position / step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14))
    return fig


def lift_axes(proofs: list[Proof], t0: float, title: str) -> plt.Figure:
    """Position, velocity, current and voltage of each proof's cycle, overlaid, with the
    supply's limits on the current and voltage panels."""
    panels = (("x", 1e3, "lift [mm]"), ("v", 1.0, "velocity [m/s]"), ("i", 1.0, "current [A]"),
              ("u", 1.0, "drive voltage [V]"))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 10), sharex=True)
    for k, p in enumerate(proofs):
        tr = p.trace
        for ax, (ch, scale, text) in zip(axes, panels, strict=True):
            ax.plot((tr["t"] - t0) * 1e3, tr[ch] * scale, color=f"C{k}", lw=1.0,
                    label=f"{p.label} (rise {p.rise_time_s * 1e3:.2f} ms)")
            ax.set_ylabel(text)
            ax.grid(alpha=0.3)
    limits = drive_limits(proofs[0].trace) if proofs else {}
    for ax, (ch, _s, _t) in zip(axes, panels, strict=True):
        if ch in limits:
            limit_lines(ax, ch, limits)
            peak = max(float(np.abs(ax.get_ylim()).max()), limits[ch][0])
            ax.set_ylim(-1.08 * peak, 1.08 * peak)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time from trigger [ms]")
    fig.suptitle(title)
    return fig


def all_figures(r: TuneResult, out: Path, valve: str) -> list[Path]:
    """Every figure of a tuning run, written into `out`."""
    proofs = [p for p in (r.before, r.after) if p is not None]
    return [*loop_figures(r, out), save_figure(step_axes(r), out / "step.png"),
            save_figure(lift_axes(proofs, r.base.trigger_s,
                                  f"{valve}: lift before and after tuning (emulated)"),
                        out / "lift.png")]
