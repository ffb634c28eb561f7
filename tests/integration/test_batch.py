"""``tuner batch`` end to end: an embedded Dask cluster, resuming, a changed job, a failed fit
recorded while the job goes on, leave-one-out predictions, the batch notebook; and a real
``dask scheduler`` with two ``dask worker`` processes, one of them killed mid-job."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import pytest
from nbclient import NotebookClient

import model

ROOT = Path(__file__).resolve().parents[2]
RUNS = ROOT / "datasets" / "runs"
BIN = Path(sys.executable).parent
pytestmark = pytest.mark.skipif(not (RUNS / "ref01_santa_pod_baseline.csv").is_file(),
                                reason="reference runs not generated")
# cheap fits: drag and downforce on the launch, thinned samples (a few seconds each)
CHEAP = """
[batch.fit]
window = [0.0, 1.2]
max_rate_hz = 25
"""


def tuner(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tuner.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def write_job(path: Path, runs: list[str], mode: str = "each", free: str = '["aero"]',
              extra: str = CHEAP) -> Path:
    globs = ", ".join(f'"{r}"' for r in runs)
    path.write_text(f'[batch]\nname = "t"\nruns = [{globs}]\nmode = "{mode}"\nfree = {free}\n'
                    + extra, encoding="utf-8")
    return path


def _copy_run(src: str, dest: Path) -> Path:
    """A run and its sidecar copied (the log under a new name)."""
    a = RUNS / src
    dest.write_bytes(a.read_bytes())
    side = (RUNS / src).with_suffix(".toml").read_text(encoding="utf-8")
    dest.with_suffix(".toml").write_text(side, encoding="utf-8")
    return dest


def test_each_mode_resumes_refuses_a_changed_job_and_records_a_failed_fit(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "logger.channels.toml").write_bytes((RUNS / "logger.channels.toml").read_bytes())
    for n in ("ref01_santa_pod_baseline.csv", "ref03_hot_day_late_timers.csv"):
        _copy_run(n, runs / n)
    bad = _copy_run("ref02_reading_heavy_primaries.csv", runs / "broken_log.csv")
    lines = bad.read_text(encoding="utf-8").splitlines()
    bad.write_text("\n".join(lines[:40]) + "\n1.2,abc,,,\n", encoding="utf-8")  # corrupt
    job = write_job(tmp_path / "w.batch.toml", ["runs/*.csv"])
    out = tmp_path / "out"
    r = tuner("batch", str(job), "--workers", "2", "--output", str(out), "--json")
    assert r.returncode == 3, r.stderr  # one fit failed: the job went on and says so
    s = json.loads(r.stdout)
    assert (s["n_fits"], s["n_ok"], s["n_failed"]) == (3, 2, 1)
    assert "broken_log" in next(iter(s["failed"])) and "traceback" not in r.stderr.lower()
    t = pd.read_parquet(out / "results.parquet")
    assert sorted(t["id"]) == ["each-broken_log", "each-ref01_santa_pod_baseline",
                               "each-ref03_hot_day_late_timers"]
    ok = t[t.status == "ok"]
    assert np.all(np.isfinite(ok["param__car.aero.drag_coefficient"]))
    assert np.all(ok["stderr__car.aero.drag_coefficient"] > 0)
    assert np.all(ok["rms_sigma__engine_speed_rad_s"] > 0)
    assert "broken_log" in t.loc[t.status == "failed", "reason"].iloc[0]
    # the fitted car and setup load and simulate
    d = out / "fits" / "each-ref01_santa_pod_baseline"
    ps = model.ParameterSet.load(str(d / "car.toml"),
                                 str(d / "car.ref01_santa_pod_baseline.setup.toml"))
    drag = ok.set_index("id").loc["each-ref01_santa_pod_baseline",
                                  "param__car.aero.drag_coefficient"]
    assert ps.car["aero"]["drag_coefficient"] == pytest.approx(drag, rel=1e-5)
    assert json.loads((out / "fits" / "each-broken_log" / "result.json").read_text())[
        "status"] == "failed"
    assert not (out / "fits" / "each-broken_log" / "car.toml").exists()  # no car from a failure
    first = s["wall_s"]
    # the rerun skips every fit
    r2 = tuner("batch", str(job), "--workers", "2", "--output", str(out), "--json")
    s2 = json.loads(r2.stdout)
    assert s2["n_skipped"] == 3 and s2["wall_s"] < 0.1 * first
    assert len(pd.read_parquet(out / "results.parquet")) == 3
    # a changed job is refused, naming what changed; --fresh keeps the old results aside
    write_job(job, ["runs/*.csv"], extra=CHEAP.replace("25", "20"))
    r3 = tuner("batch", str(job), "--output", str(out))
    assert r3.returncode == 2 and len(r3.stderr.strip().splitlines()) == 1
    assert "batch.fit.max_rate_hz changed" in r3.stderr
    write_job(job, ["runs/ref01*.csv"], extra=CHEAP.replace("25", "20"))
    r4 = tuner("batch", str(job), "--workers", "1", "--output", str(out), "--fresh", "--json")
    assert r4.returncode == 0, r4.stderr
    s4 = json.loads(r4.stdout)
    assert s4["n_ok"] == 1 and s4["moved_aside"]
    assert len(pd.read_parquet(Path(s4["moved_aside"]) / "results.parquet")) == 3
    assert len(pd.read_parquet(out / "results.parquet")) == 1


@pytest.mark.parametrize("text, message", [
    ('[batch]\nruns = ["x/*.csv"]\n', "matches no run file"),
    ('[batch]\nruns = ["{RUNS}/*.csv"]\nmode = "pairs"\n', "batch.mode = 'pairs'"),
    ('[batch]\nruns = ["{RUNS}/*.csv"]\nworkers = 2\n', "unknown key batch.workers"),
    ('[batch]\nruns = ["{RUNS}/*.csv"]\n[batch.fit]\nmax_iters = 3\n',
     "unknown key batch.fit.max_iters"),
    ('[batch]\nruns = ["{RUNS}/*.csv"]\n[batch.fit]\nwindow = [2, 1]\n',
     "batch.fit.window"),
    ('[batch]\nruns = ["{RUNS}/*.csv"]\nfree = ["gearbox"]\n',
     "unknown free group 'gearbox'"),
    ('[batch]\nmode = "groups"\n', "needs [[batch.group]]"),
    ('[batch]\nruns = ["{RUNS}/ref01*.csv"]\nmode = "joint"\n', "at least two runs"),
    ('[batch\n', "not a valid TOML file"),
])
def test_a_bad_job_file_is_one_line_and_exit_2(text, message, tmp_path):
    path = tmp_path / "bad.batch.toml"
    path.write_text(text.replace("{RUNS}", str(RUNS)), encoding="utf-8")
    r = tuner("batch", str(path), "--output", str(tmp_path / "out"))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and message in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()  # nothing written


@pytest.fixture(scope="module")
def loo(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loo")
    job = write_job(tmp / "loo.batch.toml", [str(RUNS / "ref01*.csv"), str(RUNS / "ref03*.csv"),
                                             str(RUNS / "ref05*.csv")], mode="leave_one_out")
    r = tuner("batch", str(job), "--workers", "2", "--output", str(tmp / "out"), "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), tmp / "out"


def test_leave_one_out_predicts_each_run_from_the_others(loo):
    s, out = loo
    t = pd.read_parquet(out / "results.parquet").set_index("id")
    assert s["n_ok"] == 3 and sorted(t["predicted_run"]) == sorted(
        ["ref01_santa_pod_baseline", "ref03_hot_day_late_timers", "ref05_green_track_early_timers"])
    for _, row in t.iterrows():
        assert row["predicted_run"] not in row["runs"].split(",")  # never fitted to itself
        assert len(row["runs"].split(",")) == 2
        # the prediction is a real simulation against the log: finite, and the increments
        # are consistent with the logged and predicted times
        assert 0 < row["pred_rms_sigma__engine_speed_rad_s"] < 50
        assert row["pred_minus_log_60ft_s"] == pytest.approx(
            row["pred_60ft_s"] - row["log_60ft_s"])
        # plausibility bounds only (the unfitted prior meets them too): this test claims a
        # real prediction of a run the fit never saw, not its accuracy
        assert 0.7 < row["log_60ft_s"] < 1.1 and abs(row["pred_minus_log_60ft_s"]) < 0.1
    g = s["generalisation"]
    assert g["n_predicted"] == 3 and "engine_speed_rad_s" in g["pred_rms_sigma_median"]
    assert (out / "leave_one_out.png").stat().st_size > 10_000


def test_batch_report_notebook_runs(loo, tmp_path, monkeypatch):
    _, out = loo
    monkeypatch.setenv("TUNER_BATCH_RESULTS", str(out / "results.parquet"))
    nb = nbformat.read(ROOT / "notebooks" / "batch_report.ipynb", as_version=4)
    NotebookClient(nb, timeout=240, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 3
    text = "\n".join(o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
                     for o in outputs)
    assert "ref03_hot_day_late_timers" in text
    assert not list(tmp_path.iterdir())  # the report writes nothing beside itself


# -- a real scheduler, two workers, one killed ------------------------------------------------

def _wait_for(pred, timeout_s: float, what: str):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def cluster(tmp_path):
    """``dask scheduler`` and two single-threaded ``dask worker`` processes (no nanny, so a
    killed worker stays dead), all on loopback; stopped after the test. The first has
    MALLOC_ARENA_MAX=1 (README), the second not."""
    sched_file = tmp_path / "scheduler.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env.update(OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file",
                               str(sched_file)], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for(lambda: sched_file.is_file() and sched_file.stat().st_size > 0, 60,
                  "the scheduler")
        time.sleep(0.2)
        addr = json.loads(sched_file.read_text())["address"]
        assert addr.startswith("tcp://127.0.0.1:")
        for arenas in ("1", None):  # as the README starts them, and one without (a note)
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", addr, "--nthreads", "1", "--no-nanny",
                 "--host", "127.0.0.1", "--no-dashboard"], cwd=ROOT,
                env={**env, "MALLOC_ARENA_MAX": arenas} if arenas else env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(addr, timeout="30s") as c:  # both there before the batch looks at them
            c.wait_for_workers(2, timeout=120)
        yield addr, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_worker_killed_mid_job_loses_nothing(cluster, tmp_path):
    addr, workers = cluster
    job = write_job(tmp_path / "k.batch.toml", [str(RUNS / "ref01*.csv"), str(RUNS / "ref02*.csv"),
                                                str(RUNS / "ref03*.csv"), str(RUNS / "ref04*.csv")])
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "tuner.cli", "batch", str(job), "--scheduler",
                             addr, "--output", str(out), "--json"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # once the first fit is recorded, both workers are busy with the next ones: kill one
        _wait_for(lambda: (out / "results.parquet").is_file(), 300, "the first fit")
        victim = workers[0]
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        n_before = len(pd.read_parquet(out / "results.parquet"))
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "note: 1 of 2 workers run without MALLOC_ARENA_MAX=1" in stderr, stderr
    s = json.loads(stdout)
    assert (s["n_fits"], s["n_ok"], s["n_failed"]) == (4, 4, 0)
    t = pd.read_parquet(out / "results.parquet")
    assert sorted(t["id"]) == sorted(f"each-{p.stem}" for p in sorted(RUNS.glob("ref0[1-4]*.csv")))
    assert t["id"].is_unique  # every fit exactly once
    dead = f":{victim.pid}"
    late = t.iloc[n_before:]  # rows recorded after the kill came from the surviving worker
    assert len(late) >= 2
    # the victim was busy when it died: the survivor did its own two fits and the victim's
    assert sum(not w.endswith(dead) for w in t["worker"]) >= 3
    assert not any(w.endswith(dead) for w in late["worker"]), t[["id", "worker"]]
    assert len(list((out / "fits").iterdir())) == 4


def test_bundled_batch_jobs_load():
    from tuner.batch import load_job

    jobs = sorted((ROOT / "studies").glob("*.batch.toml"))
    assert jobs
    for path in jobs:
        job = load_job(path)
        assert job.tasks() and all(p.is_file() for p in job.runs)
    job = load_job(ROOT / "studies" / "reference_weekend.batch.toml")
    assert job.mode == "each" and len(job.tasks()) == 6


def test_embedded_workers_start_with_the_malloc_settings_a_fit_needs():
    """A Dask worker fits in a thread (its own malloc arena) and its nanny starts it with
    MALLOC_TRIM_THRESHOLD_=65536: the embedded cluster's workers start with tuner/memory.py's
    WORKER_ENV instead, in the environment glibc reads at exec (/proc/self/environ, not what
    Python set later), and this process's environment is as it was after (a nanny writes
    its pre-spawn environment here). The control: Dask's default."""
    import dask
    import distributed  # noqa: F401  (its configuration, the nanny's defaults)

    from tuner.batch.runner import QUIET, _client
    from tuner.memory import WORKER_ENV

    def at_exec():
        raw = open("/proc/self/environ", "rb").read().split(b"\0")
        env = dict(kv.decode().split("=", 1) for kv in raw if b"=" in kv)
        return {k: env.get(k) for k in WORKER_ENV}

    assert dask.config.get("distributed.nanny.pre-spawn-environ")[
        "MALLOC_TRIM_THRESHOLD_"] == 65536  # what a worker would start with
    keys = [*WORKER_ENV, "PYTHONHASHSEED"]
    before = {k: os.environ.get(k) for k in keys}
    level = logging.getLogger("distributed").level
    assert level != logging.CRITICAL
    with _client(1, None) as client:
        (seen,) = client.run(at_exec).values()
        (profiling,) = client.run(lambda: dask.config.get(
            "distributed.worker.profile.enabled")).values()
        (quiet,) = client.run(lambda: {k: dask.config.get(k) for k in QUIET}).values()
    assert seen == WORKER_ENV
    assert profiling is False
    assert dask.config.get("distributed.worker.profile.enabled") is True  # Dask's default
    assert quiet == QUIET  # the workers' bookkeeping every second or more
    assert {k: dask.config.get(k) for k in QUIET} == {  # control: Dask's defaults, restored
        "distributed.admin.tick.interval": "20ms",
        "distributed.admin.system-monitor.interval": "500ms",
        "distributed.worker.memory.monitor-interval": "100ms"}
    assert {k: os.environ.get(k) for k in keys} == before
    # quiet while it closes (CRITICAL), then as it was
    assert logging.getLogger("distributed").level == level
