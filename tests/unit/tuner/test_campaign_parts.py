"""``benchmarks/identify_campaign.py`` in parts: ``--part K/N`` counts K from 0 (1/2 and 2/2
once left the first run out without a word), and ``--merge`` refuses parts that are not one
campaign: a run in two files, parts of other campaigns, a part missing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
SCRIPT = ROOT / "benchmarks" / "identify_campaign.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)


def _part(tmp: Path, name: str, runs: list[str], k: int | None, n: int = 2,
          seed: int = 7) -> str:
    rows = [{"run": r, "success": False, "cost": 1e3, "wall_s": 1.0, "method": "stand-in",
             "launch_left_out": False, "bound_worst_timer_ms": 5.0} for r in runs]
    doc = {"rows": {"product": rows, "peer": []}}
    if k is not None:
        doc["campaign"] = {"n": 4, "seed": seed, "part": [k, n]}
    (tmp / name).write_text(json.dumps(doc))
    return str(tmp / name)


def test_a_part_counts_from_zero():
    out = _run("--part", "3/4", "-n", "2", "--no-peer")  # a part with no run of the campaign
    assert out.returncode == 2 and "no runs" in out.stderr
    for bad in ("2/2", "-1/2", "x"):
        out = _run("--part", bad, "-n", "1", "--no-peer")
        assert out.returncode == 2 and "--part" in out.stderr.splitlines()[-1]
        assert "Traceback" not in out.stderr


def test_merge_refuses_parts_that_are_not_one_campaign(tmp_path):
    a = _part(tmp_path, "a.json", ["camp01", "camp03"], 0)
    twice = _part(tmp_path, "b.json", ["camp03"], 1)
    out = _run("--merge", a, twice)
    assert out.returncode == 1 and "run camp03 is in" in out.stderr
    alone = _run("--merge", a)
    assert alone.returncode == 1 and "part 1/2 missing" in alone.stderr
    other = _part(tmp_path, "c.json", ["camp02"], 1, seed=8)
    out = _run("--merge", a, other)
    assert out.returncode == 1 and "different campaigns" in out.stderr
    short = _part(tmp_path, "e.json", ["camp02"], 1)  # a part stopped after one run
    out = _run("--merge", a, short)
    assert out.returncode == 1 and "holds 1 of its 2 runs" in out.stderr
    (tmp_path / "bad.json").write_text("{not json")
    out = _run("--merge", a, str(tmp_path / "bad.json"))
    assert out.returncode == 1 and "bad.json" in out.stderr and "Traceback" not in out.stderr
    # control: the two parts of one campaign merge, and their four runs are summarised
    b = _part(tmp_path, "d.json", ["camp02", "camp04"], 1)
    out = _run("--merge", a, b)
    assert out.returncode == 0 and "product: {'n': 4," in out.stdout
