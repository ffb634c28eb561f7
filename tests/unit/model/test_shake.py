"""Shake margin of the dragster (model.shake)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import model
from model import shake


@pytest.fixture(scope="module")
def base():
    return model.ParameterSet.load()


@pytest.fixture(scope="module")
def sim(base):
    return model.simulate(base)


def test_rebuilt_states_reproduce_every_output(sim):
    X = shake.states_of(sim)
    m = model.build_model(sim.layout, "smooth")
    Y = np.asarray(m.y.map(X.shape[1])(X, sim.p, sim.data.time_s.to_numpy()[None, :]))
    for k, name in enumerate(m.outputs):
        ref = sim.data[name].to_numpy()
        assert np.allclose(Y[k], ref, rtol=1e-6, atol=1e-6 * (1 + np.abs(ref).max())), name


def test_default_margin_is_computed_while_slipping(base, sim):
    r = shake.shake_margin_of(sim)
    assert np.isfinite(r.margin) and -1.0 < r.margin < 1.0
    lock = sim.metrics()["lockup_s"]
    assert 0.0 < r.time_s <= lock + 0.2
    assert r.frequency_hz > 1.0
    assert shake.shake_margin(base, sim) == r.margin


def test_margin_is_a_low_frequency_tyre_shake_mode(sim):
    """The margin's mode is the chassis bounce / tyre wrap-up band, never a shaft mode."""
    r = shake.shake_margin_of(sim)
    assert 1.0 < r.frequency_hz < shake.SHAKE_BAND_HZ
    assert np.all(r.frequencies_hz[np.isfinite(r.least_damping)] < shake.SHAKE_BAND_HZ)


def test_margin_is_cheap_beyond_the_simulation(sim):
    shake.shake_margin_of(sim)  # builds and caches the mapped Jacobian
    t0 = time.perf_counter()
    for _ in range(5):
        shake.shake_margin_of(sim)
    assert (time.perf_counter() - t0) / 5 < 0.05


def test_modes_at_excludes_rigid_body_and_integrators(sim):
    md = shake.modes_at(sim, 1.0)
    assert md.n >= 1 and len(md.state_names) == len(shake.VIBRATING)
    assert np.all(md.frequency_hz > 0.5)


def test_the_jacobian_is_built_once_per_model_for_any_count_of_instants(base, sim):
    """Two runs slipping over different numbers of instants: one symbolic Jacobian, two maps
    of it; the margin of each equals the one from a Jacobian built afresh for it."""
    other = model.simulate(base.set("engine.launch_rpm", 5000.0))
    shake._point_jacobian.cache_clear()
    shake._reduced_jacobian.cache_clear()
    a, b = shake.shake_margin_of(sim), shake.shake_margin_of(other)
    assert len(a.times_s) != len(b.times_s)  # the control: the counts do differ
    assert shake._point_jacobian.cache_info().misses == 1
    assert shake._reduced_jacobian.cache_info().misses == 2
    shake._point_jacobian.cache_clear()
    shake._reduced_jacobian.cache_clear()
    assert shake.shake_margin_of(other).margin == b.margin
