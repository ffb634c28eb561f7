"""What a sweep hands back: the top feasible setups with their increments and margins, the
best one as a setup file, parameter importances, history and Pareto plots. Each setup is
listed once (``setups.unique``: the first trial of it; a duplicate is never a row)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from model import ModelInputError, SimulationError, simulate
from model.params.io import write_toml

from ..output import json_safe, save_figure, write_json
from ..plausibility import flags
from ..units import air_summary
from .conditions import describe
from .identity import IDENTITY_SHA_ATTR
from .objective import PENALTY_S, REPORTED, feasible, margins_of, run_of
from .runner import Context
from .setups import Setups, is_duplicate, unique
from .study_file import LIMITS

INCREMENTS = ("et_60ft_s", "et_330ft_s", "et_660ft_s", "et_1000ft_s", "et_1320ft_s")
SPEEDS = ("mph_660ft", "mph_1000ft", "mph_1320ft")


def pareto_front(trials: list[FrozenTrial]) -> list[FrozenTrial]:
    """Non-dominated trials (all objectives minimised), sorted by the first objective."""
    front = []
    for t in trials:
        dominated = any(all(a <= b for a, b in zip(o.values, t.values, strict=True)) and
                        any(a < b for a, b in zip(o.values, t.values, strict=True))
                        for o in trials if o is not t)
        if not dominated:
            front.append(t)
    return sorted(front, key=lambda t: tuple(t.values))


def ranked(st: optuna.Study) -> list[FrozenTrial]:
    """Feasible completed trials, one per setup, best first (multi-objective: the Pareto
    front first)."""
    ok = [t for t in unique(st.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
          if feasible(t)]
    if len(st.directions) > 1:
        front = pareto_front(ok)
        ids = {t.number for t in front}
        return front + sorted((t for t in ok if t.number not in ids), key=lambda t: t.values)
    return sorted(ok, key=lambda t: (t.values[0], t.number))


def entry(ctx: Context, t: FrozenTrial, rank: int) -> dict[str, Any]:
    """One row of the top table: values, parameters, setup changes, increments, margins."""
    run = run_of(t)
    m = run.get("metrics", {})
    return {"rank": rank, "trial": t.number, "values": list(t.values),
            "params": dict(t.params),
            "setup": ctx.space.setup_values(dict(t.params)),
            "increments_s": {k: m[k] for k in INCREMENTS if m.get(k) is not None},
            "speeds_mph": {k: m[k] for k in SPEEDS if m.get(k) is not None},
            "metrics": m, "margins": dict(run.get("margins", {})),
            "violations": dict(run.get("constraints", {})), "flags": list(run.get("flags", [])),
            **({"robust": {k: v for k, v in run["robust"].items() if k != "values"}}
               if "robust" in run else {})}


def summarize(ctx: Context, st: optuna.Study, wall_s: float) -> dict[str, Any]:
    """The ``--json`` object: best, top, n_trials, n_feasible, wall_s (and context)."""
    order = ranked(st)
    top = [entry(ctx, t, k + 1) for k, t in enumerate(order[:ctx.study.top])]
    base = baseline_run(ctx)
    best = top[0] if top else None
    gain = (base["values"][0] - best["values"][0]
            if best is not None and base.get("values") else None)
    return {
        "study": ctx.name, "study_version": ctx.version,
        "identity_sha256": st.user_attrs.get(IDENTITY_SHA_ATTR),
        "objective": ctx.metric,
        "target_s": ctx.study.target_s, "second_objective": ctx.study.second_objective,
        "conditions": describe(ctx.space.base), "limits": dict(ctx.study.limits),
        "best": best, "top": top, "baseline": base, "gain_s": gain,
        **counts(st), **space_counts(ctx, st), "wall_s": wall_s,
        "pareto": [t.number for t in pareto_front(order)] if ctx.study.multi_objective else [],
        "output": str(ctx.output),
        "robust": _trade(ctx, st),
    }


def _trade(ctx: Context, st: optuna.Study) -> dict[str, Any] | None:
    if ctx.study.robust is None:
        return None
    from . import robust_report

    return robust_report.trade(ctx, st)


def counts(st: optuna.Study) -> dict[str, int]:
    """Trials by what became of them, read from the storage. ``n_complete`` (optuna's
    COMPLETE) = feasible + infeasible (outside a limit) + no_finish (the simulation failed:
    stored with the penalty time); with failed, pruned, running and duplicates (asked again,
    not simulated: stored FAIL, not counted failed) they sum to n_trials."""
    n = dict.fromkeys(("n_feasible", "n_infeasible", "n_no_finish", "n_failed", "n_pruned",
                       "n_running", "n_duplicates"), 0)
    trials = st.get_trials(deepcopy=False)
    for t in trials:
        if is_duplicate(t):
            key = "n_duplicates"
        elif t.state == TrialState.COMPLETE:
            key = ("n_no_finish" if "error" in run_of(t) else
                   "n_feasible" if feasible(t) else "n_infeasible")
        else:
            key = {TrialState.FAIL: "n_failed", TrialState.PRUNED: "n_pruned"}.get(
                t.state, "n_running")
        n[key] += 1
    n["n_complete"] = n["n_feasible"] + n["n_infeasible"] + n["n_no_finish"]
    n["n_trials"] = len(trials)
    return n


COUNT_KEYS = ("n_trials", "n_complete", "n_feasible", "n_infeasible", "n_no_finish",
              "n_failed", "n_pruned", "n_running", "n_duplicates", "n_setups", "space_setups",
              "exhausted")


def space_counts(ctx: Context, st: optuna.Study) -> dict[str, Any]:
    """``n_setups`` (distinct setups with a result or in simulation), ``space_setups`` (how
    many the space has) and ``exhausted`` (every one of them tried)."""
    held = len(Setups(ctx.space.names()).held(st.get_trials(deepcopy=False)))
    size = ctx.space.size()
    return {"n_setups": held, "space_setups": size, "exhausted": held >= size}


def counts_text(summary: dict[str, Any]) -> str:
    """``50 trials (4 new): 46 complete (31 inside every limit, ...), 3 failed, ...``."""
    n = summary
    new = f" ({n['n_new_trials']} new)" if "n_new_trials" in n else ""
    done = [f"{n['n_feasible']} inside every limit", f"{n['n_infeasible']} outside a limit"]
    if n["n_no_finish"]:
        done.append(f"{n['n_no_finish']} did not finish (penalty time)")
    rest = [f"{n['n_failed']} failed"] + [f"{n[k]} {k[2:]}" for k in ("n_pruned", "n_running")
                                           if n[k]]
    if n.get("n_duplicates"):
        k = n["n_duplicates"]
        rest.append(f"{k} duplicate{'s' if k > 1 else ''} (asked again, not simulated)")
    return (f"{n['n_trials']} trials{new}: {n['n_complete']} complete ({', '.join(done)}), "
            + ", ".join(rest))


def baseline_lines(summary: dict[str, Any]) -> list[str]:
    """The best setup against the study's baseline setup, never without saying that either
    is implausible (tuner/plausibility.py)."""
    base, best = summary.get("baseline") or {}, summary.get("best")
    lines = [f"warning: best setup: {f}" for f in (best or {}).get("flags", [])]
    if best is None:
        return lines
    metric = summary["objective"]
    if base.get("error") or summary.get("gain_s") is None:
        return lines + [f"baseline setup: {base.get('error') or 'no ' + metric}: no gain "
                        "quoted"]
    what = metric if summary.get("target_s") is None else f"|{metric} - target|"
    gain = summary["gain_s"]
    line = (f"against the baseline setup: {what} {base['values'][0]:.3f} -> "
            f"{best['values'][0]:.3f} s ({abs(gain):.3f} s {'better' if gain >= 0 else 'worse'})")
    if base.get("flags"):
        kinds = ", ".join(f.split(":")[0] for f in base["flags"])
        line += (f", but the baseline itself is flagged ({kinds}): the gain is against an "
                 "implausible run")
    outside = [f"{k} {v:.3g}" for k, v in base.get("margins", {}).items() if v < 0]
    if outside:
        line += f"; the baseline is outside a limit (margin {', '.join(outside)})"
    lines.append(line)
    lines += [f"warning: baseline setup: {f}" for f in base.get("flags", [])]
    return lines


def baseline_run(ctx: Context) -> dict[str, Any]:
    """The study's baseline setup on its conditions, judged as a trial is: objective
    values, metrics, margins and plausibility flags (a gain is quoted against it)."""
    if ctx.study.robust is not None:  # judged as a robust trial is: over the study's draws
        return _robust_baseline(ctx)
    try:
        if ctx.evaluate is None:
            sim = simulate(ctx.space.base)  # interpreted: this process never compiles
            metrics = sim.metrics(shake="shake_margin_min" in ctx.study.limits)
            lines = flags(sim, ctx.space.base)
        else:
            metrics, lines = dict(ctx.evaluate(ctx.space.base)), []
    except (SimulationError, ModelInputError) as exc:
        return {"error": str(exc).splitlines()[0], "flags": []}
    value = metrics.get(ctx.metric, math.nan)
    if ctx.study.target_s is not None:
        value = abs(value - ctx.study.target_s)
    margins, _ = margins_of(metrics, {k: v for k, v in ctx.study.limits.items()
                                      if k in LIMITS and LIMITS[k][0] in metrics})
    return {"values": [value] if math.isfinite(value) else None,
            "metrics": {k: json_safe(metrics[k]) for k in REPORTED if k in metrics},
            "margins": margins, "flags": lines}


def _robust_baseline(ctx: Context) -> dict[str, Any]:
    """The baseline setup of a robust study over the study's draws (the gain is quoted on
    the same objective), with its point estimate's metrics and margins."""
    from . import robust
    from .objective import Objective

    limits = Objective(ctx.study, ctx.space, ctx.metric).limits
    post = robust.load_posterior(ctx.study)
    shake = "shake_margin_min" in limits
    out = robust.evaluate(ctx.space.base, post, robust.draws(ctx.study, post), ctx.metric,
                          limits, shake, PENALTY_S, ctx.study.robust.quantile)
    point = robust.run_metrics(ctx.space.base, shake)
    value = out["objective"]
    if ctx.study.target_s is not None:
        value = abs(value - ctx.study.target_s)
    return {"values": [value],
            "metrics": {k: json_safe(point[k]) for k in REPORTED if point and k in point},
            "margins": margins_of(point, limits)[0] if point else {}, "flags": [],
            "robust": {k: out[k] for k in ("p_inside", "p_all", "increments", "objective")}}


