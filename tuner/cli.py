"""The ``tuner`` command. Each subcommand lives in ``tuner/commands/<name>.py`` and exposes
``register(subparsers)``; errors the user can act on print as one line with a non-zero exit."""

from __future__ import annotations

import argparse
import importlib
import sys

from model.errors import ModelInputError, SimulationError

from .errors import UserError

COMMANDS = ("simulate", "demo", "inspect", "fit", "batch", "sweep", "modes", "judder", "bench")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tuner",
        description="Top Fuel clutch tuner: simulate the driveline, inspect logged runs, fit "
                    "parameters to logs, and search clutch setups.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"tuner.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"tuner.commands.{name}":
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ModelInputError, UserError) as exc:
        print(f"tuner {args.command}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", 2)
    except SimulationError as exc:
        print(f"tuner {args.command}: simulation failed: {exc}", file=sys.stderr)
        return 3
    except BrokenPipeError:  # output piped into head and closed: not an error
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"tuner {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
