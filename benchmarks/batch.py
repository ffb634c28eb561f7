"""Batch identification: the job's fits one after another in one process (the loop an
engineer writes without the batch tool) against ``tuner batch`` on an embedded Dask cluster
of N single-threaded worker processes, in the same run, on the same tasks and options.

The serial loop runs in this process after a warm-up fit (its CasADi model is built once);
the batch figure is the whole job (cluster start, worker imports, every fit, the results
written). Both fit the same tasks. By default this process, like every batch worker, runs
its BLAS (numpy's and the one inside IPOPT's MUMPS) on one thread: the same arithmetic, so
the costs must agree to the last digit (a fit is deterministic for a given BLAS threading,
but multithreaded BLAS rounds differently, and near a basin boundary a different rounding
can end a fit elsewhere). ``--threaded`` lets the serial loop use every core's BLAS threads
instead (on these fits it gains little: the work is CVODES and small dense blocks).

    python benchmarks/batch.py                       # the six bundled runs, 2 workers
    python benchmarks/batch.py --quick               # drag only, on the launch (seconds)
    python benchmarks/batch.py --workers 2 --job studies/reference_weekend.batch.toml
    python benchmarks/batch.py --repeat 3            # serial and batch taken in turn, 3 times

The machine's speed drifts from one quarter hour to the next (the same serial loop has taken
402-443 s within one evening), and one pair of figures moves its ratio with it. ``--repeat N``
takes the serial loop and the batch in turn N times (serial, batch, batch, serial, ...: each
sits as often early as late) and prints every pair's ratio and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import os
import sys

if "--threaded" not in sys.argv:  # before numpy and casadi load their BLAS
    for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_v] = "1"
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tuner.batch import load_job, run_batch  # noqa: E402
from tuner.batch.work import run_task  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--job", default=str(ROOT / "studies" / "reference_weekend.batch.toml"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true",
                    help="free drag and downforce only, fitted on the first 1.2 s")
    ap.add_argument("--threaded", action="store_true",
                    help="let the serial loop use multithreaded BLAS (default: one thread, "
                         "as in the workers)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="take the serial loop and the batch in turn this many times each "
                         "(the ratio of the medians is printed)")
    a = ap.parse_args()
    if a.repeat < 1:
        ap.error("--repeat must be at least 1")
    job = load_job(a.job)
    if a.quick:
        job.free, job.fit = ["aero"], {**job.fit, "window": [0.0, 1.2], "max_rate_hz": 25}
    tasks = job.tasks()
    print(f"job {job.name}: {len(tasks)} fits ({job.mode}), free {','.join(job.free)}; "
          f"{a.workers} workers against a serial loop "
          f"({'multithreaded' if a.threaded else 'single-threaded'} BLAS)")

    run_task(tasks[-1].to_dict(), job.free, job.fit)  # warm-up: the serial loop's CasADi
    t_serial, t_batch, agree, walls, n_ok, n_fits = [], [], [], [], 0, len(tasks)
    for k in range(a.repeat):
        # serial first on even rounds, batch first on odd: drift falls on both alike
        for what in (("serial", "batch") if k % 2 == 0 else ("batch", "serial")):
            if what == "serial":
                t, serial = serial_loop(tasks, job)
                t_serial.append(t)
                walls += [o["wall_s"] for o in serial.values()]
            else:
                t, s, table = batch(job, a.workers)
                t_batch.append(t)
                n_ok, n_fits = s.n_ok, s.n_fits
            print(f"round {k + 1}/{a.repeat}: {what} {t:.1f} s", flush=True)
        agree += [abs(table.loc[i, "cost"] - o["row"]["cost"]) <= 1e-6 * abs(o["row"]["cost"])
                  for i, o in serial.items() if o["status"] == "ok" and i in table.index]
    walls_a = np.array(walls)
    ms, mb = float(np.median(t_serial)), float(np.median(t_batch))
    print()
    print(f"{'':28s}{'wall s':>10s}")
    print(f"{'serial loop (1 process)':28s}{ms:10.1f}   fits {walls_a.min():.1f}-"
          f"{walls_a.max():.1f} s each" + (f"; median of {_each(t_serial)}"
                                            if a.repeat > 1 else ""))
    print(f"{f'tuner batch, {a.workers} workers':28s}{mb:10.1f}   "
          f"{n_ok}/{n_fits} ok" + (f"; median of {_each(t_batch)}" if a.repeat > 1 else ""))
    if a.repeat > 1:
        pairs = ", ".join(f"{x / y:.2f}x" for x, y in zip(t_serial, t_batch, strict=True))
        print(f"each round's ratio: {pairs}")
    print(f"ratio serial / batch: {ms / mb:.2f}x on {a.workers} workers "
          f"(ideal {a.workers:.0f}x; the longest fit alone: {walls_a.max():.1f} s)")
    print(f"costs agree with the serial loop on {sum(agree)}/{len(agree)} fits")


def _each(ts: list[float]) -> str:
    return ", ".join(f"{t:.1f}" for t in ts) + " s"


def serial_loop(tasks, job) -> tuple[float, dict]:
    """The job's fits one after another in this process: wall time and each fit's output."""
    t0 = time.perf_counter()
    serial = {}
    for t in tasks:
        out = run_task(t.to_dict(), job.free, job.fit)
        serial[t.id] = out
        print(f"  serial {t.id}: {out['status']}, {out['wall_s']:.1f} s", flush=True)
    return time.perf_counter() - t0, serial


def batch(job, workers: int):
    """The whole ``tuner batch`` job on an embedded cluster: wall time, summary and table."""
    import pandas as pd

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        s = run_batch(job, Path(tmp) / "out", workers=workers, log=print)
        t = time.perf_counter() - t0
        table = pd.read_parquet(s.table).set_index("id")
    return t, s, table

if __name__ == "__main__":
    main()
