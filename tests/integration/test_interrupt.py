"""Ctrl-C for real (SIGINT to the command's process): a two-worker sweep, a fit and a batch
stop within 2 s with exit code 130 and one line; the sweep's trials in flight are FAIL (never
a COMPLETE penalty run, never left RUNNING) and a rerun completes the study; the fit writes
nothing; the batch closes its cluster (no worker process left)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from tuner.search.objective import INTERRUPTED, PENALTY_S

ROOT = Path(__file__).resolve().parents[2]
REF01 = ROOT / "datasets" / "runs" / "ref01_santa_pod_baseline.csv"
TOTAL = 40  # enough that both workers are still busy when the signal comes
STUDY = f"""
[study]
name = "ctrl_c"
[limits]
peak_tyre_slip_max = 0.12
[space]
primary_added_mass_g = {{ low = 8.0, high = 18.0, step = 0.5 }}
secondary_added_mass_g = {{ low = 4.0, high = 12.0, step = 0.5 }}
timer_first_ms = {{ low = 250, high = 550, step = 10 }}
[sampler]
seed = 5
[budget]
trials = {TOTAL}
"""


def tuner(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tuner.cli", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def trials_of(journal: Path) -> list[optuna.trial.FrozenTrial]:
    if not journal.exists():
        return []
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(journal)))
    names = [s.study_name for s in optuna.get_all_study_summaries(storage)]
    return optuna.load_study(study_name=names[0], storage=storage).trials if names else []


def interrupt(proc: subprocess.Popen) -> tuple[str, str, float]:
    """SIGINT to the process; its output and how long it took to exit."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    return out, err, time.monotonic() - t0


def marked(mark: str) -> list[int]:
    """Processes whose environment holds ``mark``."""
    pids = []
    for env in Path("/proc").glob("[0-9]*/environ"):
        try:
            if mark.encode() in env.read_bytes():
                pids.append(int(env.parent.name))
        except OSError:
            continue
    return pids


def one_line(err: str, command: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"tuner {command}: interrupted"), err
    return lines[0]


def test_sigint_stops_a_two_worker_sweep_and_a_rerun_completes_it(tmp_path):
    study = tmp_path / "ctrl_c.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    journal = out / "journal.log"
    proc = tuner("sweep", str(study), "--json", "--workers", "2", "--output", str(out))

    def workers_busy() -> bool:
        """Both workers have compiled their model and finished a trial (a worker still in its
        compiler ignores SIGINT and is SIGKILLed: its trial is 'died', not 'interrupted')."""
        done = [t for t in trials_of(journal) if t.state == TrialState.COMPLETE]
        return len(done) >= 3 and len({t.user_attrs.get("worker") for t in done}) >= 2

    t0 = time.monotonic()
    while not workers_busy():  # both workers compiled their model and run trials
        assert proc.poll() is None and time.monotonic() - t0 < 90, "sweep did not get going"
        time.sleep(0.05)
    _, err, took_s = interrupt(proc)
    assert proc.returncode == 130, err
    assert took_s < 2.0, f"{took_s:.2f} s to stop"
    line = one_line(err, "sweep")
    trials = trials_of(journal)
    assert not [t.number for t in trials if t.state == TrialState.RUNNING]
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert not [t.number for t in complete if t.values[0] >= PENALTY_S
                or "error" in t.user_attrs.get("run", {})], "an interrupted run stored COMPLETE"
    failed = [t for t in trials if t.state == TrialState.FAIL]
    assert failed and all(t.system_attrs.get("fail_reason") for t in failed)
    assert any(t.system_attrs["fail_reason"] == INTERRUPTED for t in failed)
    assert f"{len(complete)} completed trials kept" in line, line
    pids = {int(t.user_attrs["worker"].rsplit(":", 1)[1]) for t in trials
            if t.user_attrs.get("worker")}
    time.sleep(0.2)
    for pid in pids:  # every worker process is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)

    rerun = tuner("sweep", str(study), "--json", "--workers", "2", "--output", str(out))
    t_rerun = time.monotonic()
    _, err = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, err
    after = trials_of(journal)
    assert len(after) == TOTAL and not [t for t in after if t.state == TrialState.RUNNING]
    assert sum(t.state == TrialState.COMPLETE for t in after) == TOTAL - len(failed)
    assert {t.number: t.values for t in after[:len(trials)] if t.state == TrialState.COMPLETE
            } == {t.number: t.values for t in complete}
    print(f"\nsweep stopped in {took_s:.2f} s after {len(complete)} complete trials, "
          f"{len(failed)} in flight marked failed ({t_rerun - t0:.1f} s); rerun completed {TOTAL} "
          f"trials in {time.monotonic() - t_rerun:.1f} s")


