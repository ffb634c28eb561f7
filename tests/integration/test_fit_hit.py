"""The hit offset as a fitted parameter (``--free ...,hit``): a log whose t = 0 sits 15 ms
after the true hit (a late marker, a hand-typed ``hit_s``) is fitted on the model's own clock,
the offset found and its interval covering it, the timers where they are; without it the
timers absorb the shift. A run of the smooth model with logger noise and a crew sheet 20 ms
off on timers 1 and 3, so the fit starts away from the truth on every checked value."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import model
from tuner.identify.fit import fit
from tuner.identify.synthetic import synthetic_run, true_values

LATE_S = 0.015  # the log's t = 0 is 15 ms after the true hit: the true hit at -15 ms
TIMER_TOL_S = 3e-3
SHEET_ERROR_S = {1: 0.020, 3: 0.020}
T_END_S = 2.0


@pytest.fixture(scope="module")
def logged():
    ps = model.ParameterSet.load()
    run = synthetic_run(ps, t_end_s=T_END_S, rate_hz=100.0, noise_seed=11)
    run.data = run.data.assign(time_s=run.data["time_s"] - LATE_S)
    run.data = run.data[run.data["time_s"] >= 0.0].reset_index(drop=True)
    run.window = (float(run.data["time_s"].iloc[0]), T_END_S - LATE_S)
    run.setup = copy.deepcopy(ps.setup)  # the sheet
    for k, dt in SHEET_ERROR_S.items():
        run.setup["timers"]["fire_s"][k - 1] += dt
    return ps, run


def _fit(run, groups):
    res = fit([run], groups, max_rate_hz=50, log=None)
    assert res.success, res.status
    return res


@pytest.fixture(scope="module")
def with_hit(logged):
    return _fit(logged[1], "timers,hit")


def _seen_timer_errors_s(res, truth, prior) -> np.ndarray:
    """Fitted minus true time of what the run sees of the timers: timers 1 and 2 fire between
    the same two finger releases of the default setup (equal jets: the run shows their mean,
    tuner/identify/timers_seen.py), timers 3, 4 and 5 each before a release of their own."""
    true = true_values(res, truth, prior, -LATE_S)
    k = [res.names.index(f"setup.timers.fire_s[{i}]") for i in range(1, 6)]
    err = res.values[k] - true[k]
    return np.array([0.5 * (err[0] + err[1]), *err[2:]])


def test_the_hit_offset_is_found_and_covered(logged, with_hit):
    ps, run = logged
    res = with_hit
    k = res.names.index("hit_offset_s")
    assert abs(res.values[k] + LATE_S) < 1e-3, res.values[k]
    assert abs(res.values[k] + LATE_S) < 3.0 * res.stderr[k]  # one run: 3 sigma, 99.7 %
    assert abs(res.prior[k] + LATE_S) > 10e-3  # do nothing: the hit as found


def test_with_the_hit_free_the_timers_land_on_the_truth(logged, with_hit):
    ps, run = logged
    err = _seen_timer_errors_s(with_hit, ps, model.ParameterSet.from_docs(
        ps.car, run.setup, ps.track))
    assert len(err) >= 3 and np.max(np.abs(err)) < TIMER_TOL_S, err


def test_without_the_hit_the_timers_absorb_the_shift(logged):
    """Controls of the check above: the same fit without the hit group (the old code) lets
    the timers absorb the shift (5-9 ms off), and the unfitted sheet is 20 ms off."""
    ps, run = logged
    prior = model.ParameterSet.from_docs(ps.car, run.setup, ps.track)
    res = _fit(run, "timers")
    err = _seen_timer_errors_s(res, ps, prior)
    assert np.max(np.abs(err)) > TIMER_TOL_S, err
    sheet = np.array(run.setup["timers"]["fire_s"]) - np.array(ps.setup["timers"]["fire_s"])
    assert np.max(np.abs(sheet)) > TIMER_TOL_S
