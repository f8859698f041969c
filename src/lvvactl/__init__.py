"""lvvactl: a firmware-in-the-loop emulator for voice coil valve actuators.

The command line is ``lvvactl`` (``lvvactl --help``); the same jobs from Python are
:mod:`lvvactl.api`'s, re-exported here: ``Scenario``, ``run``, ``tune``, ``validate``,
``sweep``, ``load_traces``, ``TRACE_UNITS``. Importing the package loads none of the
emulator: each name loads what it needs when first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from lvvactl.api import JobResult, RunResult, run, sweep, tune, validate

if TYPE_CHECKING:   # loaded by __getattr__ when first used
    from lvvactl.hil.scenario import Scenario
    from lvvactl.hil.trace import load_traces

    TRACE_UNITS: dict[str, str]

__all__ = ["JobResult", "RunResult", "Scenario", "TRACE_UNITS", "run", "tune", "validate",
           "sweep", "load_traces"]


def __getattr__(name: str) -> Any:  # noqa: ANN401 - Scenario, TRACE_UNITS, load_traces
    from lvvactl import api

    return api.__getattr__(name)
