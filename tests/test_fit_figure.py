"""fit-paper's figure draws a bound as a bound (issue 20, item 4): the paper's "< 0.25 J"
figures were drawn as 1.0 +- 10 % bars, as if 0.25 J were a value the emulator must hit."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")


def _doc() -> dict:
    fig = [{"figure": "lift_time_s", "paper": 0.0129, "tolerance_pct": 10.0, "before": 0.012,
            "after": None},
           {"figure": "energy_open_J (< 0.25)", "paper": 0.25, "tolerance_pct": 0.0,
            "upper_bound": True, "before": 0.11, "after": None}]
    return {"valves": {"exhaust": {"figures": fig, "best_text": "none",
                                   "error_before": {"rms_miss_pct": 7.0},
                                   "error_after": None}}}


def test_an_upper_bound_is_a_ceiling_marker_not_a_tolerance_bar(tmp_path: Path,
                                                                 monkeypatch) -> None:
    import matplotlib.pyplot as plt

    from lvvactl.identify.paper import report

    shown = {}
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda f=None: shown.setdefault("fig", f))
    report.figure(_doc(), tmp_path / "fit.png")
    ax = shown["fig"].axes[0]
    real_close(shown["fig"])
    labels = ax.get_legend_handles_labels()[1]
    assert "paper's upper bound (anything below meets it)" in labels
    bars = [c for c in ax.containers if c.__class__.__name__ == "ErrorbarContainer"]
    assert len(bars) == 1 and list(bars[0].lines[0].get_xdata()) == [0]   # only the value
    assert (tmp_path / "fit.png").stat().st_size > 0
