"""Radau collocation pieces: derivative matrix, sample interpolation, defects on a CVODES run."""

from __future__ import annotations

import numpy as np
import pytest

import model
from tuner.identify import transcription as tr


@pytest.mark.parametrize("degree", [2, 3, 4])
def test_radau_derivative_is_exact_for_polynomials(degree):
    tau, C = tr.radau(degree)
    assert tau[0] == 0.0 and tau[-1] == pytest.approx(1.0)
    coef = np.arange(1.0, degree + 2.0)  # a polynomial of the basis degree
    vals = np.polyval(coef, tau)
    dvals = np.polyval(np.polyder(coef), tau)
    assert vals @ C == pytest.approx(dvals, abs=1e-10)


def test_sample_matrix_interpolates_the_polynomial():
    mesh = tr.Mesh(0.0, 1.0, 4, 3)
    t_pts = mesh.times_s()
    assert t_pts.size == mesh.n_points == 13
    f = lambda t: 2.0 + t - 3.0 * t**2 + t**3  # noqa: E731  cubic: exact in every interval
    t_s = np.array([0.0, 0.01, 0.2, 0.25, 0.61, 0.999, 1.0])
    W = mesh.sample_matrix(t_s)
    assert np.asarray(W.sum(axis=0)).ravel() == pytest.approx(1.0)
    assert f(t_pts) @ W.toarray() == pytest.approx(f(t_s), abs=1e-12)
    with pytest.raises(ValueError):
        mesh.sample_matrix(np.array([1.5]))


def test_collocation_defects_are_small_on_the_cvodes_trajectory():
    ps = model.ParameterSet.load()
    lay, p = model.build_layout(ps, model.Sharpness.collocation())  # the widths it solves at
    m = model.build_model(lay, "smooth")
    mesh = tr.Mesh(0.0, 1.0, 50, 3, start_s=0.1)
    assert mesh.h_s[0] == pytest.approx(2e-3) and mesh.h_s[-1] == pytest.approx(0.02, rel=0.1)
    xs = tr.simulate_states(m, p, mesh.times_s())
    scale = np.maximum(np.abs(xs).max(axis=1), tr.STATE_SCALE_FLOOR)
    F = tr.interval_function(m, len(p), mesh, scale)
    cols = mesh.interval_columns()
    Xs = xs / scale[:, None]
    res = np.array([np.asarray(F(Xs[:, cols[k]], p, mesh.edges[k], mesh.h_s[k])) for k in
                    range(mesh.intervals)])
    # defects relative to the state scale per interval: a few 1e-3 at the finger releases,
    # far smaller elsewhere
    assert np.median(np.abs(res)) < 1e-5
    assert np.abs(res).max() < 0.1


def test_outputs_at_a_grid_longer_than_a_chunk_are_the_pointwise_outputs():
    # outputs_at maps the outputs over OUTPUTS_CHUNK points and pads the last chunk: every
    # column must be the model's own output at that point, the padding never read
    ps = model.ParameterSet.load()
    lay, p = model.build_layout(ps, model.Sharpness())
    m = model.build_model(lay, "smooth")
    n = 2 * tr.OUTPUTS_CHUNK + 37
    t = np.linspace(0.0, 2.0, n)
    xs = tr.simulate_states(m, p, t)
    ys = tr.outputs_at(m, xs, p, t)
    assert ys.shape == (m.y.size1_out(0), n)
    for k in (0, tr.OUTPUTS_CHUNK - 1, tr.OUTPUTS_CHUNK, n - 38, n - 1):
        one = np.asarray(m.y(xs[:, k], p, t[k])).ravel()
        np.testing.assert_array_equal(ys[:, k], one)
    assert len(set(np.round(ys[0, -40:], 12))) > 1  # the last chunk's columns differ


def test_outputs_at_named_outputs_are_those_rows_of_all_outputs():
    ps = model.ParameterSet.load()
    lay, p = model.build_layout(ps, model.Sharpness())
    m = model.build_model(lay, "smooth")
    t = np.linspace(0.0, 3.0, tr.OUTPUTS_CHUNK + 5)
    xs = tr.simulate_states(m, p, t)
    every = tr.outputs_at(m, xs, p, t)
    names = ("fingers_free", m.outputs[0])
    some = tr.outputs_at(m, xs, p, t, names)
    np.testing.assert_array_equal(some, every[[m.outputs.index(c) for c in names]])
    assert np.ptp(some[0]) > 1.0  # fingers let go over these 3 s
