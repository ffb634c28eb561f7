"""Run a batch job on Dask: an embedded ``LocalCluster`` (one single-threaded worker process
per core) or a running scheduler. Each finished fit is recorded at once by the client
(``store.py``); a rerun skips what is recorded; a worker that dies takes no result with it:
the scheduler gives its fit to another worker, and the client records each fit once."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from unittest import mock

from .. import interrupt
from ..errors import UserError
from ..memory import WORKER_ENV, is_glibc
from .job import Job
from .store import TABLE, Store
from .work import run_task


@dataclass
class BatchSummary:
    name: str
    output: str
    n_fits: int
    n_ok: int
    n_failed: int
    n_skipped: int
    wall_s: float
    table: str
    workers: int
    moved_aside: str | None = None
    failed: dict[str, str] = field(default_factory=dict)
    generalisation: dict | None = None

    def to_json(self) -> dict:
        return dict(self.__dict__)


def versions() -> dict[str, str]:
    """What must match between the client and every worker."""
    import casadi
    import numpy

    return {"casadi": casadi.__version__, "numpy": numpy.__version__,
            "python": ".".join(map(str, sys.version_info[:2]))}


# The embedded cluster's bookkeeping, less often. By default each of its five processes (two
# workers, their nannies, this one with the scheduler) wakes its event loop every 20 ms to
# time it, each worker and nanny reads its memory from /proc every 100 ms, and each samples
# the host every 500 ms: on two cores they take their time from the fits. Two fits of ref04
# side by side on two workers, interleaved three times: 29.5-31.3 s with these against
# 30.9-33.3 s with Dask's defaults (alone in one worker 29.5 s; two plain processes side by
# side 29.9-30.1 s). A fit allocates no Dask memory to spill, and a worker that exceeds its
# memory limit is still stopped, 5 s later at most.
QUIET = {"distributed.admin.tick.interval": "1s",
         "distributed.admin.system-monitor.interval": "10s",
         "distributed.worker.memory.monitor-interval": "5s"}


def _cost_hint(task) -> float:
    """Bigger fits first, so that the last fit to finish is a short one."""
    return sum(Path(p).stat().st_size for p in task.fit_runs)


@contextlib.contextmanager
def _client(workers: int | None, scheduler: str | None):
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            try:
                client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise UserError(f"--scheduler {scheduler}: no worker joined within 60 s "
                                f"(start `dask worker {scheduler} --nthreads 1`)") from None
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # IPOPT and CasADi are not thread safe: one thread per worker process; their BLAS too
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    # and malloc keeps what a fit frees (tuner/memory.py): set before each worker starts
    # (the nanny's pre-spawn-environ; the default would trim at 64 KiB), and in this
    # process's environment for the cluster's life (Dask lets a variable already set win;
    # the nanny writes its pre-spawn variables here: patch.dict restores them all after)
    pre = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **WORKER_ENV}
    # no statistical profiler in the workers (it samples the fit's stack every 10 ms for a
    # dashboard nobody is shown; the six bundled fits 235.3 s with it, 227.7 s without, back
    # to back: about the spread of two runs of the same code), and the clock-work of every
    # process (``QUIET``)
    level = logging.getLogger("distributed").level  # (set to CRITICAL below: restored)
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ": pre,
                              "distributed.worker.profile.enabled": False, **QUIET}), \
                mock.patch.dict(os.environ, WORKER_ENV), \
                LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                             # ":0", a free port: None still binds :8787 and warns when another
                             # cluster has it (dask/distributed#8136, #7207)
                             dashboard_address=":0", silence_logs=logging.ERROR,
                             env=env) as cluster, \
                Client(cluster) as client:
            yield client
            # (reached when the job went well) a worker whose heartbeat is in flight as the
            # scheduler closes logs "Failed to communicate with scheduler during heartbeat" with
            # its traceback (dask/distributed#7105): nothing is lost by then, nothing to show
            client.run(_quiet_close, on_error="ignore")
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
    finally:
        logging.getLogger("distributed").setLevel(level)


def _quiet_close() -> None:
    """Run on each embedded worker before the cluster closes: its closing chatter unshown."""
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def _check_versions(client) -> int:
    mine = versions()
    theirs = client.run(versions)
    for addr, v in theirs.items():
        bad = [k for k in mine if v.get(k) != mine[k]]
        if bad:
            k = bad[0]
            raise UserError(f"worker {addr} runs {k} {v.get(k)} and this client {mine[k]}: "
                            f"install the same versions on every machine")
    return len(theirs)


def _worker_arenas() -> str | None:
    """This worker's MALLOC_ARENA_MAX (None where malloc is not glibc's: nothing to say)."""
    return os.environ.get("MALLOC_ARENA_MAX", "") if is_glibc() else None


def _arena_note(client) -> str | None:
    """A line for workers started without ``MALLOC_ARENA_MAX=1`` (tuner/memory.py): their
    fits run in a thread whose malloc arena hands freed memory back, and fault it in again."""
    seen = client.run(_worker_arenas)
    bad = [a for a, v in seen.items() if v is not None and v != WORKER_ENV["MALLOC_ARENA_MAX"]]
    if not bad:
        return None
    return (f"note: {len(bad)} of {len(seen)} workers run without MALLOC_ARENA_MAX=1 (e.g. "
            f"{bad[0]}): their fits fault their memory in again and run slower (README, "
            f"Batch identification); start them as `MALLOC_ARENA_MAX=1 dask worker ...`")


def run_batch(job: Job, output: str | os.PathLike, *, workers: int | None = None,
              scheduler: str | None = None, fresh: bool = False, retry_failed: bool = False,
              log: Callable[[str], None] | None = None) -> BatchSummary:
    """Fit every task of ``job`` not yet recorded in ``output``."""
    t0 = time.perf_counter()
    say = log or (lambda s: None)
    store = Store(output)
    moved = store.check_job(job.name, job.fingerprint(), fresh)
    if moved:
        say(f"batch: earlier results moved to {moved}")
    tasks = job.tasks()
    done = store.finished()
    todo = [t for t in tasks if t.id not in done or (retry_failed and done[t.id] != "ok")]
    skipped = len(tasks) - len(todo)
    n_workers = 0
    if skipped:
        say(f"batch: {skipped} of {len(tasks)} fits already in {store.root / TABLE}")
    if todo:
        try:
            n_workers = _fit_all(job, todo, store, workers, scheduler, say, t0)
        except KeyboardInterrupt:  # Ctrl-C: the cluster is stopped, recorded fits are kept
            kept = len(store.finished())
            raise interrupt.Interrupted(f"{kept} fits recorded in {store.root / TABLE}; rerun "
                                        f"the same command to resume") from None
    table = store.table()
    ids = {t.id for t in tasks}
    mine = table[table["id"].isin(ids)]
    failed = {r.id: r.reason for r in mine.itertuples() if r.status != "ok"}
    summary = BatchSummary(job.name, str(store.root), len(tasks), int((mine.status == "ok").sum()),
                           len(failed), skipped, time.perf_counter() - t0,
                           str(store.root / TABLE), n_workers, moved, failed)
    if job.mode == "leave_one_out":
        from .report import generalisation, loo_plot

        summary.generalisation = generalisation(mine)
        if (mine.status == "ok").any():
            loo_plot(mine, store.root / "leave_one_out.png")
    return summary


def _own_group() -> int:
    """Run on an embedded worker: it leads a process group of its own, so that a Ctrl-C kills
    it with every compiler it started (``model/jit_cache.py``); returns its pid."""
    os.setpgid(0, 0)
    return os.getpid()


def _fit_all(job: Job, todo: list, store: Store, workers: int | None, scheduler: str | None,
             say, t0: float) -> int:
    """Submit the fits and record each as it finishes; returns the number of workers. Ctrl-C
    (``interrupt.Interrupted``) while fits run: they are cancelled and the cluster closed (its
    start and close are not cut short), what is recorded stays."""
    from distributed import as_completed

    with _client(workers, scheduler) as client:
        by_key: dict = {}
        pids: list[int] = []  # the embedded cluster's worker processes
        try:
            with interrupt.interruptible():
                n_workers = _check_versions(client)
                if not scheduler:
                    pids = list(client.run(_own_group).values())
                elif note := _arena_note(client):
                    say(note)
                say(f"batch {job.name}: {len(todo)} fits ({job.mode}) on {n_workers} worker"
                    f"{'s' if n_workers != 1 else ''}")
                for t in sorted(todo, key=_cost_hint, reverse=True):
                    f = client.submit(run_task, t.to_dict(), job.free, job.fit, pure=False,
                                      key=f"fit-{t.id}-{os.urandom(4).hex()}",
                                      priority=int(_cost_hint(t) // 1000))
                    by_key[f.key] = (f, t)
                _collect(as_completed([f for f, _ in by_key.values()]), by_key, store,
                         len(todo), say, t0)
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt):  # their fits in flight are lost anyway:
                for nanny in getattr(client.cluster, "workers", {}).values():
                    nanny.close_gracefully()  # a killed worker is not started again
                for pid in pids:  # do not wait for IPOPT to notice (4 s to close, else);
                    with contextlib.suppress(OSError):  # its JIT compiler goes with it
                        os.killpg(pid, signal.SIGKILL)
            client.cancel([f for f, _ in by_key.values()], force=True)
            raise
    return n_workers


def _collect(ac, by_key, store: Store, n: int, say, t0: float) -> None:
    from distributed.scheduler import KilledWorker

    k = 0
    for fut in ac:
        _, task = by_key[fut.key]
        try:
            out = fut.result()
        except KilledWorker as exc:
            out = _failed(task, f"the workers running it died ({exc})")
        except Exception as exc:  # noqa: BLE001 - an error of the task, recorded with its fit
            out = _failed(task, f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
        with interrupt.deferred():  # a fit's folder and row are written whole
            store.record(out, task.to_dict())
        k += 1
        cost = out["row"].get("cost")
        w = min(n, 30)
        bar = "#" * round(w * k / n) + "." * (w - round(w * k / n))
        say(f"[{bar}] {k}/{n} {task.id}: {out['status']}"
            + (f", cost {cost:.5g}" if cost is not None and out["status"] == "ok" else "")
            + (f" ({out['reason']})" if out["status"] != "ok" else "")
            + f", {out['wall_s']:.1f} s on {out['worker']}; {time.perf_counter() - t0:.0f} s")


def _failed(task, reason: str) -> dict:
    return {"id": task.id, "mode": task.mode, "status": "failed", "reason": reason,
            "worker": "", "files": {}, "row": {}, "result": {}, "wall_s": float("nan")}