@pytest.mark.skipif(not REF01.is_file(), reason="reference runs not generated")
def test_sigint_stops_a_fit_and_it_writes_nothing(tmp_path):
    out, rep = tmp_path / "fitted.toml", tmp_path / "report"
    proc = tuner("fit", str(REF01), "--free", "aero,timers", "--window", "0,2.5",
                 "--max-rate-hz", "50", "--out", str(out), "--report", str(rep))
    t0 = time.monotonic()
    for line in proc.stdout:  # the problem is built: the solves start
        if line.startswith("fit:"):
            break
        assert time.monotonic() - t0 < 90
    time.sleep(1.0)  # inside IPOPT (and its CVODES polish or shooting, later)
    assert proc.poll() is None, "the fit ended before the signal"
    _, err, took_s = interrupt(proc)
    assert proc.returncode == 130, err
    assert took_s < 2.0, f"{took_s:.2f} s to stop"
    assert one_line(err, "fit") == "tuner fit: interrupted"
    assert not out.exists() and not list(tmp_path.glob("fitted*"))
    assert not rep.exists() or not any(rep.iterdir())
    print(f"\nfit stopped in {took_s:.2f} s")


def test_sigint_stops_a_joint_fit_and_its_worker_processes(tmp_path):
    """A joint fit simulates its runs in forked worker processes: Ctrl-C ends the command and
    every worker, and writes nothing."""
    out = tmp_path / "fitted.toml"
    ref02 = REF01.parent / "ref02_reading_heavy_primaries.csv"
    mark = f"tuner-joint-interrupt-{os.getpid()}-{time.time_ns()}"  # inherited by the workers
    proc = tuner("fit", str(REF01), str(ref02), "--free", "aero,timers", "--workers", "2",
                 "--out", str(out), env={**os.environ, "TUNER_TEST_MARK": mark})
    t0 = time.monotonic()
    for line in proc.stdout:  # the workers are forked and the shooting steps
        if line.lstrip().startswith("shooting step"):
            break
        assert time.monotonic() - t0 < 120
    time.sleep(0.5)
    assert proc.poll() is None, "the fit ended before the signal"
    assert len(marked(mark)) == 3, "not the command and its two workers"
    _, err, took_s = interrupt(proc)
    assert proc.returncode == 130, err
    assert took_s < 2.0, f"{took_s:.2f} s to stop"
    assert one_line(err, "fit") == "tuner fit: interrupted"
    time.sleep(0.5)
    assert not marked(mark), "a worker process of the joint fit is still running"
    assert not list(tmp_path.glob("fitted*"))
    print(f"\njoint fit stopped in {took_s:.2f} s")


@pytest.mark.skipif(not REF01.is_file(), reason="reference runs not generated")
def test_sigint_stops_a_batch_and_its_cluster(tmp_path):
    job = tmp_path / "t.batch.toml"
    job.write_text(f'[batch]\nname = "t"\nruns = ["{REF01}"]\nmode = "each"\n'
                   f'free = ["aero"]\n[batch.fit]\nwindow = [0.0, 1.2]\nmax_rate_hz = 25\n')
    mark = f"tuner-interrupt-test-{os.getpid()}-{time.time_ns()}"  # inherited by its workers
    proc = tuner("batch", str(job), "--workers", "1", "--output", str(tmp_path / "out"),
                 env={**os.environ, "TUNER_TEST_MARK": mark})
    t0 = time.monotonic()
    for line in proc.stdout:  # the cluster is up and the fit submitted
        if line.startswith("batch t:"):
            break
        assert time.monotonic() - t0 < 90
    time.sleep(1.0)
    assert proc.poll() is None, "the fit ended before the signal"
    _, err, took_s = interrupt(proc)
    assert proc.returncode == 130, err
    assert took_s < 2.0, f"{took_s:.2f} s to stop"
    assert "0 fits recorded" in one_line(err, "batch")
    time.sleep(0.5)
    assert not marked(mark), "a worker process of the batch is still running"
    print(f"\nbatch stopped in {took_s:.2f} s")


def test_sigint_while_the_workers_compile_stops_the_sweep(tmp_path):
    """A Ctrl-C in the first seconds, while each worker compiles its model (an empty compile
    cache of its own: model/jit_cache.py): this process never compiles, passes the signal on
    and kills a worker that does not stop, compiler and all."""
    env = {**os.environ, "TOPFUEL_JIT_CACHE": str(tmp_path / "cold-cache")}
    study = tmp_path / "ctrl_c.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    err_file = tmp_path / "stderr.txt"
    with err_file.open("w") as err_fh:
        proc = subprocess.Popen([sys.executable, "-m", "tuner.cli", "sweep", str(study),
                                 "--workers", "2", "--output", str(out)], cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=err_fh, text=True, env=env)
        t0 = time.monotonic()
        while not (out / "journal.log.workers").is_dir() or not any(
                (out / "journal.log.workers").iterdir()):  # the workers have started
            assert proc.poll() is None and time.monotonic() - t0 < 60, err_file.read_text()
            time.sleep(0.02)
        t_sig = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        took_s = time.monotonic() - t_sig
    err = err_file.read_text()
    assert proc.returncode == 130, err
    assert took_s < 2.0, f"{took_s:.2f} s to stop"
    line = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("trials")]
    assert len(line) == 1 and line[0].startswith("tuner sweep: interrupted"), err
    trials = trials_of(out / "journal.log")
    assert not [t.number for t in trials if t.state == TrialState.RUNNING]
    assert not [t.number for t in trials if t.state == TrialState.COMPLETE], \
        "a trial completed although the workers were still compiling"
