"""A joint fit of three SYNTHETIC reference runs of one weekend (datasets/README.md): the car
shared, each run its own timers, the crew's sheet wrong on timers 3 and 6 of every run (30 ms
late). Single shooting over all runs at once, simulated in worker processes, recovers what
the runs determine; the unfitted start fails every one of the same checks (control)."""

from __future__ import annotations

import numpy as np
import pytest
from test_fit_reference import (
    GROUPS,
    RUNS,
    SPEEDS,
    TRUTH,
    _rms_over_injected,
    _truth_checks,
    _with_sheet,
)

from tuner.identify.fit import fit
from tuner.identify.fit import run_params as fit_params
from tuner.identify.validation import validate
from tuner.runs import load_run

pytestmark = pytest.mark.skipif(not (TRUTH / "true_car.toml").is_file(),
                                reason="reference runs not generated")
NAMES = ("ref01_santa_pod_baseline", "ref02_reading_heavy_primaries",
         "ref03_hot_day_late_timers")


@pytest.fixture(scope="module")
def joint():
    runs = [_with_sheet(load_run(RUNS / f"{n}.csv")) for n in NAMES]
    res = fit(runs, GROUPS, multiplier_step_s=0.5, skip_start_s=0.05, log=None)
    return runs, res


@pytest.fixture(scope="module")
def true_car():
    from model.params.io import read_toml

    return read_toml(TRUTH / "true_car.toml")


def _of_run(params: dict[str, float], run: str) -> dict[str, float]:
    """The shared values and run ``run``'s own, under their plain names."""
    return {k.split(":", 1)[-1]: v for k, v in params.items()
            if ":" not in k or k.startswith(f"{run}:")}


def test_joint_fit_converges_by_shooting_over_all_runs(joint):
    runs, res = joint
    assert res.success, res.status
    assert res.method.startswith("joint single shooting over 3 runs"), res.method
    shared = [n for n in res.names if ":" not in n]
    own = [n for n in res.names if n.startswith(f"{runs[1].name}:")]
    assert "car.aero.drag_coefficient" in shared and len(own) == 6  # one car, each its timers


def test_joint_fit_recovers_what_the_runs_determine(joint, true_car):
    runs, res = joint
    prior = fit_params(runs[0])
    for run in runs:
        checks = _truth_checks(_of_run(res.params, run.name), true_car, run.true_setup,
                               prior.car)
        assert all(checks.values()), (run.name, checks)


def test_control_the_start_fails_every_truth_check(joint, true_car):
    runs, res = joint
    prior = fit_params(runs[0])
    start = {n: float(v) for n, v in zip(res.names, res.prior, strict=True)}
    for run in runs:
        checks = _truth_checks(_of_run(start, run.name), true_car, run.true_setup, prior.car)
        assert not any(checks.values()), (run.name, checks)


def test_joint_residuals_near_the_injected_noise(joint):
    """Every run's speeds within 1.3x the injected white noise (the reference fits' bound),
    the acceleration within 1.5x [ours: one fuel tune shared by three runs whose true tunes
    differ, datasets/README.md; measured 1.04-1.36x on 2026-12-17]; the
    prior car misses the same bound on every run (control)."""
    runs, res = joint
    for run, rf in zip(runs, res.runs, strict=True):
        r = _rms_over_injected(rf.rms)
        assert all(r[c] <= 1.3 for c in SPEEDS if c != "accel_m_s2"), (run.name, r)
        assert r["accel_m_s2"] <= 1.5, (run.name, r)
        v0 = validate(fit_params(run), run, window=(0.05, run.window[1])).set_index("channel")
        r0 = _rms_over_injected(v0["rms"].to_dict())
        assert any(r0[c] > 1.3 for c in SPEEDS), (run.name, r0)
    assert np.isfinite(res.stderr).all()
