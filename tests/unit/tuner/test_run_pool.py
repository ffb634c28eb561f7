"""The runs of a joint fit simulated by worker processes: the same residuals and Jacobian as
in this process, a run's Jacobian only in the columns that move it, and a worker killed
mid-fit costs nothing but time."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from tuner.identify import polish, run_pool


def test_workers_give_this_process_figures(joint):
    prob, sharp, z = joint
    R, w, xs, trajs = polish.simulate(prob, z, sharp)
    J = polish.simulated_jacobian(prob, z, sharp, trajs)
    with run_pool.attached(prob, 2) as pool:
        assert pool is not None and prob.extras["run_pool"] is pool
        R2, w2, xs2, trajs2 = polish.simulate(prob, z, sharp)
        J2 = polish.simulated_jacobian(prob, z, sharp, trajs2)
        assert all(t is None for t in trajs2)  # the trajectories stay with the workers
        assert pool.alive == [True, True] and not pool.errors  # and the workers did it all
    assert "run_pool" not in prob.extras
    assert not any(p.is_alive() for p in pool.procs)
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w2, w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J2, J, rtol=0, atol=1e-12)
    for a, b in zip(xs, xs2, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_a_run_is_not_moved_by_another_runs_timers(joint):
    prob, sharp, z = joint
    R, _, _, trajs = polish.simulate(prob, z, sharp)
    J = polish.simulated_jacobian(prob, z, sharp, trajs)
    names = [rn.data.name for rn in prob.runs]
    for r, rn in enumerate(prob.runs):
        rows = slice(rn.r_start, rn.r_start + len(rn.obs_idx))
        own = [k for k, f in enumerate(prob.free) if f.run == names[r]]
        other = [k for k, f in enumerate(prob.free) if f.run not in (None, names[r])]
        assert own and other
        assert np.all(J[rows][:, other] == 0.0)
        assert np.abs(J[rows][:, own]).max() > 0.0  # control: its own timers do move it


def test_a_killed_worker_leaves_the_same_figures(joint):
    prob, sharp, z = joint
    R, _, _, trajs = polish.simulate(prob, z, sharp)
    J = polish.simulated_jacobian(prob, z, sharp, trajs)
    with run_pool.attached(prob, 2) as pool:
        polish.simulate(prob, z, sharp)
        os.kill(pool.procs[1].pid, signal.SIGKILL)
        pool.procs[1].join()
        R2, _, _, t2 = polish.simulate(prob, z, sharp)
        J2 = polish.simulated_jacobian(prob, z, sharp, t2)
        assert pool.alive == [True, False]
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J2, J, rtol=0, atol=1e-12)


def test_a_worker_whose_step_raises_is_retired_and_the_fit_goes_on(joint, monkeypatch):
    """A worker's step that raises (its state, not the run: the same step passes here) costs
    the worker, not the fit. Control: a step that raises here too raises in full."""
    prob, sharp, z = joint
    R, _, _, trajs = polish.simulate(prob, z, sharp)
    J = polish.simulated_jacobian(prob, z, sharp, trajs)
    parent, real = os.getpid(), polish.simulate_run

    def broken_in_workers(*a, **kw):
        if os.getpid() != parent:
            raise MemoryError("worker out of memory")
        return real(*a, **kw)

    monkeypatch.setattr(polish, "simulate_run", broken_in_workers)
    with run_pool.attached(prob, 2) as pool:  # forked after the patch: the workers raise
        R2, _, _, t2 = polish.simulate(prob, z, sharp)
        J2 = polish.simulated_jacobian(prob, z, sharp, t2)
        assert pool.alive == [False, False]
        assert pool.errors == ["MemoryError: worker out of memory"] * 2
    np.testing.assert_allclose(R2, R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J2, J, rtol=0, atol=1e-12)

    def broken(*a, **kw):
        raise ValueError("a bad run")

    monkeypatch.setattr(polish, "simulate_run", broken)
    with run_pool.attached(prob, 2), pytest.raises(ValueError, match="a bad run"):
        polish.simulate(prob, z, sharp)


def test_no_workers_for_one_run_or_one_core():
    assert run_pool.usable_workers(1) == 0
    assert run_pool.usable_workers(6, requested=1) == 0
    assert run_pool.usable_workers(3, requested=8) == 3
