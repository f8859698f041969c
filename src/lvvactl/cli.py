"""The `lvvactl` command: a thin dispatcher over one module per subcommand.

Each module in `lvvactl.commands` offers `register(subparsers)`; heavy imports happen inside
the subcommand's run function, so `lvvactl --help` stays quick. A bad flag value (argparse)
or a ConfigError becomes one line on stderr and exit status 2, never a traceback; a fault of a
running node (LvvaError) exit 1; an interrupt 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

from lvvactl.errors import ConfigError, LvvaError

COMMANDS = ("run", "tune", "sweep", "validate", "fit-paper", "plant", "controller", "sequence",
            "record", "scenarios", "new-rig")


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (`lvvactl plant: --duration: ...`), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message.replace(chr(10), ' ')} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="lvvactl",
        description="Firmware-in-the-loop emulator for voice coil valve actuators (LVVA).",
        epilog="Start with: lvvactl run leg-10hz   (the paper's bench on the embedded virtual bus)",
    )
    parser.add_argument("--version", action="version", version=f"lvvactl {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        # A command that cannot load is a broken install: say which and why, never hide it.
        try:
            module = importlib.import_module(f"lvvactl.commands.{name.replace('-', '_')}")
        except ImportError as exc:
            raise CommandLoadError(f"lvvactl: the '{name}' command cannot load ({exc}); "
                                   "reinstall lvvactl") from exc
        module.register(sub)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("lvvactl")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "(not installed)"


class CommandLoadError(LvvaError):
    """A subcommand's module failed to import."""


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
    except CommandLoadError as exc:
        print(exc, file=sys.stderr)
        return 1
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"lvvactl {args.command}: {exc}", file=sys.stderr)
        return 2
    except LvvaError as exc:
        print(f"lvvactl {args.command}: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"lvvactl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
