"""Shared fixtures: small plants and scenarios built from the shipped parameter sets; and the
session's own network namespace at a desk."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings
from support import IN_CI

from lvvactl.hil.scenario import load_scenario
from lvvactl.plant.gas import GasLoad
from lvvactl.plant.params import load_plant

# CI runs the property tests derandomised (a fixed seed per test: a red CI is reproducible and
# never random); at a desk they explore with a fresh seed each run.
settings.register_profile("ci", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if IN_CI else "dev")


NETNS = Path(__file__).resolve().parent.parent / "tools" / "netns-run.sh"


def pytest_configure(config: pytest.Config) -> None:
    """At a desk the README's one test command runs the cross-process tests too: where
    multicast does not stay on this host, the session runs itself again inside a private
    network namespace whose lo carries it (tools/netns-run.sh: root, or unprivileged user
    namespaces), so the udp_multicast processes meet there (it skipped 44 of them: issue 20).
    Not under CI (its stages choose their own), not twice, not with LVVA_NO_NETNS=1; where no
    namespace can be made the tests that need one skip, saying so."""
    import support

    support.adopt_orphans()  # what a test abandons stays ours (support.lingering_nodes)
    # the failures file is this session's alone: taken out of the environment before any
    # test starts a node (a node's child had rewritten its record: helper-43), the records
    # kept here and written once, when the session ends
    _FAILURES["file"] = os.environ.pop(support.FAILURES_FILE_ENV, None)
    if IN_CI or os.environ.get("LVVA_IN_NETNS") or os.environ.get("LVVA_NO_NETNS"):
        return
    from lvvactl.hil.bus import multicast_on_loopback

    if multicast_on_loopback() or not NETNS.is_file():
        return
    probe = subprocess.run(["sh", str(NETNS), "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        config._lvva_no_netns = probe.stderr.strip() or "unshare refused"  # type: ignore[attr-defined]
        return
    print("lvvactl tests: running inside a private network namespace (tools/netns-run.sh), "
          "so the cross-process udp_multicast tests run too (LVVA_NO_NETNS=1: here instead)",
          file=sys.stderr, flush=True)
    env = {**os.environ, "LVVA_IN_NETNS": "1"}
    if _FAILURES["file"]:  # the session run again inside keeps the file
        env[support.FAILURES_FILE_ENV] = _FAILURES["file"]
    os.execve("/bin/sh", ["sh", str(NETNS), sys.executable, "-m", "pytest",
                          *config.invocation_params.args], env)


def pytest_terminal_summary(terminalreporter, config: pytest.Config) -> None:  # noqa: ANN001
    why = getattr(config, "_lvva_no_netns", None)
    if why:
        terminalreporter.write_line(f"lvvactl tests: no private network namespace here ({why}): "
                                    "the cross-process udp_multicast tests skipped")


def pytest_collection_modifyitems(config: pytest.Config, items: list) -> None:
    """Every test's run may be measured once more when it failed in one of the host's
    waves, if it made a real-time run (support.measure_again_after_a_wave says when)."""
    from support import measure_again_after_a_wave

    for item in items:
        if isinstance(item, pytest.Function):
            item.runtest = measure_again_after_a_wave(item.runtest)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under CI a skipped test is a failed one: each CI stage selects the tests whose premise
    it provides (README, "Testing"), so a missing premise there (no data, no route, no vcan0)
    is a broken stage, never a silent pass."""
    outcome = yield
    rep = outcome.get_result()
    if IN_CI and rep.skipped and not hasattr(rep, "wasxfail"):
        reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        rep.outcome = "failed"
        rep.longrepr = f"CI: this test would have skipped ({reason}); its stage must provide it"
    if rep.failed and not hasattr(rep, "wasxfail"):
        import support

        _record_failure(rep.nodeid, rep.when != "teardown" and _made_realtime_run(item),
                        getattr(item, "_lvva_after", None), support.fixture_spans(item))


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef, request):  # noqa: ANN001
    """Which fixtures started a real-time run (a module's one run its tests judge): a test
    that failed on one made a real-time run too (support.failure_record)."""
    import support

    before = support.realtime_runs[0]
    outer = support.run_start[0], list(support.run_spans)  # a fixture the test body asked for
    support.runs_begin()  # the fixture's own runs' steal (support.steal_during)
    key = support.fixture_key(fixturedef, fixturedef.cache_key(request))
    support.realtime_fixtures.pop(key, None)  # set up anew: its runs, or none
    yield
    if support.realtime_runs[0] > before:
        support.realtime_fixtures[key] = support.runs_steal()
    support.run_start[0], support.run_spans[:] = outer


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item) -> None:  # noqa: ANN001
    """No run of the test before counts for this one (helper-45's H1)."""
    import support

    support.runs_begin()


def _made_realtime_run(item) -> bool:  # noqa: ANN001
    import support

    if getattr(item, "_lvva_realtime", False):
        return True
    return any(k in support.realtime_fixtures for k in support.item_fixture_keys(item))


_FAILURES: dict = {"file": None, "records": []}  # this session's, written when it ends


def _record_failure(nodeid: str, realtime: bool, after: dict | None,
                    spans: list = ()) -> None:
    """One record for the later pass that may measure real-time failures again (support.py,
    FAILURES_FILE_ENV); nothing unless that file was named."""
    import support

    if _FAILURES["file"]:
        _FAILURES["records"].append(support.failure_record(nodeid, realtime, after, spans))


def pytest_collectreport(report) -> None:  # noqa: ANN001
    if report.failed:  # a module that does not import: never the machine's
        _record_failure(report.nodeid, False, None)


def pytest_sessionfinish(session, exitstatus) -> None:  # noqa: ANN001
    import json

    path = _FAILURES["file"]
    if path:  # the session ended (an interrupted one writes nothing): every record at once
        lines = [*_FAILURES["records"], {"session_exit": int(exitstatus)}]
        with open(path, "w") as f:
            f.write("".join(json.dumps(x) + "\n" for x in lines))


@pytest.fixture(scope="session")
def exhaust():
    return load_plant("exhaust")


@pytest.fixture(scope="session")
def intake():
    return load_plant("intake")


@pytest.fixture(scope="session")
def leg():
    return load_scenario("leg-10hz")


@pytest.fixture
def no_gas() -> GasLoad:
    return GasLoad(profile="constant", pressure_difference_Pa=0.0)
