"""Study identity: a changed study or car is refused (exit 2, naming the keys), ``--fresh``
starts a new study beside the old one, and the summary counts what the storage holds.

Trials use a stand-in evaluation (no simulation), so these run in seconds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from model import SimulationError
from model.params.io import resolve
from tuner.errors import UserError
from tuner.search import Options, prepare, run
from tuner.search.report import summarize
from tuner.search.runner import open_study

ROOT = Path(__file__).resolve().parents[2]
STUDY = """
[study]
name = "ident"
[car]
car = "{car}"
[conditions]
distance_ft = 1000.0
grip_factor = {grip}
[limits]
peak_tyre_slip_max = 0.12
[space]
primary_added_mass_g = {{ low = 8.0, high = 18.0, step = 0.5 }}
[sampler]
kind = "random"
seed = 11
[budget]
trials = {trials}
"""


def category(g: float) -> str:
    """What the stand-in evaluation makes of a primary counterweight (grams)."""
    return "no_finish" if g >= 16.5 else "infeasible" if g >= 13.0 else "feasible"


def fake(ps) -> dict[str, float]:
    g = ps.setup["fingers"]["added_mass_g"][0]
    if category(g) == "no_finish":
        raise SimulationError("the car did not reach 1000 ft within 12 s")
    return {"et_1000ft_s": 3.8 + 0.01 * abs(g - 12.0),
            "peak_tyre_slip": 0.3 if category(g) == "infeasible" else 0.08}


def write(tmp_path: Path, grip: float = 0.95, trials: int = 3, car: str = "") -> Path:
    path = tmp_path / "ident.toml"
    path.write_text(STUDY.format(grip=grip, trials=trials, car=car or "lex_joon_top_fuel"))
    return path


def sweep_api(path: Path, out: Path, **opts):
    ctx = prepare(path, Options(output=out, progress=False, **opts), evaluate=fake)
    result = run(ctx)
    return ctx, summarize(ctx, open_study(ctx), result.wall_s)


def journal_trials(folder: Path, name: str) -> list[optuna.trial.FrozenTrial]:
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(folder / "journal.log")))
    return optuna.load_study(study_name=name, storage=storage).trials


def test_changed_study_is_refused_naming_the_key_and_nothing_is_written(tmp_path):
    out = tmp_path / "out"
    sweep_api(write(tmp_path), out)
    before = (out / "journal.log").read_bytes()
    study = write(tmp_path, grip=0.6)
    r = subprocess.run([sys.executable, "-m", "tuner.cli", "sweep", str(study), "--output",
                        str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "conditions.grip_factor 0.95 -> 0.6" in lines[0] and "--fresh" in lines[0], lines
    assert "track.grip_factor" not in lines[0]  # told once, as the study file says it
    assert (out / "journal.log").read_bytes() == before


def test_changed_car_file_is_refused_naming_the_parameter(tmp_path):
    car = tmp_path / "car.toml"
    text = resolve("car", "lex_joon_top_fuel").read_text()
    car.write_text(text)
    path = write(tmp_path, car=str(car))
    sweep_api(path, tmp_path / "out")
    car.write_text(text.replace("cg_height_m = 0.30", "cg_height_m = 0.32"))
    with pytest.raises(UserError, match=r"car\.vehicle\.cg_height_m 0\.3 -> 0\.32"):
        prepare(path, Options(output=tmp_path / "out", progress=False), evaluate=fake)


def test_fresh_starts_a_new_study_beside_the_old_one(tmp_path):
    out = tmp_path / "out"
    ctx1, _ = sweep_api(write(tmp_path), out)
    old = [(t.number, t.params, t.values) for t in journal_trials(out, "ident")]
    assert ctx1.name == "ident" and len(old) == 3
    changed = write(tmp_path, grip=0.6, trials=2)
    ctx2, summary = sweep_api(changed, out, fresh=True)
    assert (ctx2.name, ctx2.output, summary["study_version"]) == ("ident.v2", out / "v2", 2)
    assert summary["n_trials"] == 2 and summary["conditions"]["grip_factor"] == 0.6
    assert [(t.number, t.params, t.values) for t in journal_trials(out, "ident")] == old
    assert len(journal_trials(out / "v2", "ident.v2")) == 2
    assert any("ident.v2" in n for n in ctx2.notes)
    # rerun without --fresh: each file resumes its own version, never the other
    assert prepare(changed, Options(output=out), evaluate=fake).name == "ident.v2"
    assert prepare(write(tmp_path), Options(output=out), evaluate=fake).name == "ident"


def test_shared_rdb_storage_keeps_versions_by_study_name(tmp_path):
    url = f"sqlite:///{tmp_path / 'trials.db'}"
    out = tmp_path / "out"
    sweep_api(write(tmp_path), out, storage=url)
    changed = write(tmp_path, grip=0.6, trials=2)
    with pytest.raises(UserError, match=r"conditions\.grip_factor 0\.95 -> 0\.6"):
        prepare(changed, Options(output=out, storage=url), evaluate=fake)
    ctx, summary = sweep_api(changed, out, storage=url, fresh=True)
    storage = optuna.storages.RDBStorage(url)
    names = {s.study_name: s.n_trials for s in optuna.get_all_study_summaries(storage)}
    assert names == {"ident": 3, "ident.v2": 2}
    stored = optuna.load_study(study_name="ident.v2", storage=storage).user_attrs
    assert stored["identity"]["study"]["conditions.grip_factor"] == 0.6
    assert summary["identity_sha256"] == stored["identity_sha256"]


def test_counts_are_read_from_the_storage(tmp_path):
    out = tmp_path / "out"
    ctx, summary = sweep_api(write(tmp_path, trials=12), out)
    st = open_study(ctx)
    st.add_trial(optuna.trial.create_trial(state=TrialState.FAIL))  # e.g. a worker died
    st.add_trial(optuna.trial.create_trial(state=TrialState.PRUNED))
    summary = summarize(ctx, st, 0.0)
    want = {"feasible": 0, "infeasible": 0, "no_finish": 0}
    for t in journal_trials(out, "ident"):
        if t.state == TrialState.COMPLETE:
            want[category(t.params["primary_added_mass_g"])] += 1
    assert min(want.values()) >= 1, want  # the seed gives every kind
    got = {k: summary[f"n_{k}"] for k in want}
    assert got == want
    assert (summary["n_failed"], summary["n_pruned"], summary["n_running"]) == (1, 1, 0)
    assert summary["n_complete"] == sum(want.values()) == 12
    assert summary["n_trials"] == 14
