"""The launch joins the fit last (tuner/identify/fit.py, LAUNCH_LAST_S): fitted when the model
follows it, left out with a warning when it does not, so that it cannot pull the parameters
the rest of the run determines."""

from __future__ import annotations

import numpy as np
import pytest

import model
from tuner.identify import fit as fit_mod
from tuner.identify.fit import fit
from tuner.identify.problem import DEFAULT_SIGMA
from tuner.identify.synthetic import synthetic_run

GROUPS = "clutch_mu,aero"
T_END_S = 2.6
KW = dict(skip_start_s=0.05, max_rate_hz=50.0, log=None)


def _truth(prior: model.ParameterSet) -> model.ParameterSet:
    """A car that differs from the default only in what GROUPS free: the friction table
    x0.95 and the drag 0.75 (as tuner.identify.synthetic.perturbed_truth)."""
    mu = [[v * 0.95 for v in row] for row in prior.car["clutch"]["mu"]["value"]]
    return prior.set("car.aero.drag_coefficient", 0.75).set("car.clutch.mu.value", mu)


@pytest.fixture(scope="module")
def runs():
    prior = model.ParameterSet.load()
    truth = _truth(prior)
    clean = synthetic_run(truth, t_end_s=T_END_S, noise_seed=7, name="clean")
    rung = synthetic_run(truth, t_end_s=T_END_S, noise_seed=7, name="rung")
    t = rung.data["time_s"].to_numpy()
    # a ringing no fitted car makes: 40 Hz, 12 sigma, from 0.05 s to the launch's end
    ring = np.where((t > 0.05) & (t < fit_mod.LAUNCH_LAST_S),
                    12.0 * DEFAULT_SIGMA["accel_m_s2"] * np.sin(2 * np.pi * 40.0 * t), 0.0)
    rung.data["accel_m_s2"] = rung.data["accel_m_s2"] + ring
    for r in (clean, rung):
        r.setup = prior.setup
    return clean, rung


@pytest.mark.parametrize("first, method", [
    ("shooting", "single shooting over growing windows"),
    ("collocation", "the launch added last")])
def test_a_launch_the_model_follows_is_fitted(runs, first, method):
    """Either way in: shooting over growing windows (the launch in the last), or the
    collocation's growing windows, then the launch added by LM."""
    clean, _ = runs
    res = fit([clean], GROUPS, first=first, **KW)
    assert res.success, res.status
    assert res.launch_fitted is True
    assert method in res.method, res.method
    assert res.runs[0].measured["time_s"].min() < 0.07  # the launch's samples are in the fit
    assert not any(w.startswith("the launch") for w in res.warnings)


def test_a_launch_the_model_cannot_follow_is_left_out_and_said(runs):
    clean, rung = runs
    res = fit([rung], GROUPS, **KW)
    assert res.success, res.status
    assert res.launch_fitted is False
    warn = next((w for w in res.warnings if w.startswith("the launch")), "")
    assert "rung accel_m_s2" in warn and "not fitted" in warn, res.warnings
    # what is reported fits the rest: the same values as a fit that never saw the launch
    rest = fit([rung], GROUPS, **{**KW, "skip_start_s": fit_mod.LAUNCH_LAST_S})
    k = res.names.index("car.aero.drag_coefficient")
    assert abs(res.values[k] / rest.values[k] - 1.0) < 0.01


def test_control_without_the_check_the_launch_goes_in_unfollowed(runs, monkeypatch):
    """The same run with the check off: the launch goes in although the model misses it by
    more than the limit, which is what the check reads."""
    _, rung = runs
    limit = fit_mod.LAUNCH_MISFIT_SIGMA
    monkeypatch.setattr(fit_mod, "LAUNCH_MISFIT_SIGMA", np.inf)
    res = fit([rung], GROUPS, **KW)
    assert res.launch_fitted is True
    worst, where = fit_mod._launch_misfit(res.problem, fit_mod._residuals_at(res.problem,
                                                                             res.solution))
    assert worst > limit and "accel" in where
