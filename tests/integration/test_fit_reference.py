"""Fits of the SYNTHETIC reference runs (switched model + fuel burn, a time-varying engine
multiplier, sensor lag, noise; datasets/README.md) against their truth (datasets/truth/).

Every truth check starts away from the truth (the sidecar's timers moved as a crew's sheet
would be wrong, the car file's levers, drag, friction and lag are not the truth's) and uses a
tolerance tighter than the start's own error; each has a do-nothing control asserting that
the unfitted prior fails the same check.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

import model
from model.params.io import read_toml
from tuner.identify.fit import fit
from tuner.identify.fit import run_params as fit_params
from tuner.identify.validation import lockup_drop_rad_s, validate
from tuner.runs import load_run

ROOT = Path(__file__).resolve().parents[2]
RUNS = ROOT / "datasets" / "runs"
TRUTH = ROOT / "datasets" / "truth"
pytestmark = pytest.mark.skipif(not (TRUTH / "true_car.toml").is_file(),
                                reason="reference runs not generated")
# the truth's finger levers differ from the car file's: the recipe frees them too
GROUPS = "clutch_mu,aero,timers,engine_multiplier,sensor_lag,finger_mass"
SHEET_ERROR_S = {3: 0.030, 6: 0.030}  # timers the crew's sheet has 30 ms late
_TO_SI = {"rpm": np.pi / 30.0, "mph": 0.44704, "g": 9.80665, "psi": 6894.757293168}


def injected_noise() -> dict[str, float]:
    """The white noise the dataset script added per channel (SI)."""
    noise = read_toml(TRUTH / "runs.toml")["noise"]
    return {c: v["std"] * _TO_SI[v["unit"]] for c, v in noise.items() if v["unit"] in _TO_SI}


def _with_sheet(run):
    """The run as the crew logged it: the sheet's timers 3 and 6 are 30 ms late."""
    run = copy.copy(run)
    run.true_setup = copy.deepcopy(run.setup)
    run.setup = copy.deepcopy(run.setup)
    for i, dt in SHEET_ERROR_S.items():
        run.setup["timers"]["fire_s"][i - 1] = round(run.setup["timers"]["fire_s"][i - 1] + dt,
                                                     3)
    return run


@pytest.fixture(scope="module")
def ref01():
    run = _with_sheet(load_run(RUNS / "ref01_santa_pod_baseline.csv"))
    res = fit([run], GROUPS, multiplier_step_s=0.5, skip_start_s=0.05, log=None)
    return run, res


@pytest.fixture(scope="module")
def true_car():
    return read_toml(TRUTH / "true_car.toml")


def _rms_over_injected(rms: dict[str, float]) -> dict[str, float]:
    noise = injected_noise()
    return {c: v / noise[c] for c, v in rms.items()}


# residuals at the noise floor ----------------------------------------------------------------

SPEEDS = ("engine_speed_rad_s", "driveshaft_speed_rad_s", "wheel_speed_m_s",
          "vehicle_speed_m_s", "accel_m_s2")


def test_fitted_residuals_at_the_injected_noise(ref01):
    """Speeds and acceleration within 1.3x the white noise the dataset injected. The cannon
    pressure stays near 2x: the switched model's instant release steps against the smooth
    one's (a known limit, README "Identification")."""
    _, res = ref01
    assert res.success, res.status
    r = _rms_over_injected(res.runs[0].rms)
    assert all(r[c] <= 1.3 for c in SPEEDS), r
    assert r["cannon_pressure_Pa"] <= 2.5, r


def test_control_the_prior_car_misses_the_noise_floor(ref01):
    run, _ = ref01
    v = validate(fit_params(run), run, window=(0.05, run.window[1])).set_index("channel")
    r = _rms_over_injected(v["rms"].to_dict())
    assert any(r[c] > 1.3 for c in SPEEDS), r


# parameters against the truth -----------------------------------------------------------------

def _truth_checks(params: dict[str, float], true_car: dict, true_setup: dict,
                  prior_car: dict) -> dict[str, bool]:
    """What a fit of ref01 must recover, with tolerances tighter than the prior's error."""
    lever = {g: next(f["base_mass_kg"] for f in true_car["clutch"]["finger"] if f["group"] == g)
             / next(f["base_mass_kg"] for f in prior_car["clutch"]["finger"] if f["group"] == g)
             for g in ("primary", "secondary")}
    fire = true_setup["timers"]["fire_s"]
    return {
        "drag within 2 %": abs(params["car.aero.drag_coefficient"]
                               / true_car["aero"]["drag_coefficient"] - 1) < 0.02,
        "sensor lag within 10 %": abs(params["car.cannon.sensor_lag_s"]
                                      / true_car["cannon"]["sensor_lag_s"] - 1) < 0.10,
        "secondary levers within 1 %": abs(params["finger_mass.secondary"]
                                           / lever["secondary"] - 1) < 0.01,
        **{f"timer {i} within 10 ms": abs(params[f"setup.timers.fire_s[{i}]"] - fire[i - 1])
           < 0.010 for i in SHEET_ERROR_S},
    }


