"""ASAM MDF4 logs through asammdf (optional: ``pip install 'topfuel-clutch-tuner[mdf]'``).
Each channel has its own time stamps; they are merged onto their union, NaN between samples.

A corrupt file can crash the Python process inside asammdf's compiled code (a segfault, an
abort), so the file is read in a child process (``python -m tuner.runs.mdf_child FILE OUT``)
that hands back the columns; a crash, a hang or a child's error becomes one line naming the
file. ``IN_CHILD = False`` reads in this process (tests with a stand-in asammdf)."""

from __future__ import annotations

import importlib.util
import os
import pickle
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .errors import RunFileError
from .raw import RawLog

INSTALL_HINT = "reading MDF4 needs asammdf: pip install 'topfuel-clutch-tuner[mdf]'"
IN_CHILD = True
CHILD_TIMEOUT_S = 120.0


def read_mdf(path: str, time_column: str | None = None) -> RawLog:
    """The log's channels on the union of their time stamps (read in a child process)."""
    if not IN_CHILD:
        return read_mdf_here(path)
    if importlib.util.find_spec("asammdf") is None:
        raise RunFileError(path, INSTALL_HINT)
    fd, out = tempfile.mkstemp(prefix="tuner-mdf-", suffix=".pickle")
    os.close(fd)
    try:
        try:
            child = subprocess.run(child_argv(str(path), out), capture_output=True, text=True,
                                   timeout=CHILD_TIMEOUT_S, stdin=subprocess.DEVNULL,
                                   env=_child_env())
        except subprocess.TimeoutExpired:
            raise RunFileError(path, f"cannot read as MDF: the reader did not finish in "
                               f"{CHILD_TIMEOUT_S:.0f} s (a corrupt file?)") from None
        if child.returncode != 0 or os.path.getsize(out) == 0:
            raise RunFileError(path, f"cannot read as MDF: {_death(child)}")
        with open(out, "rb") as fh:
            kind, value = pickle.load(fh)  # our own child wrote it, just now
    finally:
        os.unlink(out)
    if kind == "error":
        raise RunFileError(path, value["reason"], line=value["line"], channel=value["channel"],
                           where=value["where"])
    value.file = path
    return value


def child_argv(path: str, out: str) -> list[str]:
    """The child's command line (a test swaps it for one that crashes)."""
    return [sys.executable, "-m", "tuner.runs.mdf_child", path, out]


def _child_env() -> dict[str, str]:
    """This environment, with the folder holding ``tuner`` first on the child's path."""
    here = str(Path(__file__).resolve().parents[2])
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": here + (os.pathsep + path if path else "")}


def _death(child: subprocess.CompletedProcess) -> str:
    """Why the child ended without a result, in a few words."""
    if child.returncode < 0:
        try:
            name = signal.Signals(-child.returncode).name
        except ValueError:
            name = f"signal {-child.returncode}"
        return f"the reader crashed ({name}; a corrupt file?)"
    lines = [ln for ln in (child.stderr or "").strip().splitlines() if ln.strip()]
    return f"the reader failed (exit {child.returncode}" + (f": {lines[-1][:200]})" if lines
                                                           else ")")


def _child_main(path: str, out: str) -> int:
    """Read ``path`` here and pickle ("ok", RawLog) or ("error", fields) into ``out``."""
    try:
        result = ("ok", read_mdf_here(path))
    except RunFileError as exc:
        result = ("error", {"reason": exc.reason, "line": exc.line, "channel": exc.channel,
                            "where": exc.where})
    except Exception as exc:  # a corrupt file that got past asammdf's own checks
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        result = ("error", {"reason": f"cannot read as MDF: {first[:200]}", "line": None,
                            "channel": None, "where": "line"})
    with open(out, "wb") as fh:
        pickle.dump(result, fh)
    return 0


def read_mdf_here(path: str) -> RawLog:
    """Read in this process (what the child does)."""
    try:
        from asammdf import MDF
    except ImportError:
        raise RunFileError(path, INSTALL_HINT) from None
    try:
        mdf = MDF(path)
        sigs = list(mdf.iter_channels())
    except Exception as exc:  # asammdf raises many types for a bad file
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise RunFileError(path, f"cannot read as MDF: {first[:200]}") from None
    signals = {}
    units: dict[str, str] = {}
    for sig in sigs:
        if sig.name in signals or sig.name.lower() in ("time", "t"):
            continue
        t = np.asarray(sig.timestamps, float)
        d = np.diff(t)
        if len(d) and (not np.all(np.isfinite(t)) or np.any(d <= 0)):
            k = int(np.argmax(~np.isfinite(t[1:]) | (d <= 0))) + 1
            raise RunFileError(path, f"time goes backwards or repeats ({t[k]:.3f} s after "
                               f"{t[k - 1]:.3f} s)", line=k + 1, channel=sig.name,
                               where="sample")
        signals[sig.name] = (t, np.asarray(sig.samples, float))
        if sig.unit:
            units[sig.name] = sig.unit
    if not signals:
        raise RunFileError(path, "no channels")
    time = np.unique(np.concatenate([t for t, _ in signals.values()]))
    cols = {}
    for name, (t, v) in signals.items():
        col = np.full(len(time), np.nan)
        col[np.searchsorted(time, t)] = v
        cols[name] = col
    return RawLog(file=path, time=time, time_column="time", columns=cols,
                  lines=np.arange(1, len(time) + 1), units=units, time_unit="s",
                  where="sample", fmt="mdf")
