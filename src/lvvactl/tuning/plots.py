"""Figures of a tuning run (PNG): Bode plots with margins, linear against emulated, lift curves."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lvvactl.tuning.loops import build_loops  # noqa: E402
from lvvactl.tuning.margins import frequency_grid, response  # noqa: E402
from lvvactl.tuning.tuner import Proof, TuneResult  # noqa: E402

LOOPS = (("current", "current_open"), ("velocity", "velocity_open"),
         ("position", "position_open"))


def save_figure(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bode_figure(r: TuneResult, path: Path) -> Path:
    """Each loop's open-loop magnitude and phase at the nominal point, margins marked."""
    proofs = [p for p in (r.before, r.after) if p is not None]
    fig, axes = plt.subplots(2, 3, figsize=(15, 7), sharex="col")
    for k, p in enumerate(proofs):
        loops = build_loops(p.plant, p.gains, r.points["hold"])
        ms = p.margins["hold"]
        for col, (name, attr) in enumerate(LOOPS):
            sys = getattr(loops, attr)
            w = frequency_grid(sys.dt)
            L = response(sys, w)
            f = w / (2 * math.pi)
            ax_m, ax_p = axes[0, col], axes[1, col]
            color = f"C{k}"
            m = ms[name]
            phase = np.degrees(np.unwrap(np.angle(L)))
            if math.isfinite(m.crossover_hz):  # show the crossover's phase in (-360, 0]
                phase -= 360.0 * math.ceil(float(np.interp(m.crossover_hz, f, phase)) / 360.0)
            ax_m.semilogx(f, 20 * np.log10(np.abs(L)), color=color, label=p.label)
            ax_p.semilogx(f, phase, color=color)
            if m.stable and math.isfinite(m.crossover_hz):
                ax_m.axvline(m.crossover_hz, color=color, ls=":", lw=0.8)
                ax_p.plot([m.crossover_hz] * 2, [-180, -180 + m.phase_margin_deg], color=color,
                          lw=2)
                ax_p.annotate(f"PM {m.phase_margin_deg:.0f} deg", (m.crossover_hz,
                              -180 + m.phase_margin_deg), color=color, fontsize=8,
                              xytext=(4, 4 + 10 * k), textcoords="offset points")
            if m.stable and math.isfinite(m.gain_margin_db):
                ax_m.plot([m.phase_crossover_hz] * 2, [0, -m.gain_margin_db], color=color, lw=2)
                ax_m.annotate(f"GM {m.gain_margin_db:.1f} dB", (m.phase_crossover_hz,
                              -m.gain_margin_db), color=color, fontsize=8,
                              xytext=(4, -12 - 10 * k), textcoords="offset points")
            ax_m.set_title(f"{name} loop (at {1 / sys.dt / 1e3:g} kHz)")
    for col in range(3):
        axes[0, col].axhline(0, color="k", lw=0.6)
        axes[1, col].axhline(-180, color="k", lw=0.6)
        axes[0, col].set_ylabel("|L| [dB]")
        axes[1, col].set_ylabel("phase [deg]")
        axes[1, col].set_xlabel("frequency [Hz]")
        for row in range(2):
            axes[row, col].grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{r.options.valve}: open loops at the nominal point (x = lift, gas decayed)")
    return save_figure(fig, path)


def step_figure(r: TuneResult, path: Path) -> Path:
    """Linear against emulated: the lift cycle (position, current) and the steps at lift."""
    p = r.after or r.before
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    tr, sim = p.trace, p.linear_signals
    t0 = r.base.trigger_s
    for ax, ch, scale, label in ((axes[0, 0], "x", 1e3, "position [mm]"),
                                 (axes[1, 0], "i", 1.0, "drive current [A]")):
        ax.plot((tr["t"] - t0) * 1e3, tr[ch] * scale, label="emulated", lw=1.2)
        ax.plot((sim["t"] - t0) * 1e3, sim[ch] * scale, "--", label="linear", lw=1.0)
        ax.set_ylabel(label)
        ax.set_xlabel("time from trigger [ms]")
        ax.grid(alpha=0.3)
    axes[0, 0].plot((sim["t"] - t0) * 1e3, sim["ref_x"] * 1e3, ":", color="k", lw=0.8,
                    label="reference")
    axes[0, 0].legend(fontsize=8)
    axes[0, 0].set_title(f"{p.label}: lift cycle")
    for key, ax in (("small", axes[0, 1]), ("tiny", axes[1, 1])):
        st = p.steps.get(key)
        if st is None:
            ax.set_visible(False)
            continue
        d = st["step"]["delta_m"]
        for name, ls in (("emulated", "-"), ("linear", "--")):
            ax.plot(st[name]["t"] * 1e3, st[name]["x"] / d, ls, label=name)
        ax.axhline(1.0, color="k", lw=0.6)
        ax.set_title(f"{p.label}: {d * 1e3:g} mm step at lift")
        ax.set_xlabel("time from step [ms]")
        ax.set_ylabel("position / step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def lift_figure(proofs: list[Proof], t0: float, path: Path, title: str) -> Path:
    """Position, velocity, current and voltage of each proof's cycle, overlaid."""
    panels = (("x", 1e3, "lift [mm]"), ("v", 1.0, "velocity [m/s]"), ("i", 1.0, "current [A]"),
              ("u", 1.0, "drive voltage [V]"))
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 9), sharex=True)
    for k, p in enumerate(proofs):
        tr = p.trace
        for ax, (ch, scale, label) in zip(axes, panels, strict=True):
            ax.plot((tr["t"] - t0) * 1e3, tr[ch] * scale, color=f"C{k}", lw=1.0,
                    label=f"{p.label} (rise {p.rise_time_s * 1e3:.2f} ms)")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time from trigger [ms]")
    fig.suptitle(title)
    return save_figure(fig, path)
