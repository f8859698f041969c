"""Figures people would rather look at than read: lift, velocity, current, voltage, energy per
valve, the whole run beside one cycle; the stroke sweep beside the paper's band."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lvvactl.hil.trace import Trace  # noqa: E402

PANELS = (("x", 1e3, "lift [mm]"), ("v", 1.0, "velocity [m/s]"), ("i", 1.0, "current [A]"),
          ("u", 1.0, "drive voltage [V]"), ("e_in", 1.0, "energy [J]"))
# the paper's rig: a 60 V / 15 A DC supply (lvva-reference, "Hardware"); a trace from a rig
# of its own carries its drive's (meta supply_V, current_limit_A)
SUPPLY_LIMITS = {"i": (15.0, "15 A current limit"), "u": (60.0, "60 V supply")}
BENCH_CYCLE = 2   # the bench's figures are the mean of cycles 2.. (hil/cycles.py): shown zoomed
ZOOM_BEFORE_S, ZOOM_AFTER_S = 0.002, 0.012  # around the first opening and its seating


def first_cycle(tr: Trace) -> tuple[float, float] | None:
    """(start, end) of the trace's first opening (`nth_opening` 1)."""
    found = nth_opening(tr, 1)
    return found[1] if found else None


def nth_opening(tr: Trace, n: int) -> tuple[int, tuple[float, float]] | None:
    """(k, (start, end)) of the trace's n-th opening, or of its last if it has fewer (k says
    which): from just before the reference leaves the seat to a little after it is back on
    it. None: the valve never opens."""
    t, ref = tr["t"], tr["x_ref"]
    up = ref > 0.0
    starts = np.flatnonzero(up & ~np.concatenate(([False], up[:-1])))
    if not starts.size:
        return None
    k = min(n, starts.size)
    s0 = starts[k - 1]
    back = np.flatnonzero(~up & (np.arange(t.size) > s0))
    end = t[back[0]] if back.size else t[-1]
    return k, (max(t[0], t[s0] - ZOOM_BEFORE_S), min(t[-1], end + ZOOM_AFTER_S))


def drive_limits(tr: Trace) -> dict:
    """The limit lines of this trace's drive (its meta), else the paper's."""
    m = tr.meta or {}
    if "supply_V" not in m:
        return SUPPLY_LIMITS
    i, u = m["current_limit_A"], m["supply_V"]
    return {"i": (i, f"{i:g} A current limit"), "u": (u, f"{u:g} V supply")}


def limit_lines(ax: plt.Axes, ch: str, limits: dict = SUPPLY_LIMITS) -> None:
    """The supply's limits on a current or voltage panel, both signs, labelled once."""
    if ch not in limits:
        return
    value, text = limits[ch]
    ax.axhline(value, color="C3", ls="--", lw=0.9, label=text)
    ax.axhline(-value, color="C3", ls="--", lw=0.9)


def _panel(ax: plt.Axes, tr: Trace, ch: str, scale: float, zoom: bool) -> None:
    t_ms = tr["t"] * 1e3
    y = tr[ch] * scale
    if ch == "e_in":   # net and drawn: a drive that takes energy back makes them differ
        drawn = tr["e_drawn"] * scale
        if zoom:
            y, drawn = y - y[0], drawn - drawn[0]  # the cycle's own energy
        ax.plot(t_ms, drawn, lw=1.0, color="C3", label="drawn from the supply, ∫max(u·i, 0)")
        ax.plot(t_ms, y, lw=1.0, color="C0", label="net in, ∫u·i (returned counted back)")
        ax.grid(alpha=0.3)
        return
    ax.plot(t_ms, y, lw=1.0, color="C0", label="emulated")
    if ch == "x":
        ax.plot(t_ms, tr["x_ref"] * scale, lw=0.8, ls="--", color="C1", label="reference")
    if ch == "v":
        ax.plot(t_ms, tr["v_ref"], lw=0.8, ls="--", color="C1", label="reference")
    if ch == "i":
        ax.plot(t_ms, tr["i_cmd"], lw=0.6, color="C2", alpha=0.7, label="command")
    limits = drive_limits(tr)
    limit_lines(ax, ch, limits)
    if ch in ("i", "u"):  # keep the signal readable: the limit lines sit at the panel's edge
        peak = max(float(np.abs(y).max()), 1e-9)
        lim = limits[ch][0]
        ax.set_ylim(-1.08 * max(lim, peak), 1.08 * max(lim, peak))
    ax.grid(alpha=0.3)


def lift_figure(traces: dict[str, Trace], path: str | Path, title: str = "",
                window: tuple[float, float] | None = None) -> Path:
    """`lift_axes`, written as a PNG."""
    fig = lift_axes(traces, title, window)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return p


def lift_axes(traces: dict[str, Trace], title: str = "",
              window: tuple[float, float] | None = None) -> plt.Figure:
    """Per valve two columns (the run, and the first cycle the bench's figures average, cycle
    2, zoomed: the first if the run has one), five rows (lift, velocity, current and voltage
    with the drive's limits, energy net and drawn)."""
    names = list(traces)
    fig, axes = plt.subplots(len(PANELS), 2 * len(names), figsize=(5.0 * 2 * len(names), 11),
                             squeeze=False)
    for col, name in enumerate(names):
        full = traces[name] if window is None else traces[name].window(*window)
        found = nth_opening(full, BENCH_CYCLE)
        which = (f"cycle {found[0]}" + (" (first of the bench's mean)"
                                         if found[0] == BENCH_CYCLE else " (its only one)")
                 if found else "no opening")
        views = ((full, False, f"{name}: the run"),
                 (full.window(*found[1]) if found else full, True, f"{name}: {which}"))
        for k, (tr, zoom, head) in enumerate(views):
            c = 2 * col + k
            for row, (ch, scale, text) in enumerate(PANELS):
                ax = axes[row, c]
                _panel(ax, tr, ch, scale, zoom)
                ax.set_ylabel(text if ch != "e_in" or not zoom else "energy of the cycle [J]")
            axes[0, c].set_title(head)
            axes[-1, c].set_xlabel("time [ms]")
            for row in (0, 2, 3):
                axes[row, c].legend(loc="upper right", fontsize=8)
            axes[4, c].legend(loc="upper left", fontsize=8)   # the energy climbs to the right
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def sweep_figure(rows: list[dict], path: str | Path) -> Path:
    """`sweep_axes`, written as a PNG."""
    fig = sweep_axes(rows)
    p = Path(path)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def sweep_axes(rows: list[dict]) -> plt.Figure:
    """Energy per cycle against stroke, emulated beside the paper and its tolerance band
    (the bench's `tolerance_pct`, ±20 %), one colour a valve."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for k, valve in enumerate(sorted({r["valve"] for r in rows})):
        rs = sorted((r for r in rows if r["valve"] == valve), key=lambda r: r["stroke_m"])
        s = np.array([r["stroke_m"] for r in rs]) * 1e3
        paper = np.array([r["paper_J"] for r in rs])
        tol = np.array([r.get("tolerance_pct") or 0.0 for r in rs]) / 100.0
        ax.fill_between(s, paper * (1 - tol), paper * (1 + tol), color=f"C{k}", alpha=0.15,
                        label=f"{valve} paper ±{100 * tol.max():.0f} %")
        ax.plot(s, paper, "o--", color=f"C{k}", label=f"{valve} paper")
        ax.plot(s, [r["emulated_J"] for r in rs], "s-", color=f"C{k}", label=f"{valve} emulated")
    ax.set_xlabel("stroke [mm]")
    ax.set_ylabel("energy per cycle [J]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
