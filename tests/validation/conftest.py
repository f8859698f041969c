"""Shared fixtures: emulator records (made once per session) and the EMPS benchmark files."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lvvactl.hil.synth import make_record, write_csv
from lvvactl.identify.pipeline import Options, validate

# the benchmark's two records ship with the tests (tests/data/emps, with its citation);
# LVVACTL_EMPS_DIR points elsewhere (another copy of the same files)
EMPS_DIR = Path(os.environ.get("LVVACTL_EMPS_DIR",
                               Path(__file__).resolve().parents[1] / "data" / "emps"))
SHIPPED = Path(__file__).resolve().parents[2] / "src" / "lvvactl" / "identify"


@pytest.fixture(scope="session")
def record_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("records")


@pytest.fixture(scope="session")
def make_csv(record_dir: Path):
    """make_csv(effect, **kw) -> path of an emulator record with that effect (cached)."""
    cache: dict[tuple, Path] = {}

    def make(effect: str, seconds: float = 2.0, seed: int = 1, plant: str = "exhaust",
             rate_hz: float | None = None) -> Path:
        key = (effect, seconds, seed, plant, rate_hz)
        if key not in cache:
            name = f"{plant}_{effect}_{seconds:g}s_{seed}_{rate_hz or 'native'}.csv"
            cache[key] = write_csv(record_dir / name,
                                   make_record(effect, seconds, seed, plant, rate_hz))
        return cache[key]

    return make


@pytest.fixture(scope="session")
def validated(make_csv, tmp_path_factory: pytest.TempPathFactory):
    """validated(effect) -> Result of validating that record against plant/exhaust.yaml."""
    out = tmp_path_factory.mktemp("validated")
    cache = {}

    def run(effect: str, **kw):
        if effect not in cache:
            cache[effect] = validate(make_csv(effect, **kw), "exhaust",
                                     opts=Options(out_dir=out / effect))
        return cache[effect]

    return run


@pytest.fixture(scope="session")
def emps_files() -> tuple[Path, Path]:
    files = (EMPS_DIR / "DATA_EMPS.csv", EMPS_DIR / "DATA_EMPS_PULSES.csv")
    if not all(f.exists() for f in files):
        # under CI this skip is a failure (tests/conftest.py)
        pytest.skip(f"EMPS data not found in {EMPS_DIR} (set LVVACTL_EMPS_DIR)")
    return files
