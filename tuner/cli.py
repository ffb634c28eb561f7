"""The ``tuner`` command. Each subcommand lives in ``tuner/commands/<name>.py`` and exposes
``register(subparsers)``; errors the user can act on print as one line with a non-zero exit."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys


def _interrupted_while_loading(signum, frame) -> None:  # noqa: ANN001
    """Ctrl-C before the command runs (numpy, CasADi and optuna load for a second or two, and
    a library can swallow a KeyboardInterrupt raised inside its import): nothing to keep."""
    os.write(2, b"tuner: interrupted\n")
    os._exit(130)


# only in the tuner process itself (not in a notebook or a test that imports this module)
if os.path.basename(sys.argv[0]) in ("tuner", "cli.py") and \
        signal.getsignal(signal.SIGINT) is signal.default_int_handler:
    signal.signal(signal.SIGINT, _interrupted_while_loading)  # main() installs the real one

# One BLAS thread unless the user says otherwise, set before numpy and CasADi load theirs:
# the fits are CVODES and small dense blocks, faster on one thread (ref01: 85.8 s against
# 101.5 s), and a fit rounds the same in `tuner fit` as in every batch worker, so both give
# the same car (multithreaded BLAS rounds differently and can end a fit in another basin)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from model.errors import ModelInputError, SimulationError  # noqa: E402

from . import interrupt  # noqa: E402
from .errors import UserError  # noqa: E402
from .memory import keep_freed_memory  # noqa: E402
from .units import add_units_option  # noqa: E402

COMMANDS = ("simulate", "demo", "inspect", "fit", "batch", "sweep", "compare", "modes", "judder",
            "bench")


def _named_command(argv: list[str] | None) -> str | None:
    """The subcommand named on the command line (the first word that is one), or None."""
    words = sys.argv[1:] if argv is None else argv
    return next((w for w in words if w in COMMANDS), None)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only``, that subcommand's alone (the others' modules and what they
    import, optuna, matplotlib, scipy, are not loaded: a warm ``tuner simulate`` is mostly
    imports)."""
    parser = argparse.ArgumentParser(
        prog="tuner",
        description="Top Fuel clutch tuner: simulate the driveline, inspect logged runs, fit "
                    "parameters to logs, and search clutch setups.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in (only,) if only else COMMANDS:
        try:
            mod = importlib.import_module(f"tuner.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"tuner.commands.{name}":
                continue
            raise
        mod.register(sub)
    add_units_option(parser)  # tuner --units si CMD, or tuner CMD --units si
    for command_parser in sub.choices.values():
        add_units_option(command_parser, per_command=True)
    return parser


def main(argv: list[str] | None = None) -> int:
    with interrupt.handling():  # Ctrl-C: CasADi must not swallow it (tuner/interrupt.py)
        code = _main(argv)
    if code == interrupt.EXIT_CODE and argv is None:  # the command line, interrupted: go now
        for stream in (sys.stdout, sys.stderr):  # (freeing the solvers' graphs at exit
            try:                                 # takes another 0.5 s)
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)
    return code


def _main(argv: list[str] | None) -> int:
    parser = build_parser(_named_command(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        try:
            keep_freed_memory()  # a fit faults its pages in again at every reuse (memory.py)
            interrupt.check()  # pressed while the command loaded
            return int(args.func(args) or 0)
        except Exception as exc:
            interrupt.reraise_if_interrupted(exc)  # a failure the interrupt caused
            raise
    except (ModelInputError, UserError) as exc:
        print(f"tuner {args.command}: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", 2)
    except SimulationError as exc:
        print(f"tuner {args.command}: simulation failed: {exc}", file=sys.stderr)
        return 3
    except BrokenPipeError:  # output piped into head and closed: not an error
        sys.stderr.close()
        return 0
    except OSError as exc:  # the file system said no (permissions, full disk, a folder)
        print(f"tuner {args.command}: error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # one line: what was kept, how to go on
        print(f"tuner {args.command}: interrupted" + (f"; {exc}" if str(exc) else ""),
              file=sys.stderr)
        return interrupt.EXIT_CODE


def os_error_line(exc: OSError) -> str:
    """One line for a file-system error: the path and what the system said."""
    what = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        where = f"{exc.filename} -> {exc.filename2}" if exc.filename2 else f"{exc.filename}"
        return f"{where}: {what}"
    return what


if __name__ == "__main__":
    sys.exit(main())
