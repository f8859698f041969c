"""The bench figures show what engineers check: the supply's limits, the energy, one cycle."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.figures import lift_axes, sweep_axes


@pytest.fixture(scope="module")
def traces(leg):
    return run_scenario(leg)


def _hlines(ax) -> set[float]:  # noqa: ANN001
    return {round(float(line.get_ydata()[0]), 6) for line in ax.get_lines()
            if len(set(np.round(line.get_ydata(), 9))) == 1}


def test_every_time_plot_has_the_supply_limits_and_an_energy_panel(traces):
    fig = lift_axes(traces)
    axes = np.array(fig.axes).reshape(5, -1)
    assert axes.shape[1] == 2 * len(traces)  # the run and its first cycle, per valve
    for col in range(axes.shape[1]):
        assert {15.0, -15.0} <= _hlines(axes[2, col]), "15 A lines on the current panel"
        assert {60.0, -60.0} <= _hlines(axes[3, col]), "60 V lines on the voltage panel"
        assert "15 A current limit" in [t.get_text() for t in axes[2, col].get_legend().texts]
        # the limits are in view, not clipped off the panel
        assert axes[3, col].get_ylim()[1] >= 60.0
    # energy, net and drawn, each named (issue 20: the panel showed net as "drawn", 34 %
    # below the gross): the run's end at the trace's totals; the zoom from the cycle's zero
    name = next(iter(traces))
    lines = {ln.get_label().split(",")[0]: ln for ln in axes[4, 0].get_lines()}
    assert lines["net in"].get_ydata()[-1] == pytest.approx(traces[name]["e_in"][-1])
    assert lines["drawn from the supply"].get_ydata()[-1] == pytest.approx(
        traces[name]["e_drawn"][-1])
    assert traces[name]["e_drawn"][-1] > traces[name]["e_in"][-1]  # the drive takes some back
    assert all(ln.get_ydata()[0] == 0.0 for ln in axes[4, 1].get_lines())
    plt.close(fig)


def test_the_zoom_is_the_first_cycle_the_bench_averages(traces):
    """The bench's figures are the mean of cycles 2.. (hil/cycles.py): the zoom shows cycle 2
    and says so (it showed the first, which the bench leaves out)."""
    fig = lift_axes(traces)
    axes = np.array(fig.axes).reshape(5, -1)
    for col, tr in enumerate(traces.values()):
        assert "cycle 2" in axes[0, 2 * col + 1].get_title()
        lo, hi = (v / 1e3 for v in axes[0, 2 * col + 1].get_lines()[0].get_xdata()[[0, -1]])
        up = tr["x_ref"] > 0
        starts = np.flatnonzero(up[1:] & ~up[:-1]) + 1
        t_open = tr["t"][starts[0] if tr["x_ref"][0] > 0 else starts[1]]
        assert lo < t_open < hi
        assert hi - lo < 0.5 * (tr["t"][-1] - tr["t"][0])  # one cycle, not the run
        # the whole lift of that cycle is inside the window
        w = (tr["t"] >= lo) & (tr["t"] <= hi)
        assert tr["x"][w].max() == pytest.approx(tr["x"].max(), rel=0.02)
    plt.close(fig)


def test_the_stroke_sweep_shows_the_papers_band():
    rows = [{"valve": "exhaust", "stroke_m": s, "paper_J": e, "emulated_J": 1.1 * e,
             "tolerance_pct": 20.0} for s, e in ((0.004, 0.1), (0.006, 0.2))]
    fig = sweep_axes(rows)
    ax = fig.axes[0]
    band = [c for c in ax.collections if "±20 %" in c.get_label()]
    assert band, "a labelled ±20 % band"
    ys = band[0].get_paths()[0].vertices[:, 1]
    assert ys.min() == pytest.approx(0.08) and ys.max() == pytest.approx(0.24)
    plt.close(fig)
