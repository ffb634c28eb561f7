"""The ``tuner`` command. Each subcommand lives in ``tuner/commands/<name>.py`` and exposes
``register(subparsers)``; errors the user can act on print as one line with a non-zero exit."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# One BLAS thread unless the user says otherwise, set before numpy and CasADi load theirs:
# the fits are CVODES and small dense blocks, faster on one thread (ref01: 85.8 s against
# 101.5 s), and a fit rounds the same in `tuner fit` as in every batch worker, so both give
# the same car (multithreaded BLAS rounds differently and can end a fit in another basin)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from model.errors import ModelInputError, SimulationError  # noqa: E402

from .errors import UserError  # noqa: E402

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
