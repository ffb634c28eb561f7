"""Faults: a worker killed with SIGKILL mid-sweep, then the sweep rerun. No completed trial is
lost, none is duplicated, the killed trial is marked failed and the cap still holds."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
from optuna.trial import TrialState

ROOT = Path(__file__).resolve().parents[2]
TOTAL = 36
STUDY = f"""
[study]
name = "faults"
[limits]
peak_tyre_slip_max = 0.12
[space]
primary_added_mass_g = {{ low = 8.0, high = 18.0, step = 0.5 }}
secondary_added_mass_g = {{ low = 4.0, high = 12.0, step = 0.5 }}
timer_first_ms = {{ low = 250, high = 550, step = 10 }}
[sampler]
seed = 11
[budget]
trials = {TOTAL}
"""


def snapshot(journal: Path) -> dict[int, tuple]:
    """Completed trials by number: (params, values, worker)."""
    if not journal.exists():
        return {}
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal)))
    try:
        st = optuna.load_study(study_name="faults", storage=storage)
    except KeyError:
        return {}
    return {t.number: (t.params, t.values, t.user_attrs.get("worker"))
            for t in st.get_trials(states=(TrialState.COMPLETE,))}


def all_trials(journal: Path) -> list[optuna.trial.FrozenTrial]:
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal)))
    return optuna.load_study(study_name="faults", storage=storage).trials


def start(study: Path, out: Path, workers: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tuner.cli", "sweep", str(study), "--json",
                             "--workers", str(workers), "--output", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(journal: Path, predicate, timeout_s: float = 120.0) -> dict[int, tuple]:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        snap = snapshot(journal)
        if predicate(snap):
            return snap
        time.sleep(0.05)
    raise AssertionError("the sweep did not get far enough in time")


def check_resumed(journal: Path, before: dict[int, tuple]) -> list[optuna.trial.FrozenTrial]:
    trials = all_trials(journal)
    numbers = [t.number for t in trials]
    assert sorted(numbers) == list(range(len(trials))), "trial numbers duplicated or missing"
    assert len(trials) == TOTAL, f"{len(trials)} trials, cap {TOTAL}"
    assert not [t for t in trials if t.state == TrialState.RUNNING]
    after = snapshot(journal)
    for n, (params, values, worker) in before.items():
        assert after[n] == (params, values, worker), f"completed trial {n} changed or lost"
    failed = [t for t in trials if t.state == TrialState.FAIL]
    assert all("died" in t.system_attrs.get("fail_reason", "") for t in failed)
    assert len(failed) <= 1
    return trials


def test_sigkill_one_of_two_workers_then_resume(tmp_path):
    study = tmp_path / "faults.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    journal = out / "journal.log"
    proc = start(study, out, workers=2)
    parent = proc.pid

    def child_has_done_some(snap):
        return sum(1 for *_, w in snap.values() if w and not w.endswith(f":{parent}")) >= 5

    snap = wait_for(journal, child_has_done_some)
    child = next(int(w.rsplit(":", 1)[1]) for *_, w in snap.values()
                 if not w.endswith(f":{parent}"))
    os.kill(child, signal.SIGKILL)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 1, err
    assert re.search(r"worker [01] stopped with signal 9", err), err  # both are children
    before = snapshot(journal)
    assert len(before) < TOTAL

    rerun = start(study, out, workers=2)
    _, err = rerun.communicate(timeout=180)
    assert rerun.returncode == 0, err
    trials = check_resumed(journal, before)
    print(f"\nkilled worker pid {child} after {len(before)} completed trials; after the rerun "
          f"{len(trials)} trials, {sum(t.state == TrialState.COMPLETE for t in trials)} "
          f"complete, {sum(t.state == TrialState.FAIL for t in trials)} failed (the killed one)")


def test_sigkill_the_single_process_sweep_then_resume(tmp_path):
    study = tmp_path / "faults.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    journal = out / "journal.log"
    proc = start(study, out, workers=1)
    wait_for(journal, lambda snap: len(snap) >= 8)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    before = snapshot(journal)
    rerun = start(study, out, workers=1)
    _, err = rerun.communicate(timeout=180)
    assert rerun.returncode == 0, err
    check_resumed(journal, before)
