"""`lvvactl scenarios` lists what `run NAME` takes: every YAML in the package's scenario folder,
each with its valves and rate as the scenario itself loads them, and each name accepted by
`run --check`."""

from __future__ import annotations

import json
from pathlib import Path

from lvvactl.cli import main

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "hil" / "scenarios"


def test_the_listing_is_every_shipped_file_and_each_runs(capsys):
    assert main(["scenarios", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert sorted(r["name"] for r in rows) == sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
    four = next(r for r in rows if r["name"] == "leg-4valve")
    assert four["valves"] == ["intake-a", "exhaust-a", "intake-b", "exhaust-b"]
    assert next(r for r in rows if r["name"] == "exhaust-1khz")["control_rate_hz"] == 1000
    for r in rows:
        assert main(["run", r["name"], "--check"]) == 0, r["name"]
    assert main(["scenarios"]) == 0
    table = capsys.readouterr().out
    assert all(r["name"] in table and r["description"] in table for r in rows)
