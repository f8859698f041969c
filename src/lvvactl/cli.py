"""The `lvvactl` command: a thin dispatcher over one module per subcommand.

Each module in `lvvactl.commands` offers `register(subparsers)`; heavy imports happen inside
the subcommand's run function, so `lvvactl --help` stays quick. A ConfigError becomes one line
on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from lvvactl.errors import ConfigError, LvvaError

COMMANDS = ("run", "tune", "sweep", "validate", "plant", "controller", "sequence", "record")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lvvactl",
        description="Firmware-in-the-loop emulator for voice coil valve actuators (LVVA).",
        epilog="Start with: lvvactl run leg-10hz   (the paper's bench on the embedded virtual bus)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"lvvactl.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"lvvactl.commands.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
