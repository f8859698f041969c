"""The documentation (docs/, Sphinx with MyST) builds with warnings as errors, from the API's
docstrings and the user guide; the trace format page is the one the code makes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from lvvactl.hil.trace import CHANNELS, MEANING, format_markdown

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_every_trace_channel_is_documented_and_the_page_is_current() -> None:
    assert set(MEANING) == set(CHANNELS)
    assert (DOCS / "trace-format.md").read_text() == format_markdown(), (
        "docs/trace-format.md is stale: python -m lvvactl.hil.trace > docs/trace-format.md")


def test_the_docs_build_with_no_warning(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                        "html", str(DOCS), str(tmp_path)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    api = (tmp_path / "api.html").read_text()
    for name in ("lvvactl.api.run", "lvvactl.api.tune", "lvvactl.api.validate",
                 "lvvactl.hil.scenario.Scenario.load", "lvvactl.errors.ConfigError"):
        assert f'id="{name}"' in api, name
    assert "x_meas" in (tmp_path / "trace-format.html").read_text()
