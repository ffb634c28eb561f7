"""Truncated and bit-flipped logs of every format (CSV, Parquet, MDF4): ``tuner inspect`` exits
0, or 2 with one line naming the file; never a traceback, never a crash. The MDF4 reader runs
in a child process, so a crash inside asammdf is one line too (tested with a child that
segfaults)."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from tuner.cli import main
from tuner.runs import RunFileError, load_run, mdf_log

RUNS = Path(__file__).resolve().parents[3] / "datasets" / "runs"
BASE = "ref01_santa_pod_baseline"
N = int(os.environ.get("RUNS_FUZZ_FORMAT_N", "20"))  # examples per format (MDF4: 2/5)
pytestmark = pytest.mark.skipif(not (RUNS / f"{BASE}.csv").is_file(),
                                reason="reference runs not generated")


def _write_formats(folder: Path) -> dict[str, bytes]:
    """ref01 as CSV, Parquet and (with asammdf) MDF4: the bytes of each file."""
    src = RUNS / f"{BASE}.csv"
    df = pd.read_csv(src, comment="#", skiprows=[3])
    units = dict(zip(df.columns, pd.read_csv(src, comment="#", nrows=1).iloc[0], strict=True))
    out = {"csv": src.read_bytes()}
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = [pa.field(c, pa.float64(), metadata={"unit": units[c]}) for c in df.columns]
    table = pa.Table.from_arrays([pa.array(df[c].to_numpy(float)) for c in df.columns],
                                 schema=pa.schema(fields))
    pq.write_table(table, folder / "base.parquet")
    out["parquet"] = (folder / "base.parquet").read_bytes()
    try:
        from asammdf import MDF, Signal
    except ImportError:
        return out
    mdf = MDF(version="4.10")
    t = df["Time"].to_numpy(float)
    for c in df.columns[1:]:
        v = df[c].to_numpy(float)
        ok = np.isfinite(v)
        mdf.append([Signal(v[ok], t[ok], name=c, unit=units[c])])
    mdf.save(folder / "base.mf4", overwrite=True)
    out["mf4"] = (folder / "base.mf4").read_bytes()
    return out


@pytest.fixture(scope="module")
def formats(tmp_path_factory) -> tuple[Path, dict[str, bytes]]:
    folder = tmp_path_factory.mktemp("fuzz")
    data = _write_formats(folder)
    for f in (f"{BASE}.toml", "logger.channels.toml"):
        shutil.copy(RUNS / f, folder / f)
    return folder, data


damage = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 1.0)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 7)),
                                        min_size=1, max_size=8)),
)


def _damaged(data: bytes, op) -> bytes:
    if op[0] == "truncate":
        return data[: int(op[1] * len(data))]
    b = bytearray(data)
    for where, bit in op[1]:
        b[min(int(where * len(b)), len(b) - 1)] ^= 1 << bit
    return bytes(b)


def _inspect_damaged(fmt: str, op, formats, capsys) -> None:
    folder, data = formats
    if fmt not in data:
        pytest.skip("MDF4 needs asammdf")
    path = folder / f"{BASE}.{fmt}"
    path.write_bytes(_damaged(data[fmt], op))
    capsys.readouterr()
    code = main(["inspect", str(path)])
    out, err = capsys.readouterr()
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("tuner inspect: error: "), err
        assert str(path) in lines[0], lines[0]
        event(f"{fmt} refused")
    else:
        assert out.startswith(f"run {BASE}"), out[:200]
        event(f"{fmt} accepted")


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
@settings(max_examples=N, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(op=damage)
def test_damaged_log_is_one_line_or_a_run(fmt, op, formats, capsys):
    _inspect_damaged(fmt, op, formats, capsys)


@settings(max_examples=max(1, 2 * N // 5), deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(op=damage)
def test_damaged_mdf4_is_one_line_or_a_run(op, formats, capsys):
    """Each example starts a reader child (~1 s): fewer examples than the other formats."""
    _inspect_damaged("mf4", op, formats, capsys)


def test_undamaged_formats_read_the_same_run(formats):
    folder, data = formats
    if "mf4" not in data:
        pytest.skip("MDF4 needs asammdf")
    runs = {}
    for fmt, raw in data.items():
        (folder / f"{BASE}.{fmt}").write_bytes(raw)
        runs[fmt] = load_run(folder / f"{BASE}.{fmt}")
    for fmt in ("parquet", "mf4"):
        assert runs[fmt].window == pytest.approx(runs["csv"].window)
        assert runs[fmt].data.engine_speed_rad_s.to_numpy() == pytest.approx(
            runs["csv"].data.engine_speed_rad_s.to_numpy())


@pytest.mark.parametrize("how, fragment", [
    ("os.kill(os.getpid(), signal.SIGSEGV)", "the reader crashed (SIGSEGV"),
    ("os.abort()", "the reader crashed (SIGABRT"),
    ("sys.exit(7)", "the reader failed (exit 7"),
])
def test_a_crashing_mdf_reader_is_one_line(how, fragment, tmp_path, monkeypatch, capsys):
    if mdf_log.importlib.util.find_spec("asammdf") is None:
        pytest.skip("MDF4 needs asammdf")
    code = f"import os, signal, sys; {how}"
    monkeypatch.setattr(mdf_log, "child_argv", lambda path, out: [sys.executable, "-c", code])
    path = tmp_path / "crash.mf4"
    path.write_bytes(b"MDF     4.10")
    with pytest.raises(RunFileError, match=r"crash.mf4: cannot read as MDF: ") as info:
        load_run(path)
    assert fragment in str(info.value) and "\n" not in str(info.value)
    assert main(["inspect", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and fragment in err


def test_a_hanging_mdf_reader_is_stopped(tmp_path, monkeypatch):
    if mdf_log.importlib.util.find_spec("asammdf") is None:
        pytest.skip("MDF4 needs asammdf")
    monkeypatch.setattr(mdf_log, "child_argv",
                        lambda path, out: [sys.executable, "-c", "import time; time.sleep(60)"])
    monkeypatch.setattr(mdf_log, "CHILD_TIMEOUT_S", 0.5)
    (tmp_path / "hang.mf4").write_bytes(b"MDF     4.10")
    with pytest.raises(RunFileError, match=r"hang.mf4: cannot read as MDF: the reader did not"):
        load_run(tmp_path / "hang.mf4")
