"""The objective of a sweep: simulate a setup, return its time(s), record limits as margins.

Each trial carries two user attrs: ``worker`` (``host:pid``, set first, for stale-trial
recovery) and ``run``: metrics, margins (limit units, positive inside) and per-limit violations
(normalised by the limit, <= 0 inside). Optuna sees one constraint, ``limits``, set with
``trial.set_constraint`` (optuna 5; the samplers' ``constraints_func`` is deprecated there): the
sum of the positive violations, or the largest violation when all are inside. Feasibility and
the samplers' ranking of infeasible trials (by summed violation) are as with one constraint
per limit, at one journal write instead of six.

No setup is simulated twice: under the study's setup lock (``storage.setup_lock``) a trial
records its parameters and looks for another trial holding the same setup (``setups.py``);
if there is one, the trial is a duplicate (user attr ``duplicate_of``, stored FAIL through
``DuplicateSetupError``, never simulated; ``distinct.py`` says why FAIL). ``run`` is set
only on a trial that was simulated.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import os
import socket
from collections.abc import Callable
from typing import Any

import optuna

from model import ModelInputError, ParameterSet, SimulationError, simulate

from .. import interrupt
from ..output import json_safe
from ..plausibility import flags
from .setups import DUPLICATE_ATTR, Setups, unique
from .space import Space
from .study_file import LIMITS, Study

PENALTY_S = 30.0  # objective of a setup that never reaches the finish line
FAILED_VIOLATION = 10.0  # its constraint violation (any real violation ranks better)
INTERRUPTED = "interrupted (SIGINT)"  # fail_reason of a trial that Ctrl-C stopped
REPORTED = ("et_60ft_s", "et_330ft_s", "et_660ft_s", "mph_660ft", "et_1000ft_s",
            "mph_1000ft", "et_1320ft_s", "mph_1320ft", "peak_accel_g", "lockup_s",
            "peak_tyre_slip", "peak_clutch_temp_K", "wear_mm", "engine_rpm_min_after_0_3s",
            "engine_rpm_max_after_0_3s", "shake_margin")

Evaluate = Callable[[ParameterSet], dict[str, float]]
Lock = Callable[[], contextlib.AbstractContextManager]


class DuplicateSetupError(Exception):
    """The trial asked for a setup another trial holds: stored FAIL, not simulated."""


def shake_function() -> Callable[[ParameterSet], float] | None:
    """``model.shake.shake_margin`` if that module exists in this installation."""
    try:
        mod = importlib.import_module("model.shake")
    except ModuleNotFoundError as exc:
        if exc.name in ("model.shake",):
            return None
        raise
    return getattr(mod, "shake_margin", None)


def simulate_metrics(ps: ParameterSet) -> dict[str, float]:
    """The model's run metrics (the default evaluation)."""
    return simulate(ps, jit=True, energy=False).metrics()


