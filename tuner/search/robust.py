"""Chance-constrained setups: each trial run on cars drawn from the fitted car's posterior
and on tomorrow's conditions drawn from their spread.

The draws are made once per study (``[robust] seed``) and are the same for every trial
(common random numbers: two setups compare on the same cars and days, so a difference is the
setups', not the draws'). A trial simulates its setup on every draw and on the point estimate
(the fitted car, the nominal day). Its objective is the mean (or a quantile) of the metric
over the draws; a limit holds when its empirical probability over the draws is at least
``chance`` (optuna sees ``chance - P`` per limit, aggregated as for a point study, so the
samplers rank the near-misses). A draw whose run does not finish counts against every limit
and at the penalty time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from model import ModelInputError, ParameterSet, SimulationError, build_layout, simulate

from .. import interrupt
from ..errors import UserError
from ..identify import posterior as post_mod
from .study_file import LIMITS, Study

INCREMENT_KEYS = ("et_60ft_s", "et_330ft_s", "et_660ft_s", "et_1000ft_s", "et_1320ft_s",
                  "mph_1000ft", "mph_1320ft")
GRIP_RANGE = (0.1, 2.0)  # the schema's (model/params/spec.py)
RH_RANGE = (0.0, 1.0)


@dataclass
class Draws:
    """The study's draws: car moves in the posterior's z, and condition offsets (SI)."""

    dz: np.ndarray  # samples x posterior parameters
    conditions: dict[str, np.ndarray]  # quantity -> samples


def draws(study: Study, post: post_mod.Posterior, n: int | None = None,
          seed: int | None = None) -> Draws:
    """``n`` (default the study's samples) draws from ``seed`` (default the study's)."""
    rb = study.robust
    rng = np.random.default_rng(rb.seed if seed is None else seed)
    n = rb.samples if n is None else n
    dz = post.draws_z(n, rng)
    cond = {q: rng.standard_normal(n) * sd for q, sd in sorted(rb.spread.items())}
    cond.update({q: rng.uniform(-h, h, n) for q, h in sorted(rb.ranges.items())})
    return Draws(dz, cond)


def on_draw(ps: ParameterSet, post: post_mod.Posterior, d: Draws, k: int,
            layout: tuple | None = None) -> ParameterSet:
    """``ps`` (the setup on the fitted car and the nominal day) on draw ``k``, built once
    (``layout``: ``ps``'s ``model.build_layout``, shared by its draws)."""
    if not d.conditions:
        return post.apply(ps, d.dz[k], layout=layout)
    track = dict(ps.track)
    air = dict(track["air"])
    for q, dv in d.conditions.items():
        if q == "grip_factor":
            track["grip_factor"] = float(np.clip(track["grip_factor"] + dv[k], *GRIP_RANGE))
        elif q not in air:
            raise UserError(f"conditions.spread: the day's air has no {q} (give the air as "
                            f"temperature, pressure and humidity, not as a density)")
        else:
            v = air[q] + dv[k]
            air[q] = float(np.clip(v, *RH_RANGE)) if q == "relative_humidity" else float(v)
    track["air"] = air
    return post.apply(ps, d.dz[k], track, layout)


def load_posterior(study: Study) -> post_mod.Posterior:
    return post_mod.Posterior.load(post_mod.path_for(study.robust.posterior))


def run_metrics(ps: ParameterSet, shake: bool) -> dict[str, float] | None:
    """The run's metrics, or None when it does not reach the finish line."""
    try:
        return dict(simulate(ps, jit=True, energy=False).metrics(shake=shake))
    except (SimulationError, ModelInputError) as exc:
        interrupt.reraise_if_interrupted(exc)  # CVODES stopped by Ctrl-C: not a failed run
        return None


def inside(metrics: dict[str, float] | None, limits: dict[str, float]) -> dict[str, bool]:
    """Per limit: whether the run stays inside it (a run that failed: inside none)."""
    out = {}
    for key, limit in limits.items():
        metric, side = LIMITS[key]
        v = math.nan if metrics is None else metrics.get(metric, math.nan)
        out[key] = bool(math.isfinite(v) and (v <= limit if side == "max" else v >= limit))
    return out


def evaluate(ps: ParameterSet, post: post_mod.Posterior, d: Draws, metric: str,
             limits: dict[str, float], shake: bool, penalty_s: float,
             quantile: float | None) -> dict[str, Any]:
    """One setup over every draw: the objective, per-draw values, means and 10-90 % bands of
    the increments, the probability of each limit and of all together."""
    n = len(d.dz)
    values = np.empty(n)
    ok = {k: np.zeros(n, bool) for k in limits}
    every = np.zeros(n, bool)
    incs: dict[str, list[float]] = {k: [] for k in INCREMENT_KEYS}
    layout = build_layout(ps)  # the car's entries, once for all the draws
    for k in range(n):
        m = run_metrics(on_draw(ps, post, d, k, layout), shake)
        v = math.nan if m is None else m.get(metric, math.nan)
        values[k] = v if math.isfinite(v) else penalty_s
        ins = inside(m, limits)
        for key, flag in ins.items():
            ok[key][k] = flag
        every[k] = m is not None and all(ins.values())
        for key in incs:
            if m is not None and m.get(key) is not None and math.isfinite(m[key]):
                incs[key].append(float(m[key]))
    objective = float(values.mean()) if quantile is None else float(
        np.quantile(values, quantile))
    band = {key: {"mean": float(np.mean(v)), "q10": float(np.quantile(v, 0.1)),
                  "q90": float(np.quantile(v, 0.9))} for key, v in incs.items() if v}
    return {"objective": objective, "values": [float(v) for v in values],
            "p_inside": {k: float(v.mean()) for k, v in ok.items()},
            "p_all": float(every.mean()), "increments": band,
            "n_finished": int(sum(np.isfinite(values) & (values < penalty_s)))}


def constraints(p_inside: dict[str, float], chance: float) -> dict[str, float]:
    """Per limit: ``chance - P(inside)`` (<= 0: holds with the stated probability)."""
    return {k: chance - p for k, p in p_inside.items()}


def check(study: Study, ps: ParameterSet, metric: str, limits: dict[str, float], shake: bool,
          penalty_s: float, n: int = 200, seed: int | None = None) -> dict[str, Any]:
    """An independent Monte Carlo of one setup: ``n`` fresh draws (another seed than the
    study's), with the binomial standard error of each probability."""
    post = load_posterior(study)
    fresh = draws(study, post, n, seed if seed is not None else study.robust.seed + 1_000_003)
    out = evaluate(ps, post, fresh, metric, limits, shake, penalty_s, study.robust.quantile)
    p = out["p_all"]
    out["p_all_se"] = math.sqrt(max(p * (1.0 - p), 1e-12) / n)
    out["n"] = n
    return out
