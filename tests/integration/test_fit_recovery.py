"""Identification without model error: runs simulated by the smooth model from known
parameters (tuner.identify.synthetic.perturbed_truth), fitted from the default car."""

from __future__ import annotations

import numpy as np
import pytest

import model
from tuner.identify.fit import fit
from tuner.identify.synthetic import perturbed_truth, synthetic_run, true_values
from tuner.identify.timeslip import fit_timeslip
from tuner.identify.validation import validate

GROUPS = "clutch_mu,aero,timers,finger_weights,engine_multiplier"


@pytest.fixture(scope="module")
def prior():
    return model.ParameterSet.load()


@pytest.fixture(scope="module")
def truth(prior):
    t = perturbed_truth(prior)
    sim = model.simulate(t, "smooth", t_end_s=4.4, rate_hz=100)
    assert sim.data["tyre_slip"].max() < 0.5, "the test truth must not smoke the tyres"
    return t


def _run(truth, prior, seed=None, name="syn"):
    run = synthetic_run(truth, noise_seed=seed, name=name)
    run.setup = prior.setup  # fitted from the default tune-up
    return run


def test_noise_free_recovery(truth, prior):
    res = fit([_run(truth, prior)], GROUPS, log=None)
    assert res.success, res.status
    assert len(res.names) == 49
    tv = true_values(res, truth, prior)
    err = np.abs(res.values / tv - 1.0)
    # parameters the data determine: a posterior sd under 0.3 of the prior's (the prior
    # holds the rest: timers behind the small first jets, table nodes the run never visits)
    identifiable = res.stderr < 0.3 * res.prior_sd
    assert identifiable.sum() >= 9
    # within 2 % or, where the data leave a valley (the friction table against the
    # counterweights), within 3 standard errors
    off = np.abs(res.values - tv) > np.maximum(0.02 * np.abs(tv), 3.0 * res.stderr)
    bad = [(n, e) for n, e, ok, o in zip(res.names, err, identifiable, off, strict=True)
           if ok and o]
    assert not bad, bad
    # control: the start (the car file and the sheet) is off by more on the changed ones
    start_err = np.abs(res.prior / tv - 1.0)
    moved = identifiable & (start_err > 0.02)
    assert moved.sum() >= 3, [n for n, m in zip(res.names, moved, strict=True) if m]
    for name in ("car.aero.drag_coefficient", "car.engine.multiplier.factor[1]",
                 "finger_weights.secondary"):
        k = res.names.index(name)
        assert err[k] < 0.005, (name, res.values[k], tv[k])
    assert abs(res.prior[res.names.index("car.aero.drag_coefficient")] / 0.75 - 1) > 0.05
    # noise-free: the fitted outputs follow the data far inside the noise
    for c, v in res.runs[0].rms.items():
        # (0.1: the collocation mesh rounds the sharp finger releases; ~0.08 on the pressure)
        assert v < 0.1 * res.runs[0].sigma[c], c
    # the covariance names the friction table as what the data cannot separate
    assert any("cannot separate" in w and "clutch.mu" in w for w in res.warnings)


def test_noisy_intervals_cover_the_truth(truth, prior):
    inside, total = 0, 0
    for seed in range(11, 15):  # four seeds: the friction table and the primary weights move
        # together (a near-singular pair), so a single seed can take out a dozen parameters
        res = fit([_run(truth, prior, seed)], GROUPS, log=None)
        assert res.success, res.status
        tv = true_values(res, truth, prior)
        lo, hi = res.interval95()
        inside += int(((lo <= tv) & (tv <= hi)).sum())
        total += len(tv)
        for c, v in res.runs[0].rms.items():  # residuals at the noise level
            assert 0.8 < v / res.runs[0].sigma[c] < 1.2, c
    assert inside / total >= 0.9, (inside, total)


def _tune(prior, k):
    return [k * f for f in prior.car["engine"]["multiplier"]["factor"]]


def _timers(prior, dt):
    return [round(t + dt, 3) for t in prior.setup["timers"]["fire_s"]]


def test_joint_fit_shares_the_car_and_validates_on_a_held_out_run(prior):
    truth = (prior.set("car.aero.drag_coefficient", 0.75)
             .set("car.engine.multiplier.factor", _tune(prior, 1.02)))
    runs = []
    for k, fire in enumerate((_timers(prior, 0.0), _timers(prior, 0.02))):
        t = truth.set("timers.fire_s", fire).set("track.grip_factor", 1.0 + 0.02 * k)
        r = synthetic_run(t, t_end_s=3.0, name=f"run{k + 1}")
        r.track = prior.track  # the fit starts from grip 1.0
        runs.append(r)
    res = fit(runs, "aero,engine_multiplier,track", log=None, max_rate_hz=50)
    assert res.success, res.status
    p = res.params
    assert p["car.aero.drag_coefficient"] == pytest.approx(0.75, rel=0.01)
    assert p["run1:track.grip_factor"] == pytest.approx(1.0, rel=0.005)
    assert p["run2:track.grip_factor"] == pytest.approx(1.02, rel=0.005)
    assert "run1:car.aero.drag_coefficient" not in p  # car parameters are shared
    # held out: a third setup, simulated with the truth, predicted by the fitted car
    held = synthetic_run(truth.set("timers.fire_s", _timers(prior, 0.01))
                         .set("track.grip_factor", 1.0), t_end_s=3.0, name="held_out")
    v = validate(res.runs[0].params, held).set_index("channel")
    ok = v.rms_sigma < np.where(v.index == "cannon_pressure_Pa", 2.0, 1.0)
    assert ok.all(), v
    # control: the unfitted car misses the same run
    v0 = validate(prior, held).set_index("channel")
    assert not (v0.rms_sigma < np.where(v0.index == "cannon_pressure_Pa", 2.0, 1.0)).all(), v0


def test_timeslip_only_fit(prior):
    truth = (prior.set("car.aero.drag_coefficient", 0.75)
             .set("car.engine.multiplier.factor", _tune(prior, 1.02)))
    mt = model.simulate(truth, "smooth", rate_hz=200).metrics()
    slip = {k: mt[k] for k in ("et_60ft_s", "et_330ft_s", "et_660ft_s", "mph_660ft",
                               "et_1000ft_s", "mph_1000ft", "et_1320ft_s", "mph_1320ft")}
    ts = fit_timeslip(prior, slip)
    assert ts.success
    assert max(abs(v) for k, v in ts.residuals.items() if k.startswith("et_")) < 0.01
    assert max(abs(v) for k, v in ts.residuals.items() if k.startswith("mph_")) < 1.0
    f = dict(zip(ts.names, ts.factors, strict=True))
    assert f["drag_coefficient"] == pytest.approx(0.75 / 0.70, rel=0.05)
    assert f["engine_level"] == pytest.approx(1.02, rel=0.02)