def worker_tag() -> str:
    """``host:pid`` of this process, recorded on each trial (stale-trial recovery)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _clean(x: Any) -> Any:
    return json_safe(x)


class Objective:
    """Callable for ``study.optimize`` (``catch=(DuplicateSetupError,)``). One per process;
    ``lock`` is the study's setup lock (none: one process on the study)."""

    def __init__(self, study: Study, space: Space, metric: str,
                 evaluate: Evaluate | None = None, lock: Lock = contextlib.nullcontext):
        self.study, self.space, self.metric = study, space, metric
        self.evaluate = evaluate or simulate_metrics
        self.shake = shake_function() if "shake_margin_min" in study.limits else None
        self.notes: list[str] = []
        if "shake_margin_min" in study.limits and self.shake is None:
            self.notes.append("limits.shake_margin_min skipped: model.shake is not available")
        self.lock = lock
        self.setups = Setups(space.names())
        self.n_simulated = 0  # setups this process simulated
        self.duplicates: set[int] = set()  # numbers of its duplicate trials
        self._tag = worker_tag()
        self._robust = None  # (posterior, draws) of a robust study, loaded on first use

    @property
    def limits(self) -> dict[str, float]:
        """Limits in force (shake skipped when the model cannot compute it)."""
        return {k: v for k, v in self.study.limits.items()
                if not (k == "shake_margin_min" and self.shake is None)}

    def __call__(self, trial: optuna.Trial) -> float | tuple[float, float]:
        trial.set_user_attr("worker", self._tag)
        with self.lock():  # record the setup and check it, one worker at a time
            params = self.space.suggest(trial)
            owner = self.setups.owner(trial.study.get_trials(deepcopy=False), trial)
            if owner is not None:
                trial.set_user_attr(DUPLICATE_ATTR, owner)
        if owner is not None:
            self.duplicates.add(trial.number)
            raise DuplicateSetupError(f"trial {trial.number}: the setup of trial {owner}")
        self.n_simulated += 1
        try:
            with interrupt.interruptible():  # Ctrl-C: this trial FAIL (optuna), no penalty
                result = self.evaluate_params(params)
        except KeyboardInterrupt:
            with interrupt.deferred():  # why it failed, while it is still RUNNING
                trial.storage.set_trial_system_attr(trial._trial_id, "fail_reason",
                                                    INTERRUPTED)
            raise
        trial.set_user_attr("run", {k: v for k, v in result.items() if k != "values"})
        trial.set_constraint("limits", aggregate(result["constraints"].values()))
        values = result["values"]
        return values[0] if len(values) == 1 else tuple(values)

    def evaluate_params(self, params: dict[str, float]) -> dict[str, Any]:
        """Objective values, metrics, margins, constraints (and error) of one parameter set."""
        if self.study.robust is not None:
            return self.evaluate_robust(params)
        warnings: list[str] = []
        try:
            ps = self.space.apply(params)
            if self.evaluate is simulate_metrics:  # one simulation for metrics and shake
                # compiled once per machine; no energy audit (24 % of a run, never read)
                sim = simulate(ps, jit=True, energy=False)
                metrics = dict(sim.metrics(shake=self.shake is not None))
                warnings = flags(sim, ps)
            else:
                metrics = dict(self.evaluate(ps))
                if self.shake is not None:
                    metrics["shake_margin"] = float(self.shake(ps))
        except (SimulationError, ModelInputError) as exc:
            interrupt.reraise_if_interrupted(exc)  # CVODES stopped by Ctrl-C: not a result
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            values = [PENALTY_S] + ([PENALTY_S] if self.study.multi_objective else [])
            names = [*self.limits, "finish"]
            return {"values": values, "error": msg, "metrics": {}, "margins": {},
                    "constraints": dict.fromkeys(names, FAILED_VIOLATION)}
        value = metrics.get(self.metric, math.nan)
        if not math.isfinite(value):
            value = PENALTY_S
        if self.study.target_s is not None:
            value = abs(value - self.study.target_s)
        values = [value]
        if self.study.multi_objective:
            values.append(float(metrics[self.study.second_objective]))
        margins, constraints = margins_of(metrics, self.limits)
        constraints["finish"] = 0.0  # the car reached the finish line
        return {"values": values, "metrics": {k: _clean(metrics[k]) for k in REPORTED
                                              if k in metrics},
                "margins": margins, "constraints": constraints, "flags": warnings}


    def evaluate_robust(self, params: dict[str, float]) -> dict[str, Any]:
        """A robust study's trial (``robust.py``): the objective over the study's draws, a
        limit's constraint ``chance - P(inside)``; metrics and margins of the point estimate
        (the fitted car on the nominal day) beside them."""
        from . import robust

        rb = self.study.robust
        if self._robust is None:
            post = robust.load_posterior(self.study)
            self._robust = (post, robust.draws(self.study, post))
        post, d = self._robust
        try:
            ps = self.space.apply(params)
        except ModelInputError as exc:
            msg = str(exc).splitlines()[0]
            return {"values": [PENALTY_S], "error": msg, "metrics": {}, "margins": {},
                    "constraints": dict.fromkeys([*self.limits, "finish"], FAILED_VIOLATION)}
        shake = self.shake is not None
        out = robust.evaluate(ps, post, d, self.metric, self.limits, shake, PENALTY_S,
                              rb.quantile)
        point = robust.run_metrics(ps, shake)
        margins = margins_of(point, self.limits)[0] if point is not None else {}
        constraints = robust.constraints(out["p_inside"], rb.chance)
        # the finish: every draw must reach it as often as the limits must hold
        constraints["finish"] = rb.chance - out["n_finished"] / len(d.dz)
        value = out["objective"]
        if self.study.target_s is not None:
            value = abs(value - self.study.target_s)
        point_value = (point or {}).get(self.metric, math.nan)
        out["point"] = {"value": _clean(point_value), "margins": margins,
                        "inside": all(v >= 0.0 for v in margins.values()) and bool(margins)
                        or (not self.limits and point is not None)}
        return {"values": [value], "robust": out,
                "metrics": {k: _clean(point[k]) for k in REPORTED if point and k in point},
                "margins": margins, "constraints": constraints, "flags": []}


def margins_of(metrics: dict[str, float], limits: dict[str, float]
               ) -> tuple[dict[str, float], dict[str, float]]:
    """Margins (limit units, > 0 inside) and normalised violations (<= 0 feasible)."""
    margins: dict[str, float] = {}
    constraints: dict[str, float] = {}
    for key, limit in limits.items():
        metric, side = LIMITS[key]
        value = metrics.get(metric, math.nan)
        margin = (limit - value) if side == "max" else (value - limit)
        if margin == math.inf:  # e.g. no oscillatory mode at all: as far inside as can be
            margin = 1e6
        elif not math.isfinite(margin):
            margin = -abs(limit) - 1.0
        margins[key] = margin
        constraints[key] = -margin / (abs(limit) if limit else 1.0)
    return margins, constraints


def aggregate(violations) -> float:
    """One constraint from many: the summed positive violations, else the largest (<= 0)."""
    v = list(violations)
    positive = sum(x for x in v if x > 0.0)
    return positive if positive > 0.0 else max(v, default=0.0)


def run_of(trial: optuna.trial.FrozenTrial) -> dict[str, Any]:
    """The ``run`` record of a trial (empty before its simulation finished)."""
    return trial.user_attrs.get("run", {})


def feasible(trial: optuna.trial.FrozenTrial) -> bool:
    """A completed trial inside every limit that reached the finish line."""
    c = trial.constraints
    return (trial.state == optuna.trial.TrialState.COMPLETE and bool(c)
            and all(v <= 0.0 for v in c.values()) and "error" not in run_of(trial))



def binding_limit(trials) -> dict[str, Any] | None:
    """The limit most trials miss (of the completed ones that reached the finish line, one
    per setup): its key, how many miss it, of how many, and the margin of the one nearest to
    it (limit units, negative). None without such trials or when nothing is missed."""
    runs = [run_of(t) for t in unique(trials) if t.state == optuna.trial.TrialState.COMPLETE
            and "error" not in run_of(t) and run_of(t).get("margins")]
    missed: dict[str, list[float]] = {}
    for r in runs:
        for key, margin in r["margins"].items():
            if margin < 0.0:
                missed.setdefault(key, []).append(float(margin))
    if not missed:
        return None
    key = max(missed, key=lambda k: (len(missed[k]), max(missed[k])))
    return {"limit": key, "n_missed": len(missed[key]), "n_trials": len(runs),
            "nearest_margin": max(missed[key])}
