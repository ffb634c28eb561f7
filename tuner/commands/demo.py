"""``tuner demo`` (``make demo``): the main job on bundled data. First the car is fitted to a
bundled reference run (identification by collocation), then the bundled demo study sweeps the
setup on that fitted car; prints the fit, the recommended setup and its timeslip against the
default setup's."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ..errors import UserError
from ..search import Options, prepare, run
from ..search.report import (
    INCREMENTS,
    SPEEDS,
    baseline_lines,
    margin_text,
    summarize,
    write_outputs,
)
from ..search.runner import open_study
from ..search.storage import journal_path

ROOT = Path(__file__).resolve().parents[2]
DEMO_STUDY = ROOT / "studies" / "demo.toml"
DEMO_RUN = ROOT / "datasets" / "runs" / "ref01_santa_pod_baseline.csv"
DEMO_FREE = "clutch_mu,aero,timers,engine_multiplier,sensor_lag"  # timers: the logged run's
# the demo's own folder: `tuner sweep studies/demo.toml` (studies/out/demo/) runs the study on
# the car the file names, the demo on the car it fits; they must not share a journal
DEMO_OUTPUT = ROOT / "studies" / "out" / "tuner-demo"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo", help="quick setup sweep on the default car (under a minute)",
        description="Run the bundled demo study (studies/demo.toml) from scratch and print the "
                    "recommended setup and its timeslip against the default setup.")
    p.add_argument("--trials", type=int, help="setups to try (default: the demo study's budget)")
    p.add_argument("--output", type=Path,
                   help="output folder (default: studies/out/tuner-demo/)")
    p.add_argument("--seed", type=int, help="sampler seed")
    p.add_argument("--no-fit", action="store_true",
                   help="sweep on the default car instead of the car fitted to a bundled run")
    p.set_defaults(func=main)


def fitted_car(output: Path) -> Path | None:
    """Fit the car (friction table, aero, engine multiplier, sensor lag; the run's timers
    too) to the bundled SYNTHETIC reference run; the fitted car file, or None (with the
    reason) if it fails."""
    from ..identify.fit import fit
    from ..runs import load_run

    if not DEMO_RUN.is_file():
        print(f"demo: {DEMO_RUN} is missing; sweeping on the default car")
        return None
    run = load_run(DEMO_RUN)
    res = fit([run], DEMO_FREE, multiplier_step_s=0.5, skip_start_s=0.05, log=None)
    if not res.success:
        print(f"demo: the fit did not converge ({res.status}); sweeping on the default car")
        return None
    rms = ", ".join(f"{c} {v / res.runs[0].sigma[c]:.2f}" for c, v in res.runs[0].rms.items())
    print(f"demo: fitted {len(res.names)} parameters to {run.name} (SYNTHETIC) in "
          f"{res.wall_s:.1f} s; residual RMS / sigma: {rms}")
    output.mkdir(parents=True, exist_ok=True)
    return res.write_car(output / "fitted_car.toml")


def main(args: argparse.Namespace) -> int:
    if not DEMO_STUDY.is_file():
        raise UserError(f"{DEMO_STUDY}: the demo study is missing from this installation")
    options = Options(trials=args.trials, output=args.output or DEMO_OUTPUT, seed=args.seed,
                      workers=1, study_name="demo")  # always afresh: no version to resolve
    ctx = prepare(DEMO_STUDY, options)
    journal = journal_path(ctx.output)
    if journal.exists():  # the demo always starts afresh
        journal.unlink()
    if not args.no_fit:
        car = fitted_car(ctx.output)
        if car is not None:  # the same study on the fitted car (in every worker process)
            ctx = prepare(DEMO_STUDY, dataclasses.replace(options, car=str(car)))
            print(f"demo: sweeping on the fitted car {car}")
    print(f"demo: {ctx.study.description}")
    result = run(ctx)
    st = open_study(ctx)
    summary = summarize(ctx, st, result.wall_s)
    files = write_outputs(ctx, st, summary)
    print(f"\n{summary['n_setups']} setups tried in {result.wall_s:.1f} s, "
          f"{summary['n_feasible']} inside every limit")
    for note in ctx.notes:
        print(f"note: {note}")
    base = summary["baseline"].get("metrics", {})
    best = summary["best"]
    if best is None:
        print("no setup stayed inside every limit; keep the default setup")
        return 0
    print("\nrecommended changes (default -> recommended):")
    for key, new in best["setup"].items():
        old = ctx.space.base.get(key)
        if old != new:
            print(f"  {key:28s} {_short(old)} -> {_short(new)}")
    flagged = "   (the default is flagged: see below)" if summary["baseline"].get("flags") else ""
    print(f"\ntimeslip        default  recommended{flagged}")
    for k in INCREMENTS + SPEEDS:
        if k in base and k in best["metrics"]:
            unit = "s" if k.startswith("et_") else "mph"
            label = (k[3:-2] if unit == "s" else k[4:]) + f" ({unit})"
            print(f"  {label:14s}{base[k]:8.3f}  {best['metrics'][k]:8.3f}")
    print("\nmargins to the limits (positive inside): " + margin_text(best["margins"]))
    for line in baseline_lines(summary):
        print(line)
    print(f"\nrecommended setup: {files['best_setup']}")
    print(f"plots: {files['history_plot']}, {files['pareto_plot']}")
    return 0


def _short(v) -> str:
    if isinstance(v, list):
        uniq = sorted(set(v), key=v.index)
        return "[" + ", ".join(f"{x:g}" for x in v) + "]" if len(uniq) > 2 else \
            "/".join(f"{x:g}" for x in uniq)
    return f"{v:g}" if isinstance(v, float) else str(v)
