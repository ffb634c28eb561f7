"""A command loads only what it uses: ``tuner simulate`` runs without pandas, scipy, optuna or
matplotlib (together about 0.9 s of imports, most of a warm ``tuner simulate`` before)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("pandas", "scipy", "optuna", "matplotlib")
CHILD = """
import importlib, json, sys
from tuner.cli import main
code = main(["simulate", "--json"])
for name in sys.argv[1:]:
    importlib.import_module(name)
print(json.dumps({"code": code, "loaded": [m for m in HEAVY if m in sys.modules]}))
""".replace("HEAVY", repr(HEAVY))


def loaded_after_simulate(*also: str) -> tuple[dict, dict]:
    done = subprocess.run([sys.executable, "-c", CHILD, *also], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    metrics_line, last = done.stdout.strip().splitlines()[-2:]
    return json.loads(metrics_line), json.loads(last)


def test_simulate_loads_none_of_the_heavy_libraries():
    metrics, report = loaded_after_simulate()
    assert report == {"code": 0, "loaded": []}, report
    assert 3.5 < metrics["et_1000ft_s"] < 4.5 and metrics["warnings"] == []


def test_control_an_import_is_seen():
    """The same check after importing the sweep command's module: optuna is named."""
    _, report = loaded_after_simulate("tuner.commands.sweep")
    assert "optuna" in report["loaded"], report
