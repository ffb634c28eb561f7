"""The default Top Fuel car on the quarter mile: the issue's "done when", measured.

Runs are module-scoped and shared: one smooth and one switched default run at 500 Hz, a sharp
smooth run, the starting-finger-3 runs and one smooth run per setup change (~10 s in all).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import model
from model import fingers, topfuel
from model.metrics import energy_audit

RATE_HZ = 500.0  # fine enough to see a single-sample pressure step


@pytest.fixture(scope="module")
def base():
    return model.ParameterSet.load()


@pytest.fixture(scope="module")
def run(base):
    """Memoised simulate(): (setup changes, formulation, sharpness scale) -> Simulation."""
    cache: dict = {}

    def get(changes: tuple = (), formulation: str = "smooth", scale: float | None = None):
        key = (changes, formulation, scale)
        if key not in cache:
            ps = base
            for k, v in changes:
                ps = ps.set(k, list(v) if isinstance(v, tuple) else v)
            sharp = model.Sharpness().scaled(scale) if scale is not None else None
            cache[key] = model.simulate(ps, formulation, sharpness=sharp, rate_hz=RATE_HZ)
        return cache[key]

    return get


@pytest.fixture(scope="module")
def smooth(run):
    return run()


@pytest.fixture(scope="module")
def switched(run):
    return run(formulation="switched")


def _at(sim, column, t):
    d = sim.data
    return float(np.interp(t, d["time_s"], d[column]))


# -- the default run ---------------------------------------------------------------------------

# The quarter mile at Santa Pod on a standard day. [seed] under 5 s, over 300 mph; [facts] the
# 2006 record 4.428 s at 327.98 mph, and an 8400 rpm limiter was expected to cap speed near
# 330 mph (so uncapped cars run faster); peak over 5.6 g; lock-up a little over 2.5 s.
# The engine's top: the public redline is 8000-8500 rpm, but at the public tyre growth (to
# ~38 in) and a gear near the 3.20 cap 330+ mph means ~9000 rpm at the stripe; the band here
# is the bog limit and the rev limiter's start (10500 rpm in the map [ours], with margin).
DONE_WHEN = {
    "et_1320ft_s": (4.30, 4.95),
    "mph_1320ft": (300.0, 345.0),
    "et_60ft_s": (0.80, 0.95),
    "et_330ft_s": (2.0, 2.4),
    "peak_accel_g": (4.5, 6.5),
    "lockup_s": (2.2, 3.2),
    "engine_rpm_min_after_0_3s": (6000.0, 9500.0),
    "engine_rpm_max_after_0_3s": (6000.0, 9500.0),
}


@pytest.mark.parametrize("formulation", ["smooth", "switched"])
@pytest.mark.parametrize("metric", list(DONE_WHEN))
def test_default_quarter_mile(run, formulation, metric):
    m = run(formulation=formulation).metrics()
    lo, hi = DONE_WHEN[metric]
    assert lo <= m[metric] <= hi, f"{formulation} {metric} = {m[metric]:.4g}, not in [{lo}, {hi}]"


def test_default_run_reaches_the_finish_and_increments_are_ordered(smooth):
    m = smooth.metrics()
    ets = [m[f"et_{ft}ft_s"] for ft in (60, 330, 660, 1000, 1320)]
    assert all(math.isfinite(e) for e in ets) and ets == sorted(ets)
    mphs = [m[f"mph_{ft}ft"] for ft in (330, 660, 1000, 1320)]
    assert mphs == sorted(mphs)
    assert smooth.data["distance_m"].iloc[-1] > 1320 * 0.3048


def test_engine_stays_in_its_window_until_the_finish(smooth):
    """Check the rpm window on the samples themselves (not via the metrics' own code)."""
    d = smooth.data
    m = smooth.metrics()
    finish_m = smooth.params.track["distance_ft"] * 0.3048 + smooth.params.track["rollout_m"]
    t_fin = np.interp(finish_m, d["distance_m"], d["time_s"])
    win = d[(d["time_s"] >= 0.3) & (d["time_s"] <= t_fin)]  # 0.3 s after the hit (t = 0)
    rpm = win["engine_speed_rad_s"] * 30 / math.pi
    assert 6000.0 <= rpm.min() and rpm.max() <= 9500.0
    assert rpm.min() == pytest.approx(m["engine_rpm_min_after_0_3s"], rel=1e-3)


# -- finger order ------------------------------------------------------------------------------

def _release_positions(ps, wear_m=0.0, less_rad=0.0):
    """Bearing positions at which each finger is released (eqs 7 = 8), with pack wear; with
    ``less_rad``, where its margin is that much below release."""
    fl = ps.car["clutch"]["finger"]
    L_e = np.array([f["L_e_m"] for f in fl])
    th_r = np.array([f["theta_r_rad"] for f in fl])
    y_f = np.array([f["y_f_m"] for f in fl])
    if wear_m == 0.0 and less_rad == 0.0:
        return np.array([float(fingers.release_position_m(a, b)) for a, b in zip(L_e, th_r,
                                                                                 strict=True)])
    return L_e * np.sin(th_r + np.arcsin(wear_m / y_f) - less_rad)


def test_car_geometry_puts_every_primary_before_every_secondary(base):
    x_rel = _release_positions(base)
    groups = np.array([f["group"] for f in base.car["clutch"]["finger"]])
    assert x_rel[groups == "primary"].max() < x_rel[groups == "secondary"].min()
    assert np.all(np.diff(x_rel) > 0)  # and fingers are numbered in release order


@pytest.mark.parametrize("formulation", ["switched", "smooth"])
def test_primaries_release_before_secondaries(run, formulation):
    start = 3
    sim = run((("clutch.starting_finger", start),), formulation)
    d = sim.data
    ps = sim.params
    groups = np.array([f["group"] for f in ps.car["clutch"]["finger"]])
    n_prim = int((groups == "primary").sum())
    free = d["fingers_free"].to_numpy()
    x_c = d["bearing_position_m"].to_numpy()
    wear = d["wear_m"].to_numpy()
    assert free[0] == pytest.approx(start - 1, abs=0.01)  # fingers 1, 2 clamp at the hit
    assert free.max() == pytest.approx(len(groups), abs=0.01)  # all 18 free by the end
    # which fingers the bearing has passed (release positions shift with wear, eq 8)
    first_sec_x = np.array([_release_positions(ps, w)[groups == "secondary"].min() for w in wear])
    last_prim_x = np.array([_release_positions(ps, w)[groups == "primary"].max() for w in wear])
    any_secondary = free > n_prim + 0.5
    assert any_secondary.any()
    # whenever a secondary is free, the bearing is past every primary's release point
    assert np.all(x_c[any_secondary] >= last_prim_x[any_secondary])
    # and the count reached all primaries before the bearing reached the first secondary
    k_sec = int(np.argmax(x_c >= first_sec_x))
    if formulation == "switched":
        assert free[k_sec - 1] == pytest.approx(n_prim, abs=0.05)
    else:  # the smooth release is centred on the switched one: half in at its release point
        assert n_prim - 0.05 <= free[k_sec - 1] <= n_prim + 0.55
    t_all_prim = d["time_s"].to_numpy()[np.argmax(free > n_prim - 0.5)]
    t_first_sec = d["time_s"].to_numpy()[np.argmax(any_secondary)]
    assert t_all_prim < t_first_sec
    if formulation == "switched":
        # the latch count is the number of fingers the bearing has passed (after the hit,
        # where the starting finger sits a width before its release point); the latch holds a
        # finger through a band a finger-width wide, and beyond it, when wear moves a release
        # point past the bearing (eq 8), the bearing catches the finger again
        band = topfuel.START_MARGIN_RAD
        passed = np.array([(_release_positions(ps, w) <= x).sum()
                           for x, w in zip(x_c[1:], wear[1:], strict=True)])
        in_band = np.array([(_release_positions(ps, w, band) <= x).sum()
                            for x, w in zip(x_c[1:], wear[1:], strict=True)])
        assert np.all(free[1:] >= passed) and np.all(free[1:] <= in_band)


# -- cannon pressure ---------------------------------------------------------------------------

def _release_events(sim):
    """Samples after which a finger is released for the first time (a finger that wear hands
    back to the bearing and that is let go again later does not count twice)."""
    d = sim.data
    free = np.maximum.accumulate(np.floor(d["fingers_free"].to_numpy() + 0.5))
    return np.nonzero(np.diff(free) > 0.5)[0]


def _step_share(sim, half_window=15):
    """For each release: the largest one-sample pressure fall over the fall in +- 30 ms."""
    p = sim.data["cannon_pressure_true_Pa"].to_numpy()
    dp = np.diff(p)
    shares, falls = [], []
    for i in _release_events(sim):
        lo, hi = max(i - half_window, 0), min(i + half_window, len(dp))
        fall = p[lo] - p[hi]
        shares.append(-dp[lo:hi].min() / fall)
        falls.append(fall)
    return np.array(shares), np.array(falls)


def test_cannon_pressure_falls_stepwise_in_the_switched_run(switched):
    shares, falls = _step_share(switched)
    n_released = 18 - (switched.params.setup["clutch"]["starting_finger"] - 1)
    assert len(shares) == n_released
    assert np.all(falls > 0)
    assert np.all(shares > 0.6), shares  # most of each fall happens between two samples
    # and the pressure is zero once every finger is on the plate
    assert switched.data["cannon_pressure_true_Pa"].iloc[-1] == 0.0


def test_cannon_pressure_falls_smoothly_in_the_smooth_run(smooth, switched):
    shares, falls = _step_share(smooth)
    assert len(shares) == 18 - (smooth.params.setup["clutch"]["starting_finger"] - 1)
    # each fall is spread over samples (2 ms apart): no single-sample step, as the switched
    # run's, and most falls over several samples
    assert np.all(shares < 0.995) and np.median(shares) < 0.7, shares
    fall_smooth = -np.diff(smooth.data["cannon_pressure_true_Pa"].to_numpy()).min()
    _, falls_sw = _step_share(switched)
    steps_sw = -np.diff(switched.data["cannon_pressure_true_Pa"].to_numpy())
    # (the last fingers come in on the big sixth jet: the bearing is fast there and even the
    # smooth release takes only a few ms, so the largest smooth fall is most of a step)
    assert fall_smooth < 0.95 * np.median(falls_sw)
    assert fall_smooth < 0.8 * steps_sw.max()


def test_logged_pressure_lags_the_true_pressure(switched):
    d = switched.data
    tau = switched.params.car["cannon"]["sensor_lag_s"]
    i = int(_release_events(switched)[0]) + 1
    p_true = d["cannon_pressure_true_Pa"].to_numpy()
    p_log = d["cannon_pressure_Pa"].to_numpy()
    assert p_log[i] > p_true[i]  # the sensor has not caught up right after the step
    k = i + int(np.ceil(5 * tau * RATE_HZ))
    assert p_log[k] == pytest.approx(p_true[k], rel=0.02)  # after 5 lags it has


# -- smooth against switched -------------------------------------------------------------------

@pytest.mark.parametrize("metric", ["et_1320ft_s", "mph_1320ft", "et_60ft_s", "et_330ft_s"])
def test_sharp_smooth_matches_switched_within_1_percent(run, switched, metric):
    sharp = run(scale=0.1).metrics()
    ref = switched.metrics()
    assert sharp[metric] == pytest.approx(ref[metric], rel=0.01)


def test_smooth_converges_to_switched_with_sharpness(run, switched):
    ref = switched.metrics()
    errs = [abs(run(scale=s).metrics()["et_1320ft_s"] - ref["et_1320ft_s"]) for s in (1.0, 0.1)]
    assert errs[1] < errs[0]
    assert errs[1] / ref["et_1320ft_s"] < 0.005


@pytest.mark.parametrize("metric", ["et_1320ft_s", "mph_1320ft"])
def test_default_sharpness_smooth_matches_switched_within_half_a_percent(smooth, switched,
                                                                         metric):
    assert smooth.metrics()[metric] == pytest.approx(switched.metrics()[metric], rel=0.005)


# -- energy ------------------------------------------------------------------------------------

def _own_audit(sim):
    d = sim.data
    last, first = d.iloc[-1], d.iloc[0]
    stored = (last["kinetic_J"] - first["kinetic_J"]) + (last["spring_J"] - first["spring_J"])
    losses = sum(float(last[c]) for c in (
        "clutch_heat_J", "tyre_slip_loss_J", "aero_work_J", "rolling_work_J", "damping_loss_J",
        "final_drive_loss_J", "fuel_kinetic_J", "pitch_loads_work_J"))
    return float(last["engine_work_J"]), float(stored), losses


@pytest.mark.parametrize("formulation", ["smooth", "switched"])
def test_energy_audit_closes_within_half_a_percent(run, formulation):
    sim = run(formulation=formulation)
    work, stored, losses = _own_audit(sim)
    assert work > 1e7  # ~tens of MJ over a quarter mile
    assert abs(work - stored - losses) < 0.005 * work  # the criterion
    # and tight enough to miss no term: the smallest (damping, ~2e-5 of the work) must count
    assert abs(work - stored - losses) < 1e-4 * work
    assert abs(sim.metrics()["energy_residual"]) < 1e-4
    audit = energy_audit(sim.data)
    for term in ("clutch_heat_J", "tyre_slip_loss_J", "aero_work_J", "rolling_work_J",
                 "damping_loss_J", "final_drive_loss_J", "fuel_kinetic_J", "kinetic_J"):
        assert audit[term] >= 0.0, term


@given(prim=st.floats(0.0, 30.0), sec=st.floats(0.0, 20.0), start=st.integers(1, 18),
       preload=st.integers(0, 40), gear=st.floats(2.2, 4.0),
       t0=st.floats(0.1, 1.0), dt=st.floats(0.05, 0.5), jet=st.floats(0.1, 1.0))
@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_setup_finishes_and_closes_the_energy_audit(base, prim, sec, start, preload, gear,
                                                        t0, dt, jet):
    groups = [f["group"] for f in base.car["clutch"]["finger"]]
    ps = (base.set(PRIMARY, [prim if g == "primary" else sec for g in groups])
          .set("clutch.starting_finger", start).set("clutch.preload_half_turns", preload)
          .set("driveline.rear_gear_ratio", gear)
          .set("timers.fire_s", [t0 + i * dt for i in range(base.n_timers)])
          .set("timers.jet_diameter_mm", [jet] * base.n_timers))
    sim = model.simulate(ps, "smooth")
    m = sim.metrics()
    assert math.isfinite(m["et_1320ft_s"]) and 3.5 < m["et_1320ft_s"] < 12.0
    work, stored, losses = _own_audit(sim)
    assert abs(work - stored - losses) < 0.005 * work
    assert np.all(np.diff(sim.data["distance_m"].to_numpy()) >= -1e-9)
    assert sim.data["clamp_load_N"].min() >= 0.0


def test_energy_columns_are_cumulative(smooth):
    d = smooth.data
    for c in ("engine_work_J", "clutch_heat_J", "aero_work_J", "rolling_work_J"):
        assert np.all(np.diff(d[c].to_numpy()) >= -1e-6 * d[c].abs().max()), c


# -- setup effects -----------------------------------------------------------------------------

PRIMARY = "fingers.added_mass_g"


def _primaries(base, grams):
    added = list(base.setup["fingers"]["added_mass_g"])
    groups = [f["group"] for f in base.car["clutch"]["finger"]]
    return tuple(a + grams if g == "primary" else a for a, g in zip(added, groups, strict=True))


@pytest.mark.parametrize("formulation", ["smooth", "switched"])
def test_more_primary_weight_more_early_clamp_and_tyre_slip(run, base, formulation):
    ref = run(formulation=formulation)
    heavy = run(((PRIMARY, _primaries(base, 2.0)),), formulation)
    for t in (0.0, 0.1, 0.3):
        assert _at(heavy, "clamp_load_N", t) > _at(ref, "clamp_load_N", t), t
    assert _at(heavy, "tyre_slip", 0.3) > _at(ref, "tyre_slip", 0.3)
    # and the peak slip of the first second (once the car rolls) rises
    peak = [s.data[(s.data["time_s"] < 1.0) & (s.data["vehicle_speed_m_s"] > 2.0)][
        "tyre_slip"].max() for s in (ref, heavy)]
    assert peak[1] > peak[0]


def test_later_last_timer_later_last_fingers(run, base):
    """The sixth timer brings in fingers 17 and 18: fired 0.2 s later, they come in later (on
    this tune-up the clutch locks on 16 fingers, so the lock-up itself moves by less)."""
    n = base.n_timers
    t_last = base.setup["timers"]["fire_s"][-1]
    ref, later = run(), run(((f"timers.fire_s[{n}]", t_last + 0.2),))

    def all_free(sim):
        d = sim.data
        return float(d.time_s[d.fingers_free > base.n_fingers - 0.5].iloc[0])

    assert all_free(later) > all_free(ref) + 0.1
    assert later.metrics()["lockup_s"] >= ref.metrics()["lockup_s"]


def test_more_preload_less_clamp(run, base):
    n0 = base.setup["clutch"]["preload_half_turns"]
    ref = run()
    more = run((("clutch.preload_half_turns", n0 + 4),))
    pre = base.car["clutch"]["preload"]
    d_preload = pre["springs"] * pre["spring_rate_N_m"] * 4 * pre["compression_per_half_turn_m"]
    # at the hit (same state) the clamp falls by exactly the extra spring load: 1080 N
    assert _at(ref, "clamp_load_N", 0.0) - _at(more, "clamp_load_N", 0.0) == pytest.approx(
        d_preload, rel=1e-3)
    # in the first second too; later the engine speed (clamp ~ omega^2) runs its own course
    for t in (0.3, 1.0):
        assert _at(more, "clamp_load_N", t) < _at(ref, "clamp_load_N", t), t
    assert more.metrics()["lockup_s"] >= ref.metrics()["lockup_s"]


def test_a_run_without_the_energy_terms_is_the_same_run():
    """``energy=False`` (sweeps) leaves the quadratures out: the same trajectory (to the last
    bit on this machine; to rounding where a compiler fuses the two libraries' operations
    differently) and the same metrics, without the audit. Control: with them, the terms are
    there."""
    ps = model.ParameterSet.load()
    full = model.simulate(ps, jit=True)
    bare = model.simulate(ps, jit=True, energy=False)
    assert "engine_work_J" in full.columns and "engine_work_J" not in bare.columns
    for name in bare.columns:
        np.testing.assert_allclose(bare.columns[name], full.columns[name], rtol=1e-10,
                                   atol=1e-10, err_msg=name)
    m_full, m_bare = full.metrics(), bare.metrics()
    assert "energy_residual" in m_full and "energy_residual" not in m_bare
    assert set(m_full) - set(m_bare) == {"energy_residual"}
    for k, v in m_bare.items():
        if k != "wall_s":
            assert v == pytest.approx(m_full[k], rel=1e-9, abs=1e-9), k


def test_metrics_of_a_run_shorter_than_the_launch_window():
    """A run cut at 0.25 s (a fit's first window) has no engine speed after 0.3 s: nan, and
    the rest of its metrics."""
    m = model.simulate(model.ParameterSet.load(), t_end_s=0.25, jit=True).metrics(shake=False)
    assert math.isnan(m["engine_rpm_min_after_0_3s"]) and math.isnan(m["et_60ft_s"])
    assert 0.0 < m["peak_accel_g"] < 6.0
