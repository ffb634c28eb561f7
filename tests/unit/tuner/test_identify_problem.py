"""Free-parameter groups, channel selection, write-back into the parameter files."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest

import model
from tuner.errors import UserError
from tuner.identify import problem
from tuner.identify.result import assign
from tuner.identify.synthetic import SyntheticRun


@pytest.fixture(scope="module")
def ps():
    return model.ParameterSet.load()


def test_groups_and_counts(ps):
    lay, _ = model.build_layout(ps)
    count = {g: len(problem.make_free([g], ps, lay)) for g in problem.GROUPS}
    assert count == {"finger_weights": 2, "finger_weights_each": 18, "finger_mass": 2,
                     "timers": 6,
                     "clutch_mu": 25, "aero": 6, "tyre": 3, "engine_multiplier": 10,
                     "sensor_lag": 1, "wear": 1, "track": 2, "hit": 1}
    hit = problem.make_free(["hit"], ps, lay)[0]
    assert hit.is_hit and hit.targets == [] and hit.scope == "setup" and hit.kind == "lin"
    fw = problem.make_free(["finger_weights"], ps, lay)
    assert [len(f.targets) for f in fw] == [6, 12] and all(f.is_factor for f in fw)
    assert all(f.kind == "lin" for f in problem.make_free(["timers"], ps, lay))
    with pytest.raises(UserError, match="unknown free group 'clutch'"):
        problem.make_free(["clutch"], ps, lay)


def test_smoothness_rows_vanish_on_linear_tables(ps):
    lay, _ = model.build_layout(ps)
    free = problem.make_free(["clutch_mu", "aero"], ps, lay)
    S = problem.smoothness_rows(free).toarray()
    assert S.shape == (5 * 3 + 5 * 3 + 3, len(free))
    z = np.zeros(len(free))
    for k, f in enumerate(free):
        if f.group == "clutch_mu":
            i, j = (int(s) for s in f.name.split("[")[1].rstrip("]").split(","))
            z[k] = 0.01 * i - 0.02 * j
        elif "downforce" in f.name:
            z[k] = 0.03 * int(f.name.split("[")[1].rstrip("]"))
    assert S @ z == pytest.approx(0.0, abs=1e-12)


def _run(t_end=2.0, **cols):
    t = np.linspace(0.0, t_end, int(t_end * 100) + 1)
    data = {"time_s": t, "engine_speed_rad_s": 800.0 + 0 * t,
            "driveshaft_speed_rad_s": 100.0 * t, **cols}
    return SyntheticRun("r", pd.DataFrame(data), (0.0, t_end))


def test_run_data_channels_and_errors(ps):
    d = problem.run_data(_run(throttle=np.ones(201)), ps)
    assert d.channels == ["engine_speed_rad_s", "driveshaft_speed_rad_s"]  # no throttle sigma
    assert d.sigma[0] == pytest.approx(125 * np.pi / 30)
    assert d.n_obs == 2 * 201
    with pytest.raises(UserError, match="outside the data"):
        problem.run_data(_run(), ps, window=(0.0, 3.0))
    with pytest.raises(UserError, match="empty"):
        problem.run_data(_run(), ps, window=(1.0, 0.5))
    bad = _run()
    bad.data.loc[5, "time_s"] = 0.0
    with pytest.raises(UserError, match="not strictly increasing"):
        problem.run_data(bad, ps)
    none = SyntheticRun("n", pd.DataFrame({"time_s": [0.0, 0.1, 0.2], "x": [1, 2, 3]}),
                        (0.0, 0.2))
    with pytest.raises(UserError, match="no measured channel"):
        problem.run_data(none, ps)


def test_thinning_keeps_a_slower_channel_whatever_the_window_start(ps):
    """A 50 Hz cannon on every other row of a 100 Hz log, thinned to 50 Hz from a window that
    starts on a row without it: the cannon keeps all its samples, the 100 Hz channels keep
    one in each 20 ms from t = 0, on the cannon's stamps after the first."""
    cannon = np.full(201, np.nan)
    cannon[::2] = 4.0e6
    run = _run(cannon_pressure_Pa=cannon)
    d = problem.run_data(run, ps, window=(0.05, 2.0), max_rate_hz=50.0)
    assert d.channels == ["engine_speed_rad_s", "driveshaft_speed_rad_s", "cannon_pressure_Pa"]
    assert list(np.isfinite(d.y).sum(axis=1)) == [99, 99, 98]  # 0.05, 0.06 ... 2.00 s
    assert np.isfinite(d.y[:, 1:]).all()  # from 0.06 s the channels share their stamps
    assert np.allclose(np.diff(d.t_s[1:]), 0.02)
    # control: the former stride over the union's rows from the window's first row (0.05 s)
    # lands only on rows without the cannon, which then dropped out of the fit
    rows = np.flatnonzero(run.data["time_s"].to_numpy() >= 0.05 - 1e-9)[::2]
    assert np.isfinite(cannon[rows]).sum() == 0


def test_thinning_is_at_most_the_rate_on_any_phase_or_drifting_clock(ps):
    """The cannon on the odd rows, or a logger clock 0.1 % slow stamped to the ms: never more
    than one sample in a 1 / max_rate_hz bin, none of the channel lost."""
    odd = np.full(201, np.nan)
    odd[1::2] = 4.0e6
    d = problem.run_data(_run(cannon_pressure_Pa=odd), ps, max_rate_hz=50.0)
    assert np.isfinite(d.y[2]).sum() == 100  # every one of its samples (0.01, 0.03, ...)
    t = np.round(np.arange(0, 400) * 0.00999, 3)  # ms stamps of a slow 100 Hz clock
    drift = SyntheticRun("drift", pd.DataFrame({"time_s": t, "engine_speed_rad_s": 800.0 + t}),
                         (0.0, float(t[-1])))
    for rate in (50.0, 30.0):
        d = problem.run_data(drift, ps, max_rate_hz=rate)
        bins = np.floor(d.t_s * rate + 1e-6)
        assert len(np.unique(bins)) == len(bins)  # one sample a bin at most
        assert len(bins) >= np.floor(t[-1] * rate)  # and every bin kept
        assert np.diff(d.t_s).max() < 2.0 / rate


def test_assign_writes_si_values_back_in_file_units(ps):
    docs = copy.deepcopy(ps.to_docs())
    assign(docs, "car.clutch.mu.value", 7, 0.5)  # row 2, column 3 of a 5 x 5 table
    assign(docs, "setup.fingers.added_mass_kg", 2, 0.015)
    assign(docs, "setup.timers.fire_s", 0, 0.45)
    assign(docs, "car.aero.drag_coefficient", 0, 0.8)
    assign(docs, "track.air_density_kg_m3", 0, 1.2)
    assert docs["car"]["clutch"]["mu"]["value"][1][2] == 0.5
    assert docs["setup"]["fingers"]["added_mass_g"][2] == pytest.approx(15.0)
    assert docs["setup"]["timers"]["fire_s"][0] == 0.45
    assert docs["car"]["aero"]["drag_coefficient"] == 0.8
    back = model.ParameterSet.from_docs(docs["car"], docs["setup"], docs["track"])
    assert back.air_density_kg_m3() == 1.2
    lay, p = model.build_layout(back)
    assert p[lay.offsets()["setup.fingers.added_mass_kg"]][2] == pytest.approx(0.015)