def test_fit_recovers_what_the_run_determines(ref01, true_car):
    run, res = ref01
    prior = fit_params(run)
    checks = _truth_checks(res.params, true_car, run.true_setup, prior.car)
    assert all(checks.values()), checks


def test_control_the_start_fails_every_truth_check(ref01, true_car):
    run, res = ref01
    prior = fit_params(run)
    start = {n: float(v) for n, v in zip(res.names, res.prior, strict=True)}
    checks = _truth_checks(start, true_car, run.true_setup, prior.car)
    assert not any(checks.values()), checks


def test_timers_the_run_cannot_see_are_named(ref01):
    """Timers 1 and 2 bleed the cannon through the two smallest jets before the first
    secondaries come in: on this run the data hardly move them, and the fit says so rather
    than report them as measured."""
    _, res = ref01
    weak = next((w for w in res.warnings if w.startswith("set mostly by the prior")), "")
    assert "setup.timers.fire_s[1]" in weak and "setup.timers.fire_s[2]" in weak, res.warnings
    i = res.names.index("setup.timers.fire_s[1]")
    assert res.stderr[i] > 0.5 * res.prior_sd[i]
    # ... and says why, in words: both fire before the first finger lets go, so the run
    # shows their combined bleed (the mean is pinned, each one is not)
    pair = next((w for w in res.warnings if w.startswith("timers 1 and 2 both fire before "
                                                         "the first finger lets go")), "")
    assert "combined bleed" in pair, res.warnings
    j = res.names.index("setup.timers.fire_s[2]")
    c = res.corr[i, j] * res.stderr[i] * res.stderr[j]
    mean_se = 0.5 * np.sqrt(res.stderr[i] ** 2 + res.stderr[j] ** 2 + 2.0 * c)
    assert mean_se < 0.25 * min(res.stderr[i], res.stderr[j])


# prediction of a run the fit has not seen -----------------------------------------------------

def test_held_out_reference_run(ref01):
    """The car fitted on ref01 predicts ref04 (cold day, other preload and secondaries) by
    forward simulation; the prior car does not (control)."""
    _, res = ref01
    held = load_run(RUNS / "ref04_cold_day_preload.csv")
    window = (0.05, held.window[1])
    v = validate(res.runs[0].params, held, window=window).set_index("channel")
    r = _rms_over_injected(v["rms"].to_dict())
    assert all(r[c] <= 2.0 for c in SPEEDS), r
    v0 = validate(fit_params(held), held, window=window).set_index("channel")
    r0 = _rms_over_injected(v0["rms"].to_dict())
    assert any(r0[c] > 2.0 for c in SPEEDS), r0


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


def test_fit_converges_where_the_prior_car_smokes_the_tyres(true_car):
    """ref06 (dense air, 3.20 gear, 4500 rpm launch): the default car smokes the tyres on this
    setup while the log hooks up; the fit first levels the clutch friction table by forward
    simulations (tuner.identify.start), then converges, the speeds near the noise floor (1.5x
    the injected noise) and the drag to the truth. The acceleration keeps a misfit at the
    launch (0.05-0.2 s, up to 4x the noise): from smoke the fit lands in a basin where the
    first tenths are off (README, "Identification": known limits)."""
    run = load_run(RUNS / "ref06_dense_air_gear.parquet")
    prior = fit_params(run)
    assert model.simulate(prior, t_end_s=run.window[1]).metrics(shake=False)[
        "peak_tyre_slip"] > 0.5  # the premise: the prior is in smoke
    res = fit([run], GROUPS, multiplier_step_s=0.5, skip_start_s=0.05, log=None)
    assert res.success, res.status
    r = _rms_over_injected(res.runs[0].rms)
    assert all(r[c] <= 1.5 for c in SPEEDS if c != "accel_m_s2"), r
    assert r["accel_m_s2"] <= 4.0, r
    assert abs(res.params["car.aero.drag_coefficient"]
               / true_car["aero"]["drag_coefficient"] - 1) < 0.02
