"""``tuner sweep`` with two workers on a 9-setup space (3 counterweights x 3 preloads), the
real model: no setup simulated twice (a trial holds ``run`` only when it was simulated), the
table lists each setup once, a budget over the space ends saying it is exhausted, and a
resumed sweep simulates none of the first run's setups."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import optuna

ROOT = Path(__file__).resolve().parents[2]
STUDY = """
[study]
name = "nine"
[space]
primary_added_mass_g = { low = 10.0, high = 11.0, step = 0.5 }
preload_half_turns = { low = 2, high = 4 }
[sampler]
seed = 3
n_startup_trials = 3
[budget]
trials = 9
workers = 2
top = 9
"""
NINE = {(g, p) for g in (10.0, 10.5, 11.0) for p in (2, 3, 4)}


def sweep(tmp_path: Path, out: Path, *args: str) -> subprocess.CompletedProcess:
    study = tmp_path / "nine.toml"
    study.write_text(STUDY)
    r = subprocess.run([sys.executable, "-m", "tuner.cli", "sweep", str(study), "--output",
                        str(out), *args], capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return r


def trials_of(out: Path) -> list[optuna.trial.FrozenTrial]:
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(out / "journal.log")))
    return optuna.load_study(study_name="nine", storage=storage).trials


def simulated(trials) -> Counter:
    """How often each setup was simulated."""
    return Counter((t.params["primary_added_mass_g"], t.params["preload_half_turns"])
                   for t in trials if "run" in t.user_attrs)


def table_rows(stdout: str) -> list[tuple[float, int]]:
    """(grams, half-turns) of each row of the top-setups table."""
    lines = stdout.split("top setups", 1)[1].splitlines()[2:]
    rows = []
    for line in lines:
        if not line.strip():
            break
        cells = line.split()
        rows.append((float(cells[-2]), int(cells[-1])))
    return rows


def test_two_workers_simulate_each_of_nine_setups_once(tmp_path):
    out = tmp_path / "out"
    r = sweep(tmp_path, out)
    trials = trials_of(out)
    sims = simulated(trials)
    assert set(sims) == NINE and set(sims.values()) == {1}, sims
    assert len({t.user_attrs["worker"] for t in trials}) == 2
    rows = table_rows(r.stdout)
    assert len(rows) == len(set(rows)) == 9 and set(rows) == NINE, r.stdout
    summary = json.loads((out / "summary.json").read_text())
    top = [(e["params"]["primary_added_mass_g"], e["params"]["preload_half_turns"])
           for e in summary["top"]]
    assert len(top) == len(set(top)) == 9
    assert summary["n_setups"] == 9 and summary["n_complete"] == 9
    assert summary["n_duplicates"] == len(trials) - 9
    assert (out / "best_setup.toml").is_file()


def test_a_budget_over_the_space_ends_cleanly_saying_it_is_exhausted(tmp_path):
    out = tmp_path / "out"
    r = sweep(tmp_path, out, "--trials", "20")
    assert "note: the space is exhausted: all 9 of its setups tried (the budget asked for " \
           "20)" in r.stdout, r.stdout
    sims = simulated(trials_of(out))
    assert set(sims) == NINE and set(sims.values()) == {1}, sims
    doc = json.loads(sweep(tmp_path, out, "--trials", "20", "--json").stdout)
    assert doc["exhausted"] and doc["n_new_trials"] == 0 and doc["n_setups"] == 9
    assert any("exhausted" in n for n in doc["notes"])


def test_a_resumed_sweep_simulates_none_of_the_first_runs_setups(tmp_path):
    out = tmp_path / "out"
    sweep(tmp_path, out, "--trials", "4", "--json")
    first = simulated(trials_of(out))
    assert sum(first.values()) == len(first) == 4, first
    doc = json.loads(sweep(tmp_path, out, "--json").stdout)
    sims = simulated(trials_of(out))
    assert set(sims) == NINE and set(sims.values()) == {1}, sims
    assert doc["n_setups"] == 9
