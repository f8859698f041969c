"""The command line of a generator whose output is a shipped file (tools/gen_dbc.py, tools/
gen_eds.py): write it, or with --check compare it (exit 1 when it differs, as CI's tests do)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path


def generator_main(path: Path, render: Callable[[], str], doc: str, script: str,
                   argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        same = path.exists() and path.read_text() == text
        print(f"{path}: {'up to date' if same else f'differs from {script}'}")
        return 0 if same else 1
    path.write_text(text)
    print(f"wrote {path}")
    return 0
