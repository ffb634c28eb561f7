"""Every output path is checked before the work: a folder that cannot be written gives one
line naming the path and exit 2, at once, with nothing written. The unwritable folders work
for root too (root ignores chmod): a path under a regular file, and /proc."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REF01 = ROOT / "datasets" / "runs" / "ref01_santa_pod_baseline.csv"
STUDY = ROOT / "studies" / "demo.toml"
JOB = ROOT / "studies" / "reference_weekend.batch.toml"
MAX_S = 30.0  # no output is the test of "before the work"; this bound only catches a
#              refusal after a whole fit or sweep (tens of seconds on a loaded 2-core CI)


def tuner(*args: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "tuner.cli", *args], capture_output=True,
                       text=True, timeout=120, cwd=ROOT)
    return r, time.perf_counter() - t0


@pytest.fixture
def blocked(tmp_path) -> dict[str, Path]:
    """Two folders nobody can write into: one under a regular file, /proc."""
    afile = tmp_path / "afile"
    afile.write_text("a regular file\n")
    return {"under_file": afile, "proc": Path("/proc")}


CASES = {
    "simulate --out": lambda d: ["simulate", "--out", str(d / "run.parquet")],
    "simulate --plot": lambda d: ["simulate", "--plot", str(d / "run.png")],
    "fit --out": lambda d: ["fit", str(REF01), "--out", str(d / "fitted.toml")],
    "fit --report": lambda d: ["fit", str(REF01), "--report", str(d / "report")],
    "sweep --output": lambda d: ["sweep", str(STUDY), "--trials", "2",
                                 "--output", str(d / "sweep")],
    "sweep --storage": lambda d: ["sweep", str(STUDY), "--trials", "2",
                                  "--storage", str(d / "journal.log")],
    "batch --output": lambda d: ["batch", str(JOB), "--workers", "1",
                                 "--output", str(d / "batch")],
}


@pytest.mark.skipif(not REF01.is_file(), reason="reference runs not generated")
@pytest.mark.parametrize("where", ["under_file", "proc"])
@pytest.mark.parametrize("case", list(CASES))
def test_unwritable_output_is_refused_before_the_work(case, where, blocked):
    folder = blocked[where]
    r, wall_s = tuner(*CASES[case](folder))
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert str(folder) in lines[0], lines[0]
    assert "not writable" in lines[0] or "not a folder" in lines[0], lines[0]
    assert r.stdout == "", r.stdout[-2000:]  # no fit progress, no sweep table: no work
    assert wall_s < MAX_S, f"refused only after {wall_s:.1f} s"
    if where == "under_file":
        assert folder.read_text() == "a regular file\n"


def test_an_output_that_is_a_folder_is_refused(tmp_path):
    (tmp_path / "run.csv").mkdir()
    r, _ = tuner("simulate", "--out", str(tmp_path / "run.csv"))
    assert r.returncode == 2 and "is a folder" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
