"""Fits of the SYNTHETIC reference runs (switched model + fuel burn, a time-varying engine
multiplier, sensor lag, noise; datasets/README.md) against their truth (datasets/truth/)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import model
from model.params.io import read_toml
from tuner.identify.fit import fit
from tuner.identify.fit import run_params as fit_params
from tuner.identify.validation import lockup_drop_rad_s, validate, visited_mu_nodes
from tuner.runs import load_run

ROOT = Path(__file__).resolve().parents[2]
RUNS = ROOT / "datasets" / "runs"
TRUTH = ROOT / "datasets" / "truth"
pytestmark = pytest.mark.skipif(not (TRUTH / "true_car.toml").is_file(),
                                reason="reference runs not generated")
GROUPS = "clutch_mu,aero,timers,engine_multiplier,sensor_lag"
LEVER_GROUPS = GROUPS + ",finger_mass"  # the truth's finger levers differ from the car file's


@pytest.fixture(scope="module")
def ref01():
    run = load_run(RUNS / "ref01_santa_pod_baseline.csv")
    res = fit([run], GROUPS, multiplier_step_s=0.5, skip_start_s=0.05, log=None)
    return run, res


_TO_SI = {"rpm": np.pi / 30.0, "mph": 0.44704, "g": 9.80665, "psi": 6894.757293168}


def injected_noise() -> dict[str, float]:
    """The white noise the dataset script added per channel (SI); for most channels half the
    facts.md residual scales the fit uses as sigma."""
    noise = read_toml(TRUTH / "runs.toml")["noise"]
    return {c: v["std"] * _TO_SI[v["unit"]] for c, v in noise.items() if v["unit"] in _TO_SI}


def assert_residuals_at_the_noise(res, noise: dict[str, float] | None = None):
    """Residual RMS per channel at most 1.5 x the noise level: by default the logger noise the
    fit uses as sigma (facts.md), or the given one."""
    rf = res.runs[0]
    for c, v in rf.rms.items():
        level = rf.sigma[c] if noise is None else noise[c]
        assert v <= 1.5 * level, (rf.name, c, v / level)


def test_reference_fit_residuals_at_the_noise(ref01):
    run, res = ref01
    assert res.success, res.status
    assert_residuals_at_the_noise(res)


@pytest.fixture(scope="module")
def ref01_levers():
    run = load_run(RUNS / "ref01_santa_pod_baseline.csv")
    return fit([run], LEVER_GROUPS, multiplier_step_s=0.5, skip_start_s=0.05, log=None)


def test_with_the_levers_free_residuals_at_the_injected_noise(ref01_levers):
    """With the finger levers free the residuals come down to the white noise the dataset
    script injected (half the fit's sigma on the speeds and acceleration): the smooth model
    leaves no visible model error on this run."""
    assert ref01_levers.success, ref01_levers.status
    assert_residuals_at_the_noise(ref01_levers, injected_noise())


def test_with_the_levers_free_the_secondaries_come_back(ref01_levers):
    """The truth's finger levers are heavier than the car file's (primary x1.0625, secondary
    x1.0517); the secondaries, released last, against the highest engine speeds, are
    separated from the friction table."""
    res = ref01_levers
    true_car = read_toml(TRUTH / "true_car.toml")
    prior = model.ParameterSet.load()
    sec = [i for i, f in enumerate(prior.car["clutch"]["finger"]) if f["group"] == "secondary"]
    truth = (true_car["clutch"]["finger"][sec[0]]["base_mass_kg"]
             / prior.car["clutch"]["finger"][sec[0]]["base_mass_kg"])
    assert res.params["finger_mass.secondary"] == pytest.approx(truth, rel=0.02)


def test_reference_fit_against_truth(ref01):
    run, res = ref01
    true_car = read_toml(TRUTH / "true_car.toml")
    p = res.params
    assert p["car.aero.drag_coefficient"] == pytest.approx(
        true_car["aero"]["drag_coefficient"], rel=0.10)
    fire = run.setup["timers"]["fire_s"]
    # every timer within 10 % (timer 1 is the hardest: the smooth release starts at the
    # switched release point but takes 2 widths, ~0.05 mm of bearing travel, to complete)
    for i in range(1, len(fire) + 1):
        assert p[f"setup.timers.fire_s[{i}]"] == pytest.approx(fire[i - 1], rel=0.10)
    visited = visited_mu_nodes(res.runs[0].fitted, res.runs[0].params.car)
    mu_true = np.array(true_car["clutch"]["mu"]["value"])
    nt, nv = mu_true.shape
    fitted = np.array([[p[f"car.clutch.mu.value[{i + 1},{j + 1}]"] for j in range(nv)]
                       for i in range(nt)])
    err = np.abs(fitted / mu_true - 1.0)
    assert visited.sum() >= 6
    assert (err[visited] <= 0.10).all(), (visited, err.round(3))


def test_fitted_car_shows_the_lockup_drop(ref01, tmp_path):
    run, res = ref01
    lock_s = read_toml(TRUTH / "runs.toml")["runs"]["ref01_santa_pod_baseline"]["lockup_s"]
    d = run.data
    logged = lockup_drop_rad_s(d.time_s.to_numpy(), d.engine_speed_rad_s.to_numpy(), lock_s)
    car = tmp_path / "fitted.toml"
    res.write_car(car)
    ps = model.ParameterSet.load(car=car)
    ps = model.ParameterSet.from_docs(ps.car, res.runs[0].params.setup, run.track)
    sim = model.simulate(ps, "smooth", t_end_s=4.4, rate_hz=200).data
    simulated = lockup_drop_rad_s(sim.time_s.to_numpy(), sim.engine_speed_rad_s.to_numpy(),
                                  lock_s)
    assert logged > 30.0  # ~300 rpm in the log
    assert simulated > 0.5 * logged, (simulated, logged)


def test_held_out_reference_run(ref01):
    """The car fitted on ref01 predicts ref04 (cold day, other preload and secondaries) by
    forward simulation."""
    _, res = ref01
    held = load_run(RUNS / "ref04_cold_day_preload.csv")
    v = validate(res.runs[0].params, held, window=(0.05, held.window[1])).set_index("channel")
    assert (v.rms_sigma < 3.0).all(), v
    for c in ("engine_speed_rad_s", "driveshaft_speed_rad_s", "wheel_speed_m_s",
              "vehicle_speed_m_s", "accel_m_s2"):
        assert v.loc[c, "rms_sigma"] < 1.5, v


@pytest.mark.parametrize("name", ["ref03_hot_day_late_timers.csv",
                                  "ref05_green_track_early_timers.csv"])
def test_fit_converges_where_the_prior_car_smokes_the_tyres(name):
    """On these grip-0.95 setups the default car smokes the tyres while the logs hook up: the
    fit first levels the clutch friction table by forward simulations (tuner.identify.start),
    then converges, with the residuals at the noise and the timers and the drag within 10 % of
    the truth."""
    run = load_run(RUNS / name)
    prior = fit_params(run)
    assert model.simulate(prior, t_end_s=run.window[1]).metrics(shake=False)[
        "peak_tyre_slip"] > 0.5  # the premise: the prior is in smoke
    res = fit([run], GROUPS, multiplier_step_s=0.5, skip_start_s=0.05, log=None)
    assert res.success, res.status
    assert_residuals_at_the_noise(res)
    true_car = read_toml(TRUTH / "true_car.toml")
    assert res.params["car.aero.drag_coefficient"] == pytest.approx(
        true_car["aero"]["drag_coefficient"], rel=0.10)
    fire = run.setup["timers"]["fire_s"]
    for i in range(1, len(fire) + 1):
        assert res.params[f"setup.timers.fire_s[{i}]"] == pytest.approx(fire[i - 1], rel=0.10)
