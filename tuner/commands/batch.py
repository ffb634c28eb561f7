"""``tuner batch``: a batch job file of fits on a Dask cluster, resumable."""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import UserError
from ..output import check_folder


def register(sub) -> None:
    p = sub.add_parser(
        "batch", help="fit many runs on a Dask cluster (each, joint, leave one out, groups)",
        description="Run the fits a batch job file (studies/*.batch.toml) asks for, on every "
                    "core of this machine (an embedded Dask cluster, one single-threaded "
                    "worker process per core) or on a running Dask scheduler. Each finished "
                    "fit is written at once to DIR/fits/<id>/ and DIR/results.parquet; "
                    "rerunning the job skips them. A fit that fails is recorded with its "
                    "reason and the job goes on; the exit code is 3 if any fit failed.")
    p.add_argument("job", metavar="JOB.batch.toml", help="the batch job file")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the embedded cluster (default: one per core)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="use a running `dask scheduler` (with `dask worker`s) instead")
    p.add_argument("--output", metavar="DIR", default=None,
                   help="results folder (default: studies/out/<job name>)")
    p.add_argument("--fresh", action="store_true",
                   help="start again: earlier results in DIR are moved to DIR/previous-<time>/")
    p.add_argument("--retry-failed", action="store_true",
                   help="fit again the fits recorded as failed")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..batch import load_job, run_batch
    from ..batch.report import generalisation_lines

    job = load_job(args.job)
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: at least 1")
    if args.workers is not None and args.scheduler:
        raise UserError("--workers is for the embedded cluster; a --scheduler has its own "
                        "workers")
    out = args.output or f"studies/out/{job.name}"
    check_folder(out)  # before any work: one line naming the folder
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if args.json else (
        lambda s: print(s, flush=True))
    s = run_batch(job, out, workers=args.workers, scheduler=args.scheduler, fresh=args.fresh,
                  retry_failed=args.retry_failed, log=log)
    if args.json:
        print(json.dumps(s.to_json(), default=float))
    else:
        print(f"batch {s.name}: {s.n_fits} fits, {s.n_ok} ok, {s.n_failed} failed, "
              f"{s.n_skipped} already done; {s.wall_s:.1f} s; table {s.table}")
        for fid, why in s.failed.items():
            print(f"  failed {fid}: {why}")
        if s.generalisation:
            print("\n".join(generalisation_lines(s.generalisation)))
    return 3 if s.n_failed else 0
