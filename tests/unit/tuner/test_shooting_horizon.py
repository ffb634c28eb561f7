"""A fit on a window of the data simulates only to the window's end (``polish.horizon``):
the rows it weighs and their Jacobian are those of the whole simulation, the rows after it
are zero, and the worker processes of a joint fit give the same figures."""

from __future__ import annotations

import numpy as np
import pytest

from tuner.identify import polish, problem, run_pool, shooting


def test_the_horizon_holds_every_weighed_row(joint):
    prob, _, _ = joint
    assert polish.horizon(prob, None) is None
    assert polish.horizon(prob, shooting.data_mask(prob, 99.0)) is None
    m = shooting.data_mask(prob, 0.6, 0.2)
    keep = polish.horizon(prob, m)
    for r, rn in enumerate(prob.runs):
        nch = rn.data.y.shape[0]
        n = len(rn.data.t_s)
        assert keep[r] is not None and 0 < keep[r] < n
        weighed = rn.obs_idx[m[rn.data_rows] != 0.0] // nch
        assert weighed.max() == keep[r] - 1  # the last weighed sample is the last one kept
        assert rn.data.t_s[keep[r] - 1] <= 0.6 < rn.data.t_s[min(keep[r], n - 1)]


def test_a_window_is_simulated_as_the_whole_run_up_to_its_end(joint):
    prob, sharp, z = joint
    m = shooting.data_mask(prob, 0.6, 0.2)
    keep = polish.horizon(prob, m)
    R, _, _, trajs = polish.simulate(prob, z, sharp)
    Rc, wc, _, tc = polish.simulate(prob, z, sharp, keep)
    J = polish.simulated_jacobian(prob, z, sharp, trajs)
    Jc = polish.simulated_jacobian(prob, z, sharp, tc, None, keep)
    assert all(c.shape[1] < f.shape[1] for c, f in zip(tc, trajs, strict=True))  # shorter
    for r, rn in enumerate(prob.runs):
        rows = prob.runs[r].data_rows
        kept = rn.obs_idx < keep[r] * rn.data.y.shape[0]
        np.testing.assert_allclose(Rc[rows][kept], R[rows][kept], rtol=0, atol=1e-5)
        np.testing.assert_allclose(Jc[rows][kept], J[rows][kept], rtol=0,
                                   atol=1e-6 * np.abs(J).max())
        assert np.all(Rc[rows][~kept] == 0.0) and np.all(Jc[rows][~kept] == 0.0)
        # control: the whole run has residuals and derivatives after the window
        assert np.abs(R[rows][~kept]).max() > 0.1 and np.abs(J[rows][~kept]).max() > 0.0
    n_rest = prob.n_z + prob.smooth_rows.shape[0]  # priors and smoothness: as ever
    np.testing.assert_allclose(Rc[-n_rest:], R[-n_rest:], rtol=0, atol=0)
    w = polish.simulate(prob, z, sharp)[1]
    ok = np.isfinite(wc)
    assert not ok.all() and ok[: prob.n_z].all()  # mesh states after the horizon: not made up
    np.testing.assert_allclose(wc[ok], w[ok], rtol=1e-6, atol=1e-6)
    assert [x.shape[1] for x in polish.simulate(prob, z, sharp, keep)[2]] == keep
    # the cost of the window, the one LM minimises, is the same either way (within the
    # integration's tolerance: 1.6e-9 relative here)
    assert 0.5 * np.sum((Rc * m) ** 2) == pytest.approx(0.5 * np.sum((R * m) ** 2), rel=1e-8)


def test_workers_give_the_same_window(joint):
    prob, sharp, z = joint
    keep = polish.horizon(prob, shooting.data_mask(prob, 0.6, 0.2))
    R, _, _, trajs = polish.simulate(prob, z, sharp, keep)
    J = polish.simulated_jacobian(prob, z, sharp, trajs, None, keep)
    with run_pool.attached(prob, 2) as pool:
        R2, _, _, t2 = polish.simulate(prob, z, sharp, keep)
        J2 = polish.simulated_jacobian(prob, z, sharp, t2, None, keep)
        R3, _, _, t3 = polish.simulate(prob, z, sharp)  # and the whole run after it
        J3 = polish.simulated_jacobian(prob, z, sharp, t3)
        polish.simulate(prob, z, sharp, keep)  # a window's trajectory is not the whole run's:
        J4 = polish.simulated_jacobian(prob, z, sharp, t3)  # simulated again for it
        assert pool.alive == [True, True] and not pool.errors  # the workers did it all
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J2, J, rtol=0, atol=1e-12)
    Rf, _, _, tf = polish.simulate(prob, z, sharp)
    np.testing.assert_allclose(R3, Rf, rtol=0, atol=1e-12)
    Jf = polish.simulated_jacobian(prob, z, sharp, tf)
    np.testing.assert_allclose(J3, Jf, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J4, Jf, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="trajectory"):  # in this process: refused
        polish.simulated_jacobian(prob, z, sharp, trajs)


def test_a_moving_hit_offset_moves_every_horizon(joint):
    """With the hit offset free, the samples move on the model's clock; a window's grid and
    sensitivities follow (at two offsets, cut against whole), and so does the offset's own
    Jacobian column."""
    prob0, sharp, _ = joint
    ds = [rn.data for rn in prob0.runs]
    prob = problem.build(ds, ["aero", "hit"], intervals_per_s=10, start_refine_s=0.0)
    m = shooting.data_mask(prob, 0.6, 0.05)
    keep = polish.horizon(prob, m)
    grids = []
    for offset_z in (0.04, -0.03):  # +4 ms, then -3 ms (z in units of 0.1 s)
        z = np.zeros(prob.n_z)
        for rn in prob.runs:
            z[rn.hit_k] = offset_z
        R, _, _, trajs = polish.simulate(prob, z, sharp)
        J = polish.simulated_jacobian(prob, z, sharp, trajs)
        Rc, _, _, tc = polish.simulate(prob, z, sharp, keep)
        Jc = polish.simulated_jacobian(prob, z, sharp, tc, None, keep)
        np.testing.assert_allclose(Rc * m, R * m, rtol=0, atol=1e-5)
        np.testing.assert_allclose(Jc * m[:, None], J * m[:, None], rtol=0,
                                   atol=1e-6 * np.abs(J).max())
        k = prob.runs[0].hit_k
        assert np.abs((J * m[:, None])[:, k]).max() > 0.0  # the offset moves the window
        grids.append(polish._cut_sim(prob, 0, polish._run_sim(prob, 0, z), keep[0]).grid)
    assert not np.array_equal(grids[0], grids[1])  # control: the window's grid did move


def test_a_windowed_lm_reports_the_cost_of_its_window(joint):
    prob, sharp, _ = joint
    m = shooting.data_mask(prob, 0.6, 0.2)
    out = shooting.lm(prob, np.zeros(prob.n_z), sharp, np.eye(prob.n_z), 4, 1e-6, None,
                      None, m)
    R = polish.simulate(prob, out.z, sharp)[0]  # the whole run at its end point
    assert out.cost == pytest.approx(0.5 * np.sum((R * m) ** 2), rel=1e-8)
    assert out.cost < out.cost_start
    assert out.J is None  # a window's Jacobian is no covariance of the whole fit
