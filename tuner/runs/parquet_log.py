"""Parquet logs: a time column (``time_s``, or the first column) and one column per channel;
each field's metadata may carry ``unit`` and ``rate_hz``."""

from __future__ import annotations

import numpy as np

from ..output import atomic_write
from .errors import RunFileError
from .raw import RawLog


def read_parquet(path: str, time_column: str | None = None) -> RawLog:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise RunFileError(path, f"cannot read as Parquet: {str(exc).splitlines()[0]}") from None
    names = table.column_names
    if len(names) < 2:
        raise RunFileError(path, "expected a time column and at least one channel")
    tcol = time_column or ("time_s" if "time_s" in names else names[0])
    if tcol not in names:
        raise RunFileError(path, f"no time column {tcol!r}")
    units: dict[str, str] = {}
    rates: dict[str, float] = {}
    cols: dict[str, np.ndarray] = {}
    for fld in table.schema:
        meta = {k.decode(): v.decode() for k, v in (fld.metadata or {}).items()}
        if "unit" in meta:
            units[fld.name] = meta["unit"]
        if "rate_hz" in meta:
            try:
                rates[fld.name] = float(meta["rate_hz"])
            except ValueError:
                raise RunFileError(path, f"rate_hz metadata {meta['rate_hz']!r} is not a "
                                   "number", channel=fld.name) from None
        if not (pa.types.is_floating(fld.type) or pa.types.is_integer(fld.type)):
            raise RunFileError(path, f"column type {fld.type} is not numeric", channel=fld.name)
        arr = table.column(fld.name).to_numpy(zero_copy_only=False).astype(float)
        if fld.name != tcol:
            cols[fld.name] = arr
    time = table.column(tcol).to_numpy(zero_copy_only=False).astype(float)
    if not len(time):
        raise RunFileError(path, "no rows")
    time_unit = units.pop(tcol, None)
    if time_unit is None and tcol.endswith("_s"):
        time_unit = "s"
    return RawLog(file=path, time=time, time_column=tcol, columns=cols,
                  lines=np.arange(1, len(time) + 1), units=units, time_unit=time_unit,
                  where="row", fmt="parquet", rates_hz=rates)


def write_parquet(path: str, time_s: np.ndarray, columns: dict[str, tuple[np.ndarray, str]],
                  rates_hz: dict[str, float] | None = None) -> None:
    """Write a log in the layout ``read_parquet`` reads (units in field metadata),
    atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rates_hz = rates_hz or {}
    fields = [pa.field("time_s", pa.float64(), metadata={"unit": "s"})]
    arrays = [pa.array(np.asarray(time_s, float))]
    for name, (values, unit) in columns.items():
        meta = {"unit": unit}
        if name in rates_hz:
            meta["rate_hz"] = repr(float(rates_hz[name]))
        fields.append(pa.field(name, pa.float64(), metadata=meta))
        arrays.append(pa.array(np.asarray(values, float)))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    atomic_write(path, lambda tmp: pq.write_table(table, tmp))
