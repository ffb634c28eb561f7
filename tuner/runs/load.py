"""``load_run``: any supported run file to a checked ``Run``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from . import align
from .channel_map import ChannelMap, plan, read_channel_map, time_unit
from .channels import CHANNELS
from .checks import check_driveshaft_scale, check_rates, check_required, check_time, convert
from .csv_log import read_csv
from .errors import RunFileError
from .mdf_log import read_mdf
from .parquet_log import read_parquet
from .run import Run
from .sidecar import Sidecar, read_sidecar
from .timeslip import is_timeslip, read_timeslip

READERS = {"csv": read_csv, "parquet": read_parquet, "mdf": read_mdf}


def detect_format(path: Path) -> str:
    """"timeslip", "csv", "parquet" or "mdf", from the name and, for CSV, the header."""
    name = path.name.lower()
    if name.endswith((".parquet", ".pq")):
        return "parquet"
    if name.endswith((".mf4", ".mdf")):
        return "mdf"
    if name.endswith((".csv", ".txt")):
        try:
            with open(path, encoding="utf-8-sig", errors="replace") as fh:
                for line in fh:
                    if line.strip() and not line.lstrip().startswith("#"):
                        return "timeslip" if is_timeslip(line) else "csv"
        except OSError as exc:
            raise RunFileError(str(path), f"cannot read: {exc.strerror}") from None
        return "csv"
    raise RunFileError(str(path), "unknown run file type (expected .csv, .parquet or .mf4)")


def _stem(path: Path) -> str:
    name = path.name
    for suffix in (".timeslip.csv", ".csv", ".txt", ".parquet", ".pq", ".mf4", ".mdf"):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def load_run(path: str | os.PathLike, channel_map: str | os.PathLike | ChannelMap | None = None
             ) -> Run:
    """Read, check, convert to SI and align one run file (and its sidecar ``<name>.toml``)."""
    p = Path(path)
    src = str(path)
    if not p.is_file():
        raise RunFileError(src, "no such file")
    side = read_sidecar(p)
    fmt = detect_format(p)
    prov = {"file": src, "format": fmt, "synthetic": side.doc.get("synthetic"),
            "source": side.doc.get("source"), "notes": side.doc.get("notes"),
            "sidecar": side.file}
    name = side.doc.get("name") or _stem(p)
    if fmt == "timeslip":
        slip = read_timeslip(src)
        t_last = max(v for k, v in slip.items() if k.startswith("et_"))
        return Run(name, pd.DataFrame({"time_s": np.zeros(0)}), {}, (0.0, t_last),
                   side.setup, side.track, slip, prov, [])
    cmap = _channel_map(channel_map, side)
    prov["channel_map"] = cmap.file if cmap else None
    raw = READERS[fmt](src, cmap.time_column if cmap else None)
    plans = plan(raw, cmap)
    t, keep = check_time(raw, time_unit(raw, cmap).to_si)
    check_required(raw, plans)
    data = convert(raw, plans, keep)
    t, lines = t[keep], raw.lines[keep]
    column = {pl.channel: pl.column for pl in plans}
    hit, how = _hit(src, t, data, side, column["driveshaft_speed_rad_s"])
    if how == "the log starts after the hit":
        raw.warnings.append(f"{src}: the log starts after the hit: t = 0 is its first sample")
    ta = t - hit
    window, why = _window(raw, ta, data, side)
    rates = check_rates(raw, plans, ta, data, lines, window)
    check_driveshaft_scale(raw, plans, ta, data, window)
    cols = {"time_s": ta}
    cols.update({c: data[c] for c in CHANNELS if c in data})
    prov.update({"hit_logger_time_s": hit, "hit_from": how, "window_from": why,
                 "columns": column,
                 "units": {pl.channel: pl.unit.name for pl in plans}})
    return Run(name, pd.DataFrame(cols), rates, window, side.setup, side.track, None, prov,
               raw.warnings)


def _channel_map(arg, side: Sidecar) -> ChannelMap | None:
    if isinstance(arg, ChannelMap):
        return arg
    if arg is not None:
        return read_channel_map(arg)
    p = side.channel_map_path()
    if p is None:
        return None
    if not p.is_file():
        raise RunFileError(side.file, f"channel_map {str(p)!r} not found")
    return read_channel_map(p)


def _hit(src: str, t: np.ndarray, data: dict, side: Sidecar, ds_column: str
         ) -> tuple[float, str]:
    hit = side.number("hit_s")
    if hit is not None:
        if not t[0] <= hit <= t[-1]:
            raise RunFileError(side.file, f"hit_s = {hit:g} s is outside the log "
                               f"({t[0]:.3f} to {t[-1]:.3f} s)")
        return hit, "hit_s in the sidecar"
    if "marker" in data:
        m = align.hit_from_marker(t, data["marker"])
        if m is not None:
            return m, "marker channel"
    h, how = align.hit_from_driveshaft(t, data["driveshaft_speed_rad_s"])
    if h is None:
        raise RunFileError(src, f"no driveshaft motion above {align.MOTION_RAD_S:g} rad/s: "
                           "cannot find the hit (give hit_s in the sidecar)",
                           channel=ds_column)
    if how == "first driveshaft motion" and "engine_speed_rad_s" in data:
        e = align.hit_from_engine_surge(t, data["engine_speed_rad_s"], h,
                                        align.sure_motion_s(t, data["driveshaft_speed_rad_s"]))
        if e is not None:
            return e, f"engine surge ({1e3 * (e - h):+.1f} ms from the first driveshaft motion)"
    return h, how


def _window(raw, ta: np.ndarray, data: dict, side: Sidecar) -> tuple[tuple[float, float], str]:
    t1, why = float(ta[-1]), "end of the log"
    until = side.number("until_s")
    lift = align.lift_from_throttle(ta, data["throttle"]) if "throttle" in data else None
    if until is not None and until < t1:
        t1, why = until, "until_s in the sidecar"
    if lift is not None and lift < t1:
        t1, why = lift, "driver lift in throttle"
    if lift is None and until is None:
        raw.warnings.append(f"{raw.file}: no lift seen in throttle and no until_s in a "
                            "sidecar: the window runs to the end of the log")
    if t1 < align.MIN_WINDOW_S:
        raise RunFileError(raw.file, f"the valid window ends {t1:.3f} s after the hit (the "
                           f"log ends at {ta[-1]:.3f} s): file truncated?")
    return (0.0, t1), why


def load_runs(paths: list[str], channel_map: str | None = None) -> list[Run]:
    """Several run files; a file that is missing or unreadable is one ``UserError`` line."""
    if channel_map and not Path(channel_map).is_file():
        raise UserError(f"--channel-map {channel_map}: no such file")
    runs = []
    for path in paths:
        if not Path(path).is_file():
            raise UserError(f"{path}: no such run file")
        try:
            runs.append(load_run(path, channel_map))
        except UserError:
            raise
        except Exception as exc:  # a corrupt file the loader did not classify
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise UserError(f"{path}: cannot read the run: {msg}") from None
    return runs
