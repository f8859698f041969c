"""Remedies that converge (issue 22): every way out a refusal of `lvvactl tune` prints, when
followed, is accepted (gains confirmed and written) or refused for a new reason — a refusal
that offers none of the ways already offered — never back into the same circle.

The refusals are the real command's (`main`), the remedies read from its one line, each
followed by running the command again with it added. Slow: each refusal runs the search and
its diagnostic searches, each remedy a whole tune."""

from __future__ import annotations

import json
import re

import pytest

from lvvactl.cli import main

REFUSAL = re.compile(r"would hold with: (.*)$")


def _tune(argv: list[str], out, capsys) -> tuple[int, str]:  # noqa: ANN001
    code = main(["tune", *argv, "--no-figures", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err[-1] if err else ""


def _ways(line: str) -> list[str]:
    m = REFUSAL.search(line)
    assert m, line
    return [] if m.group(1) == "none found" else m.group(1).split(" | or | ")


def _reason(line: str) -> str:
    """The refusal's reason: what it says binds, without the ways out."""
    return line.split("; would hold with:")[0]


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["intake", "--velocity-bw", "80"], ["intake"]],
                         # issue 22's case, and the intake at its defaults (refused on its
                         # second draw by a hair: 792/800, needs 797; both ways out measured
                         # to confirm, 1995/2000 and, at 0.98, 1977/2000)
                         ids=["intake-velocity-bw-80", "intake-default"])
def test_every_remedy_followed_is_accepted_or_refused_anew(argv, tmp_path, capsys):
    code, line = _tune(argv, tmp_path / "asked", capsys)
    assert code == 2 and line.startswith("lvvactl tune: spread: no gains hold"), line
    ways = _ways(line)
    assert ways, f"a refusal without a way out: {line}"
    for k, way in enumerate(ways):
        out = tmp_path / f"way{k}"
        code2, line2 = _tune([*argv, *way.split()], out, capsys)
        if code2 == 0:
            doc = json.loads((out / "report.json").read_text())
            v = doc["verdict"]
            assert v["confirmed"], (way, v)
            # confirmed means the fresh draw's interval clears the asked rate
            fresh = doc["after"]["spread"]["validation"]
            assert fresh["holds_here"] and fresh["interval"]["low"] >= fresh["asked_rate"]
            assert (out / f"{argv[0]}-gains.yaml").is_file()
            continue
        assert code2 == 2, (way, line2)
        assert _reason(line2) != _reason(line), (way, line2)
        again = set(_ways(line2)) & set(ways)
        assert not again, f"following {way!r} offers {again} again: {line2}"
