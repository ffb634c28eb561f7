"""What the safety costs: a robust study's point-estimate optimum beside its robust one.

The point optimum is the quickest setup tried whose point estimate (the fitted car on the
nominal day) is inside every limit: what a sweep of the point estimate recommends. The robust
optimum is the study's best: the quickest on the draws' mean (or quantile) whose limits hold
with at least ``chance``. Both are checked by an independent Monte Carlo on fresh draws
(``robust.check``), which says how often each really stays inside every limit.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from ..output import save_figure
from . import robust
from .objective import PENALTY_S, run_of
from .setups import unique

CHECK_DRAWS = 200


def point_optimum(trials: list[FrozenTrial]) -> FrozenTrial | None:
    """The quickest trial whose point estimate is inside every limit."""
    ok = [t for t in unique(trials) if t.state == TrialState.COMPLETE
          and run_of(t).get("robust", {}).get("point", {}).get("inside")
          and isinstance(run_of(t)["robust"]["point"]["value"], (int, float))
          and math.isfinite(run_of(t)["robust"]["point"]["value"])]
    return min(ok, key=lambda t: (run_of(t)["robust"]["point"]["value"], t.number),
               default=None)


def _row(ctx, t: FrozenTrial, check: dict[str, Any]) -> dict[str, Any]:
    r = run_of(t)["robust"]
    return {"trial": t.number, "params": dict(t.params),
            "setup": ctx.space.setup_values(dict(t.params)),
            "point_s": r["point"]["value"], "objective_s": r["objective"],
            "increments": r["increments"], "p_inside": r["p_inside"], "p_all": r["p_all"],
            "check": {k: check[k] for k in ("p_all", "p_all_se", "p_inside", "n",
                                             "objective", "increments")},
            "check_values": check["values"]}


def trade(ctx, st: optuna.Study, n_check: int = CHECK_DRAWS) -> dict[str, Any] | None:
    """The two optima and the independent check of each (None: not a robust study, or no
    setup met the chance)."""
    from .report import ranked

    rb = ctx.study.robust
    order = ranked(st)
    if rb is None or not order:
        return None
    best = order[0]
    point = point_optimum(st.get_trials(deepcopy=False))
    from .objective import Objective

    limits = Objective(ctx.study, ctx.space, ctx.metric).limits  # shake only if computable
    shake = "shake_margin_min" in limits
    rows = {}
    for label, t in (("robust", best), ("point", point)):
        if t is None:
            continue
        ps = ctx.space.apply(dict(t.params))
        check = robust.check(ctx.study, ps, ctx.metric, limits, shake, PENALTY_S, n_check)
        rows[label] = _row(ctx, t, check)
    out = {"chance": rb.chance, "samples": rb.samples, "objective": rb.objective,
           "check_draws": n_check, **rows}
    if "point" in rows:
        r, p = rows["robust"], rows["point"]
        out["same_setup"] = r["trial"] == p["trial"]
        out["et_cost_s"] = r["check"]["objective"] - p["check"]["objective"]
        out["risk_removed"] = r["check"]["p_all"] - p["check"]["p_all"]
    return out


def text(tr: dict[str, Any], metric: str) -> list[str]:
    """The trade in a crew chief's words and one table."""
    if not tr:
        return []
    what = "mean" if tr["objective"] == "mean" else tr["objective"]
    cols = [("robust", "robust optimum"), ("point", "point-estimate optimum")]
    cols = [(k, h) for k, h in cols if k in tr]
    keys = list(tr["robust"]["p_inside"])
    lines = ["", f"robust: every limit must hold with {tr['chance']:.0%} probability over "
                 f"{tr['samples']} draws of the car (its posterior) and the day; checked on "
                 f"{tr['check_draws']} fresh draws"]
    head = ["", *[h for _, h in cols]]
    body = [["trial", *[str(tr[k]["trial"]) for k, _ in cols]]]
    for p in tr["robust"]["params"]:
        body.append([p, *[_fmt(tr[k]["params"][p]) for k, _ in cols]])
    body.append([f"{metric} point estimate", *[f"{tr[k]['point_s']:.3f}" for k, _ in cols]])
    inc = tr["robust"]["check"]["increments"].get(metric)
    if inc is not None:
        body.append([f"{metric} {what}, 10-90 %", *[
            f"{tr[k]['check']['objective']:.3f} ({tr[k]['check']['increments'][metric]['q10']:.3f}"
            f"-{tr[k]['check']['increments'][metric]['q90']:.3f})" for k, _ in cols]])
    body.append(["P(every limit holds)", *[
        f"{tr[k]['check']['p_all']:.0%} +- {tr[k]['check']['p_all_se']:.0%}" for k, _ in cols]])
    for key in keys:
        body.append([f"P({key})", *[f"{tr[k]['check']['p_inside'][key]:.0%}"
                                    for k, _ in cols]])
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    lines += ["  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                        for i, (c, w) in enumerate(zip(r, widths, strict=True)))
              for r in [head, *body]]
    if "point" in tr:
        if tr["same_setup"]:
            lines.append("the point-estimate optimum already holds its limits with the "
                         "stated probability: the safety costs nothing here")
        else:
            lines.append(
                f"the safety costs {tr['et_cost_s']:+.3f} s of {what} ET and lifts the chance "
                f"of staying inside every limit from {tr['point']['check']['p_all']:.0%} to "
                f"{tr['robust']['check']['p_all']:.0%}")
    return lines


def _fmt(v: float) -> str:
    return f"{v:g}"


def plot(tr: dict[str, Any], path: Path, metric: str) -> Path:
    """ET over the check's draws of both optima, with their chance of holding every limit."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for key, color in (("point", "tab:red"), ("robust", "tab:blue")):
        if key not in tr:
            continue
        vals = [v for v in tr[key]["check_values"] if v < PENALTY_S]
        label = (f"{key} optimum (trial {tr[key]['trial']}): every limit holds in "
                 f"{tr[key]['check']['p_all']:.0%}")
        ax.hist(vals, bins=30, alpha=0.55, color=color, label=label)
        ax.axvline(tr[key]["point_s"], color=color, ls="--", lw=1)
    ax.set_xlabel(f"{metric} over {tr['check_draws']} fresh draws of car and day (s); "
                  "dashed: point estimate")
    ax.set_ylabel("draws")
    ax.legend(fontsize=8)
    ax.set_title(f"What {tr['chance']:.0%} safety costs")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path
