"""``tuner sweep`` and ``tuner demo`` end to end with the real model (small budgets)."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import optuna
import pytest

import model
from tuner.search.objective import feasible

ROOT = Path(__file__).resolve().parents[2]
STUDY = """
[study]
name = "{name}"
[conditions]
track = "reading_2021"
grip_factor = 0.95
[conditions.air]
temperature_K = 295.37
pressure_Pa = 102302.0
relative_humidity = 0.67
[objective]
{objective}
[limits]
peak_tyre_slip_max = 0.12
peak_clutch_temp_K_max = 1450.0
engine_rpm_min = 5800.0
engine_rpm_max = 9200.0
[space]
primary_added_mass_g = {{ low = 8.0, high = 18.0, step = 0.5 }}
timer_first_ms = {{ low = 250, high = 550, step = 10 }}
jet_diameter_mm = {{ choices = [0.20, 0.22, 0.25, 0.28, 0.30], timers = [1, 2] }}
[sampler]
kind = "{sampler}"
seed = 3
n_startup_trials = 6
[budget]
trials = {trials}
"""


def write_study(tmp_path: Path, name: str = "cli", trials: int = 14, objective: str = "",
                sampler: str = "tpe") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(STUDY.format(name=name, trials=trials, objective=objective, sampler=sampler))
    return p


def tuner(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tuner.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def journal_study(out: Path, name: str) -> optuna.Study:
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(out / "journal.log")))
    return optuna.load_study(study_name=name, storage=storage)


def test_sweep_json_best_setup_reloads_and_reproduces(tmp_path):
    out = tmp_path / "out"
    r = tuner("sweep", str(write_study(tmp_path)), "--json", "--output", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert {"best", "top", "n_trials", "n_feasible", "wall_s"} <= set(doc)
    assert doc["n_trials"] == 14 and 1 <= doc["n_feasible"] <= 14
    best = doc["best"]
    assert all(v >= 0 for v in best["margins"].values()), best["margins"]
    assert set(best["margins"]) >= {"peak_tyre_slip_max", "engine_rpm_min", "engine_rpm_max"}
    assert [e["values"][0] for e in doc["top"]] == sorted(e["values"][0] for e in doc["top"])
    for f in ("best_setup.toml", "history.png", "pareto.png", "summary.json"):
        assert (out / f).stat().st_size > 0, f
    ps = model.ParameterSet.load(setup=out / "best_setup.toml", track="reading_2021")
    ps = ps.set("track.grip_factor", 0.95)
    ps = model.ParameterSet.from_docs(ps.car, ps.setup, dict(ps.track, air={
        "temperature_K": 295.37, "pressure_Pa": 102302.0, "relative_humidity": 0.67}))
    et = model.simulate(ps).metrics()["et_1000ft_s"]
    assert et == pytest.approx(best["values"][0], abs=1e-6)
    # the recommended setup never violates a limit: every feasible flag agrees
    st = journal_study(out, "cli")
    assert feasible(st.trials[best["trial"]])


def test_rerun_resumes_up_to_the_new_total(tmp_path):
    study, out = write_study(tmp_path, "resume", trials=6), tmp_path / "out"
    assert tuner("sweep", str(study), "--json", "--output", str(out)).returncode == 0
    r = tuner("sweep", str(study), "--json", "--output", str(out), "--trials", "9")
    doc = json.loads(r.stdout)
    assert doc["n_trials"] == 9 and doc["n_new_trials"] == 3
    r = tuner("sweep", str(study), "--json", "--output", str(out), "--trials", "9")
    assert json.loads(r.stdout)["n_new_trials"] == 0


def test_two_workers_share_one_journal(tmp_path):
    out = tmp_path / "out"
    r = tuner("sweep", str(write_study(tmp_path, "two", trials=16)), "--workers", "2",
              "--json", "--output", str(out))
    assert r.returncode == 0, r.stderr
    st = journal_study(out, "two")
    numbers = [t.number for t in st.trials]
    assert sorted(numbers) == list(range(16))
    workers = Counter(t.user_attrs["worker"] for t in st.trials)
    assert len(workers) == 2 and min(workers.values()) >= 6, workers


def test_multi_objective_time_against_wear(tmp_path):
    out = tmp_path / "out"
    study = write_study(tmp_path, "pareto", trials=12, objective='second = "wear_mm"')
    r = tuner("sweep", str(study), "--output", str(out))
    assert r.returncode == 0, r.stderr
    assert "Pareto front" in r.stdout and (out / "pareto.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    front = [e for e in summary["top"] if e["trial"] in summary["pareto"]]
    assert front and all(len(e["values"]) == 2 for e in front)


def test_target_increment(tmp_path):
    out = tmp_path / "out"
    study = write_study(tmp_path, "target", trials=10,
                        objective='metric = "et_60ft_s"\ntarget_s = 0.90')
    doc = json.loads(tuner("sweep", str(study), "--json", "--output", str(out)).stdout)
    best = doc["best"]
    assert best["values"][0] == pytest.approx(abs(best["increments_s"]["et_60ft_s"] - 0.90))


def test_bad_storage_url_is_one_line(tmp_path):
    r = tuner("sweep", str(write_study(tmp_path)), "--storage",
              "postgresql://nobody:secret@127.0.0.1:1/none", "--output", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "secret" not in r.stderr, r.stderr


def test_demo_prints_recommendation_against_default(tmp_path):
    r = tuner("demo", "--output", str(tmp_path / "demo"))  # the demo budget (48 trials)
    assert r.returncode == 0, r.stderr
    assert "recommended changes" in r.stdout and "timeslip" in r.stdout, r.stdout
    assert "1000ft (s)" in r.stdout and "1320ft" not in r.stdout  # the race distance
    model.ParameterSet.load(setup=tmp_path / "demo" / "best_setup.toml")
