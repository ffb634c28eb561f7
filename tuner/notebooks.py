"""``make report``: execute every notebook in notebooks/ and render it as HTML into reports/.

``python -m tuner.notebooks [--out reports] [--only NAME ...]``. Each notebook gets its own
output folder ``reports/<name>_files/`` (``TUNER_NOTEBOOK_OUTPUT``, emptied first); the batch
report reads ``TUNER_BATCH_RESULTS`` or, without one, a small leave-one-out batch of three
bundled runs made for it. A notebook that writes into notebooks/ is an error: reports never
write inside the checkout."""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from unittest import mock

from .errors import UserError
from .output import atomic_write, check_folder

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
KERNEL = "python3"
TIMEOUT_S = 900  # per cell
BATCH_JOB = """# Made by `make report` for notebooks/batch_report.ipynb: three SYNTHETIC runs,
# each predicted by the car fitted to the other two (cheap fits: drag and downforce, launch).
[batch]
name = "report_leave_one_out"
runs = [{runs}]
mode = "leave_one_out"
free = ["aero"]

[batch.fit]
window = [0.0, 1.2]
max_rate_hz = 25
"""
BATCH_RUNS = ("ref01_santa_pod_baseline.csv", "ref03_hot_day_late_timers.csv",
              "ref05_green_track_early_timers.csv")


def _listing(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if "__pycache__" not in p.parts
            and ".ipynb_checkpoints" not in p.parts}


def batch_results(files: Path, log=print) -> Path:
    """A results table for the batch report: ``TUNER_BATCH_RESULTS``, else a small batch."""
    given = os.environ.get("TUNER_BATCH_RESULTS")
    if given:
        return Path(given)
    runs = ", ".join(f'"{ROOT / "datasets" / "runs" / r}"' for r in BATCH_RUNS)
    job = files / "report.batch.toml"
    atomic_write(job, lambda tmp: Path(tmp).write_text(BATCH_JOB.format(runs=runs)))
    log(f"  batch_report: a leave-one-out batch of {len(BATCH_RUNS)} runs for it ...")
    r = subprocess.run([sys.executable, "-m", "tuner.cli", "batch", str(job), "--workers", "2",
                        "--output", str(files / "batch")], capture_output=True, text=True,
                       cwd=ROOT)
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["no message"])[-1]
        raise UserError(f"{job}: the batch for the report failed (exit {r.returncode}): {last}")
    return files / "batch" / "results.parquet"


def render(notebook: Path, out: Path, log=print) -> Path:
    """Execute ``notebook`` (cwd notebooks/) and write ``out/<name>.html``; returns it."""
    import nbformat
    from nbclient import NotebookClient
    from nbconvert import HTMLExporter

    name = notebook.stem
    files = out / f"{name}_files"
    shutil.rmtree(files, ignore_errors=True)
    files.mkdir(parents=True)
    env = {"TUNER_NOTEBOOK_OUTPUT": str(files)}
    if name == "batch_report":
        env["TUNER_BATCH_RESULTS"] = str(batch_results(files, log))
    before = _listing(notebook.parent)
    try:  # the kernel inherits this process's environment, as it was again after
        with mock.patch.dict(os.environ, env):
            nb = nbformat.read(notebook, as_version=4)
            NotebookClient(nb, timeout=TIMEOUT_S, kernel_name=KERNEL,
                           resources={"metadata": {"path": str(notebook.parent)}}).execute()
    except Exception as exc:  # nbclient's CellExecutionError carries the cell's traceback
        text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).strip()  # no terminal colours
        first = (text.splitlines() or [type(exc).__name__])[-1]
        raise UserError(f"{notebook}: a cell failed: {first[:300]}") from None
    stray = sorted(str(p.relative_to(notebook.parent))
                   for p in _listing(notebook.parent) - before)
    if stray:
        raise UserError(f"{notebook}: wrote inside the checkout: {', '.join(stray[:5])}")
    html, _ = HTMLExporter().from_notebook_node(nb)
    return atomic_write(out / f"{name}.html", lambda tmp: Path(tmp).write_text(html))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tuner.notebooks", description=__doc__)
    p.add_argument("--out", default=str(ROOT / "reports"), help="HTML folder (default reports/)")
    p.add_argument("--only", nargs="*", metavar="NAME", help="these notebooks only (stems)")
    p.add_argument("--notebooks", default=str(NOTEBOOKS), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    out = Path(args.out).resolve()  # the kernels run in notebooks/
    try:
        check_folder(out)
        out.mkdir(parents=True, exist_ok=True)
        books = sorted(Path(args.notebooks).glob("*.ipynb"))
        if args.only:
            books = [b for b in books if b.stem in args.only]
        if not books:
            raise UserError(f"{args.notebooks}: no notebooks")
        t_all = time.perf_counter()
        for nb in books:
            t0 = time.perf_counter()
            html = render(nb, out)
            print(f"{nb.name}: {html} ({time.perf_counter() - t0:.0f} s)", flush=True)
        print(f"{len(books)} reports in {out} in {time.perf_counter() - t_all:.0f} s")
    except UserError as exc:
        print(f"make report: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        print(f"make report: error: {exc.filename or ''}: {exc.strerror or exc}",
              file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