def write_best_setup(ctx: Context, best: dict[str, Any], path: Path) -> Path:
    """The best setup as a setup TOML that ``ParameterSet.load(setup=path)`` accepts."""
    name = f"{ctx.name}_trial{best['trial']}"
    ps = ctx.space.apply(best["params"], name=name)
    inc = ", ".join(f"{k[3:-4]} ft {v:.3f} s" for k, v in best["increments_s"].items())
    cond = describe(ctx.space.base)
    header = (f"Best setup of study {ctx.study.name!r} (trial {best['trial']}), written by "
              f"tuner sweep.\nConditions: {cond['distance_ft']:g} ft, grip "
              f"{cond['grip_factor']:g}, air {air_summary(cond['air'])}.\n"
              f"Predicted: {inc}.")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_toml(ps.setup, path, header)
    return path


def importances(ctx: Context, st: optuna.Study) -> dict[str, float]:
    """PED-ANOVA importances of the first objective over feasible trials ({} if too few)."""
    ok = [t for t in unique(st.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
          if feasible(t)]
    if len(ok) < 4 or len(ctx.space.names()) < 2:
        return {}
    sub = optuna.create_study(directions=st.directions)
    sub.add_trials(ok)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            imp = optuna.importance.get_param_importances(
                sub, evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                target=lambda t: t.values[0])
    except (ValueError, RuntimeError, ZeroDivisionError):
        return {}
    return {k: float(v) for k, v in imp.items() if math.isfinite(v)}


def plot_history(st: optuna.Study, path: Path, label: str) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials = st.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    fig, ax = plt.subplots(figsize=(7, 4))
    ok = [t for t in trials if feasible(t)]
    bad = [t for t in trials if not feasible(t) and "error" not in run_of(t)]
    ax.scatter([t.number for t in bad], [t.values[0] for t in bad], s=12, c="0.6",
               marker="x", label="outside a limit")
    ax.scatter([t.number for t in ok], [t.values[0] for t in ok], s=14, c="tab:blue",
               label="feasible")
    best, xs, ys = math.inf, [], []
    for t in sorted(ok, key=lambda t: t.number):
        best = min(best, t.values[0])
        xs.append(t.number)
        ys.append(best)
    if xs:
        ax.step(xs, ys, where="post", c="tab:red", label="best feasible so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(label)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Sweep history")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def plot_pareto(st: optuna.Study, path: Path, label: str) -> Path:
    """First objective against pack wear; the feasible Pareto front joined."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials = [t for t in st.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
              if run_of(t).get("metrics", {}).get("wear_mm") is not None]

    def xy(ts):
        return ([t.values[0] for t in ts], [run_of(t)["metrics"]["wear_mm"] for t in ts])

    ok = [t for t in trials if feasible(t)]
    bad = [t for t in trials if not feasible(t)]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(*xy(bad), s=12, c="0.6", marker="x", label="outside a limit")
    ax.scatter(*xy(ok), s=14, c="tab:blue", label="feasible")
    front = pareto_front([_as_pair(t) for t in ok])
    if front:
        fx = [t.values[0] for t in front]
        fy = [t.values[1] for t in front]
        ax.plot(fx, fy, "-o", c="tab:red", ms=4, label="Pareto front")
    ax.set_xlabel(label)
    ax.set_ylabel("pack wear (mm)")
    ax.legend(fontsize=8)
    ax.set_title("Time against wear")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def _as_pair(t: FrozenTrial) -> FrozenTrial:
    """A stand-in trial whose values are (first objective, wear)."""
    c = optuna.trial.create_trial(values=[t.values[0], run_of(t)["metrics"]["wear_mm"]],
                                  params={}, distributions={})
    c.number = t.number
    return c


def write_outputs(ctx: Context, st: optuna.Study, summary: dict[str, Any]) -> dict[str, str]:
    """Best setup, importances, plots and summary.json in the output folder."""
    out = ctx.output
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    if summary["best"] is not None:
        files["best_setup"] = str(write_best_setup(ctx, summary["best"],
                                                   out / "best_setup.toml"))
    else:  # never leave an earlier run's recommendation beside this run's results
        (out / "best_setup.toml").unlink(missing_ok=True)
    label = ctx.metric if ctx.study.target_s is None else f"|{ctx.metric} - target| (s)"
    files["history_plot"] = str(plot_history(st, out / "history.png", label))
    files["pareto_plot"] = str(plot_pareto(st, out / "pareto.png", label))
    if summary.get("robust"):
        from . import robust_report

        files["robust_plot"] = str(robust_report.plot(summary["robust"], out / "robust.png",
                                                      ctx.metric))
    else:
        (out / "robust.png").unlink(missing_ok=True)
    summary["importances"] = importances(ctx, st)
    summary["files"] = files
    write_json(summary, out / "summary.json")
    return files


# a margin's column in the top table: (label, factor) in race units and in SI; a margin is a
# difference, so a temperature margin in degF is 1.8 x the one in K (no offset)
_MARGIN_COLUMNS = {
    "race": {"peak_tyre_slip_max": ("slip %", 100.0), "shake_margin_min": ("shake", 1.0),
             "peak_clutch_temp_K_max": ("temp F", 1.8),
             "wear_mm_max": ("wear thou", 1.0 / 0.0254),
             "engine_rpm_min": ("bog rpm", 1.0), "engine_rpm_max": ("rev rpm", 1.0)},
    "si": {"peak_tyre_slip_max": ("slip", 1.0), "shake_margin_min": ("shake", 1.0),
           "peak_clutch_temp_K_max": ("temp K", 1.0), "wear_mm_max": ("wear mm", 1.0),
           "engine_rpm_min": ("bog rpm", 1.0), "engine_rpm_max": ("rev rpm", 1.0)},
}


def margin_text(margins: dict[str, float], units: str = "race") -> str:
    """``slip % 1.0, temp F 496, ...``: the margins to the limits for a person."""
    cols = _MARGIN_COLUMNS["si" if units == "si" else "race"]
    return ", ".join(f"{cols.get(k, (k, 1.0))[0]} {v * cols.get(k, (k, 1.0))[1]:.4g}"
                     for k, v in margins.items())


def table(summary: dict[str, Any], units: str = "race") -> str:
    """The top setups as a fixed-width text table (margins in race units, or SI)."""
    top = summary["top"]
    if not top:
        return "no setup stayed inside every limit"
    inc_keys = [k for k in INCREMENTS if k in top[0]["increments_s"]]
    margin_keys = list(top[0]["margins"])
    param_keys = list(top[0]["params"])
    cols = _MARGIN_COLUMNS["si" if units == "si" else "race"]
    second = summary.get("second_objective")
    robust = "robust" in top[0]
    head = (["#", "trial"] + [k[3:-2] for k in inc_keys] + ([second] if second else [])
            + (["objective", "P all"] if robust else [])
            + [p.replace("_added_mass_g", " g")
            .replace("_fire_ms", " ms").replace("_gap_ms", " gap").replace(
            "_catalogue_index", " idx") for p in param_keys]
            + [f"m:{cols.get(k, (k, 1.0))[0]}" for k in margin_keys])
    rows = []
    for e in top:
        row = [str(e["rank"]), str(e["trial"])]
        row += [f"{e['increments_s'][k]:.3f}" for k in inc_keys]
        row += [_num(e["values"][1])] if second else []
        row += [f"{e['values'][0]:.3f}", f"{e['robust']['p_all']:.0%}"] if robust else []
        row += [_num(e["params"][p]) for p in param_keys]
        row += [_num(e["margins"][k] * cols.get(k, (k, 1.0))[1]) for k in margin_keys]
        rows.append(row)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def _num(x: float) -> str:
    if isinstance(x, int) or float(x).is_integer() and abs(x) >= 10:
        return str(int(x))
    ax = abs(x)
    return f"{x:.4f}" if ax < 1 else f"{x:.2f}" if ax < 100 else f"{x:.0f}"
