"""Writing results atomically: a temporary file beside the target, then a rename."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import UserError

if TYPE_CHECKING:
    import pandas as pd


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Call ``write(tmp_path)`` then rename onto ``path``; nothing is left on failure."""
    path = Path(path)
    if not path.parent.exists():
        raise UserError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes it private
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_table(df: pd.DataFrame, path: str | os.PathLike,
                units: dict[str, str] | None = None) -> Path:
    """CSV or Parquet by the file's suffix. With ``units`` ({column: unit}, e.g. from
    ``tuner.units.column_units``): a units row under the CSV header, or a ``unit`` entry in
    each Parquet field's metadata (the layouts ``tuner.runs`` reads back)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        if units is None:
            return atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))
        return atomic_write(path, lambda tmp: _csv_with_units(df, units, tmp))
    if suffix == ".parquet":
        if units is None:
            return atomic_write(path, lambda tmp: df.to_parquet(tmp, index=False))
        return atomic_write(path, lambda tmp: _parquet_with_units(df, units, tmp))
    raise UserError(f"{path}: unknown table format {suffix!r} (use .csv or .parquet)")


def _csv_with_units(df: pd.DataFrame, units: dict[str, str], path: str) -> None:
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([str(c) for c in df.columns])
        w.writerow([units.get(str(c), "") for c in df.columns])
        df.to_csv(fh, index=False, header=False)


def _parquet_with_units(df: pd.DataFrame, units: dict[str, str], path: str) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    fields = [f.with_metadata({**(f.metadata or {}), b"unit": units[f.name].encode()})
              if units.get(f.name) else f for f in table.schema]
    pq.write_table(table.cast(pa.schema(fields, metadata=table.schema.metadata)), path)


def json_safe(x):
    """NaN and infinities as null, tuples as lists, recursively: strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


def dumps(obj) -> str:
    """One line of strict JSON (the --json output of every command)."""
    return json.dumps(json_safe(obj), default=str)


def write_json(obj, path: str | os.PathLike) -> Path:
    text = json.dumps(json_safe(obj), indent=1, default=str)
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def _probe_folder(folder: Path, path: Path) -> None:
    """Create and remove a temporary file in ``folder``: the only test root cannot fool."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tuner-probe.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        where = "folder is" if folder == path else f"folder {folder} is"
        raise UserError(f"{path}: {where} not writable ({exc.strerror or exc})") from None


def check_folder(folder: str | os.PathLike) -> Path:
    """Before the work starts: ``folder`` is a writable directory, or can be created.

    Nothing is created: a missing folder is checked at its nearest existing parent.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{folder}: is a file, not a folder")
    up = folder
    while not up.exists() and up != up.parent:
        up = up.parent
    if not up.is_dir():
        raise UserError(f"{folder}: {up} is a file, not a folder")
    _probe_folder(up, folder)
    return folder


def check_writable(path: str | os.PathLike, suffixes: tuple[str, ...] | None = None,
                   what: str = "files") -> Path:
    """Before the work starts: ``path`` can be written (one line naming it if not).

    The suffix is one of ``suffixes`` (if given), the folder exists and a file can be
    created in it (probed, so it holds for root and read-only mounts too), and the path
    is not a folder nor a read-only file.
    """
    path = Path(path)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise UserError(f"{path}: {what} are written as {', '.join(suffixes)}")
    if path.is_dir():
        raise UserError(f"{path}: is a folder, not a file")
    folder = path.parent
    for up in (folder, *folder.parents):
        if up.exists() and not up.is_dir():
            raise UserError(f"{path}: {up} is a file, not a folder")
        if up.exists():
            break
    if not folder.exists():
        raise UserError(f"{path}: folder {folder} does not exist")
    _probe_folder(folder, path)
    if path.exists() and not path.is_file():  # a device or a pipe: the rename would replace it
        raise UserError(f"{path}: is not a regular file")
    if path.exists():
        try:
            with open(path, "ab"):
                pass
        except OSError as exc:
            raise UserError(f"{path}: the file exists and is not writable "
                            f"({exc.strerror or exc})") from None
    return path


FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
TABLE_SUFFIXES = (".csv", ".parquet")


def save_figure(fig, path: str | os.PathLike, dpi: int = 120) -> Path:
    """Atomically, in the format of the suffix; the figure is closed after."""
    import matplotlib.pyplot as plt

    check_writable(path, FIGURE_SUFFIXES, "plots")
    fmt = Path(path).suffix.lower()[1:]
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, bbox_inches="tight",
                                                         format=fmt))
    except OSError as exc:
        raise UserError(f"{path}: cannot write the plot: {exc.strerror}") from None
    finally:
        plt.close(fig)
