"""``tuner sweep STUDY.toml``: search clutch setups with optuna (design.md, "Setup search")."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..output import dumps
from ..search import Options, prepare, run
from ..search.objective import binding_limit
from ..search.report import (
    COUNT_KEYS,
    baseline_lines,
    counts_text,
    margin_text,
    summarize,
    table,
    write_outputs,
)
from ..search.runner import open_study
from ..units import Units, air_summary, units_of


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep", help="search clutch setups for given conditions (optuna)",
        description="Search weights, timers, jets, starting finger, preload, discs and gear "
                    "for the quickest run inside the limits of a study file. Studies resume: "
                    "rerunning adds setups up to --trials.")
    p.add_argument("study", type=Path, help="study file (TOML), e.g. studies/demo.toml")
    p.add_argument("--trials", type=int, help="distinct setups the study should have tried, "
                   "across all workers and reruns (default: the study's budget.trials); a "
                   "setup is never simulated twice")
    p.add_argument("--workers", type=int, help="local worker processes (default: budget.workers)")
    p.add_argument("--storage", help="postgresql://... (RDB, many machines) or a journal file "
                   "path (default: OUTPUT/journal.log)")
    p.add_argument("--output", type=Path, help="output folder (default: studies/out/<name>/)")
    p.add_argument("--seed", type=int, help="sampler seed (worker k uses seed + k)")
    p.add_argument("--fsync", action="store_true", help="journal: fsync every record (survives "
                   "a machine crash; slower). A killed process never loses a record either way")
    p.add_argument("--fresh", action="store_true", help="the study file or its car changed: "
                   "start a new study beside the old one (<name>.v2 in OUTPUT/v2/; the old "
                   "trials stay untouched)")
    p.add_argument("--json", action="store_true", help="print one JSON object, no table")
    p.set_defaults(func=main)


def sweep(study: Path, options: Options) -> tuple[dict, list[str]]:
    """Run (or resume) a sweep and write its outputs; returns the summary and warnings."""
    ctx = prepare(study, options)
    result = run(ctx)
    st = open_study(ctx)
    summary = summarize(ctx, st, result.wall_s)
    summary["n_new_trials"] = result.n_new
    summary["notes"] = list(ctx.notes)
    if result.recovered:
        summary["notes"].append(f"trials {result.recovered} of a dead worker marked failed")
    if not summary["n_feasible"]:  # infeasible: which limit binds
        summary["binding_limit"] = binding_limit(st.get_trials(deepcopy=False))
    write_outputs(ctx, st, summary)
    return summary, result.worker_errors


def main(args: argparse.Namespace) -> int:
    options = Options(trials=args.trials, workers=args.workers, storage=args.storage,
                      output=args.output, seed=args.seed, progress=not args.json,
                      fsync=args.fsync, fresh=args.fresh)
    summary, errors = sweep(args.study, options)
    for e in errors:
        print(f"tuner sweep: warning: {e}", file=sys.stderr)
    if args.json:
        print(dumps({k: summary[k] for k in (
            "study", "study_version", "best", "top", "baseline", "gain_s", *COUNT_KEYS,
            "wall_s", "n_new_trials", "objective", "conditions", "importances", "files",
            "notes", "robust")} | ({"binding_limit": summary["binding_limit"]}
                         if "binding_limit" in summary else {})))
    else:
        print(report_text(summary, units_of(args)))
    return 1 if errors else 0


def binding_text(b: dict, units: Units = "race") -> str:
    """One line: the limit missed most often, by how many trials, and how close one came
    (in the margin columns' units: slip %, degF, thou, rpm; or SI)."""
    by = margin_text({b["limit"]: -b["nearest_margin"]}, units)
    return (f"limit missed most often: {b['limit']} ({b['n_missed']} of {b['n_trials']} "
            f"finished trials; the nearest missed it by {by})")


def report_text(summary: dict, units: Units = "race") -> str:
    """The human report: counts, weather (race units or SI), top table, importances, files."""
    c = summary["conditions"]
    lines = [f"study {summary['study']}: {counts_text(summary)} in {summary['wall_s']:.1f} s",
             f"conditions: {c['distance_ft']:g} ft, grip {c['grip_factor']:g}, air "
             f"{air_summary(c['air'], units)}; objective {summary['objective']}"
             + (f" to {summary['target_s']:g} s" if summary["target_s"] is not None else "")
             + (f" and {summary['second_objective']}" if summary["second_objective"] else ""),
             "", "top setups (m: margin to each limit, positive inside):"
             if not summary.get("robust") else
             "top setups (increments and margins m: of the point estimate; objective and "
             "P all: over the draws):", table(summary, units)]
    if summary.get("importances"):
        imp = ", ".join(f"{k} {v:.2f}" for k, v in summary["importances"].items())
        lines += ["", f"parameter importances (PED-ANOVA): {imp}"]
    if summary.get("pareto"):
        lines += [f"Pareto front (time vs {summary['second_objective']}): trials "
                  f"{summary['pareto']}"]
    if summary.get("robust"):
        from ..search.robust_report import text as robust_text

        metric = summary["objective"]
        lines += ["", f"top setups over the draws: {metric} mean (10-90 %), and how often "
                      "each limit holds"]
        for e in (e for e in summary["top"] if "robust" in e):
            band = e["robust"]["increments"].get(metric)
            ps = ", ".join(f"{k} {v:.0%}" for k, v in e["robust"]["p_inside"].items())
            lines.append(f"  #{e['rank']} trial {e['trial']}: "
                         + (f"{band['mean']:.3f} ({band['q10']:.3f}-{band['q90']:.3f}) s; "
                            if band else "") + ps)
        lines += robust_text(summary["robust"], metric)
    files = summary.get("files", {})
    if "best_setup" in files:
        lines += ["", f"best setup: {files['best_setup']} (tuner simulate --setup FILE)"]
        lines += baseline_lines(summary)
    else:
        lines += ["", "no setup stayed inside every limit: nothing recommended"]
        if summary.get("binding_limit"):
            lines.append(binding_text(summary["binding_limit"], units))
    lines += ["plots: " + ", ".join(str(files[k]) for k in ("history_plot", "pareto_plot",
                                                             "robust_plot") if k in files)]
    lines += [f"note: {n}" for n in summary.get("notes", [])]
    return "\n".join(lines)
