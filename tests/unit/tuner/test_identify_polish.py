"""The polish on the simulated model: on a coarse mesh (large discretisation bias) it lowers the
cost a CVODES simulation gives, its residuals are those of an independent forward simulation,
and the residual RMS a polished fit reports are those of the fitted car simulated again."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import model
from tuner.identify import polish, problem, solve
from tuner.identify.fit import fit, run_params
from tuner.identify.synthetic import synthetic_run
from tuner.identify.transcription import outputs_at, simulate_states

TRUE_DRAG = 0.72


@pytest.fixture(scope="module")
def run():
    ps = model.ParameterSet.load()
    r = synthetic_run(ps.set("car.aero.drag_coefficient", TRUE_DRAG), t_end_s=0.6,
                      noise_seed=3)
    r.setup = ps.setup
    return r


@pytest.fixture(scope="module")
def solved(run):
    d = problem.run_data(run, run_params(run, None))
    prob = problem.build([d], ["timers", "aero", "finger_weights"], intervals_per_s=10,
                         start_refine_s=0.0)
    sol = solve.solve(prob, log=None)
    assert sol.success, sol.status
    return prob, sol


def _forward_cost(prob, z, sharp, t_model=None) -> float:
    """0.5 |R|^2 from transcription.simulate_states (its own CVODES) and the model outputs,
    the samples taken at ``t_model`` on the model's clock (default: the log's times)."""
    rn = prob.runs[0]
    d = rn.data
    p = prob.p_of(z, 0, sharp)
    t = d.t_s if t_model is None else t_model
    grid, back = np.unique(t, return_inverse=True)
    xs = simulate_states(rn.m, p, grid, rtol=1e-10, atol=1e-10)[:, back]
    ys = outputs_at(rn.m, xs, p, t)
    y = ys[[rn.m.outputs.index(c) for c in d.channels]].ravel(order="F")[rn.obs_idx]
    R = np.concatenate([(y - rn.ymeas) / rn.sig_vec,
                        z / np.array([f.prior_sd for f in prob.free]), prob.smooth_rows @ z])
    return 0.5 * float(R @ R)


def test_simulated_residuals_match_an_independent_simulation(solved):
    prob, sol = solved
    z = sol.w[: prob.n_z]
    R, w, xs, _ = polish.simulate(prob, z, sol.sharp)
    assert len(R) == len(np.asarray(prob.residual_fn(sol.w, sol.sharp)).ravel())
    assert 0.5 * R @ R == pytest.approx(_forward_cost(prob, z, sol.sharp), rel=1e-5)


def test_simulated_jacobian_matches_finite_differences(solved):
    """The trapezoidal forward sensitivities (1 ms steps) against central differences of the
    simulated residuals, column by column."""
    prob, sol = solved
    z = sol.w[: prob.n_z]
    R, _, _, trajs = polish.simulate(prob, z, sol.sharp)
    J = polish.simulated_jacobian(prob, z, sol.sharp, trajs)
    assert J.shape == (len(R), prob.n_z)
    eps = 1e-3
    for i in range(prob.n_z):
        e = np.zeros(prob.n_z)
        e[i] = eps
        col = (polish.simulate(prob, z + e, sol.sharp)[0]
               - polish.simulate(prob, z - e, sol.sharp)[0]) / (2 * eps)
        err = np.linalg.norm(J[:, i] - col) / np.linalg.norm(col)
        assert err < 0.01, (prob.free[i].name, err)


def test_polish_lowers_the_simulated_cost_on_a_coarse_mesh(solved):
    prob, sol = solved
    z = sol.w[: prob.n_z]
    pol = polish.polish(prob, z, sol.sharp)
    assert pol.improved, pol.line()
    # the collocation optimum, scored by the simulation, against the polished point
    assert pol.cost_start == pytest.approx(_forward_cost(prob, z, sol.sharp), rel=1e-5)
    assert pol.cost == pytest.approx(_forward_cost(prob, pol.z, sol.sharp), rel=1e-5)
    assert pol.cost < pol.cost_start - 1e-3 * abs(pol.cost_start)
    assert pol.J.shape == (prob.n_data + prob.n_z + prob.smooth_rows.shape[0], prob.n_z)


def test_polished_fit_reports_the_residuals_of_its_simulated_car(run):
    res = fit([run], "timers,aero,finger_weights", intervals_per_s=10, log=None)
    assert res.success and res.polished
    rf = res.runs[0]
    sim = model.simulate(rf.params, "smooth", t_end_s=0.6, rate_hz=100.0)
    for c, v in rf.rms.items():
        fitted = np.interp(rf.measured["time_s"], sim.data["time_s"], sim.data[c])
        rms = float(np.sqrt(np.nanmean((fitted - rf.measured[c].to_numpy()) ** 2)))
        assert rms == pytest.approx(v, rel=2e-3), c


def test_a_fitted_car_whose_simulation_departs_is_refused(run, monkeypatch, tmp_path):
    """When the simulated fitted car does not reproduce the fitted trajectory (on ref05 with
    the finger levers free, the collocation holds the car on the edge of tyre smoke while
    its simulation smokes: cost 3.3e6 against 378), the fit fails and writes no car."""
    from dataclasses import replace

    from tuner.errors import SolverError
    from tuner.identify import fit as fit_mod

    real = fit_mod.shooting_mod.shoot

    def departing(prob, z0, sharp, **kw):  # the refinement from the collocation optimum
        pol = real(prob, z0, sharp, **kw)
        if kw.get("coarse_first", True):  # the fallback's own shooting: left alone
            return pol
        return replace(pol, cost=1e3 * pol.cost_start, cost_start=1e3 * pol.cost_start)

    monkeypatch.setattr(fit_mod.shooting_mod, "shoot", departing)
    res = fit([run], "timers,aero", intervals_per_s=10, log=None, shooting=False)
    assert not res.success and res.status == "Simulation_Departs"
    assert res.warnings[0].startswith("NOT REPRODUCED") and "tyre slip" in res.warnings[0]
    out = tmp_path / "fitted.toml"
    with pytest.raises(SolverError, match="departs from the fitted trajectory"):
        res.write_car(out)
    assert not out.exists()


def test_a_departing_collocation_hands_over_to_single_shooting(run, monkeypatch):
    """With the fallback on, the same departure sends the fit to single shooting, which
    converges on the simulated model; the result says which solver won."""
    from dataclasses import replace

    from tuner.identify import fit as fit_mod

    real = fit_mod.shooting_mod.shoot

    def departing(prob, z0, sharp, **kw):  # the refinement from the collocation optimum
        pol = real(prob, z0, sharp, **kw)
        if kw.get("coarse_first", True):  # the fallback's own shooting: left alone
            return pol
        return replace(pol, cost=1e3 * pol.cost_start, cost_start=1e3 * pol.cost_start)

    monkeypatch.setattr(fit_mod.shooting_mod, "shoot", departing)
    res = fit([run], "timers,aero", intervals_per_s=10, log=None)
    assert res.success and res.status == "Shooting_Converged", res.status
    assert res.method.startswith("single shooting")


def test_departure_threshold():
    pol = polish.Polish(True, np.zeros(1), np.zeros(1), 1010.0, 1010.0, 0, 0.0, None)
    assert not pol.departs(1000.0)  # the discretisation bias: about 1 %
    assert pol.departs(600.0)


HIT_Z = 0.04  # a hit offset of +4 ms (z in units of 0.1 s)


@pytest.fixture(scope="module")
def hit_problem(run):
    d = problem.run_data(run, run_params(run, None))
    return problem.build([d], ["aero", "hit"], intervals_per_s=10, start_refine_s=0.0)


def test_a_hit_offset_runs_the_model_on_a_shifted_clock(hit_problem):
    """With the true hit 4 ms after the one found, the residuals are those of an independent
    simulation sampled at t - 4 ms, the samples before the hit held at the hit; the same
    simulation on the log's own clock (the old code, no offset) gives another cost."""
    prob = hit_problem
    sharp = problem.sharpness_vector(model.Sharpness())
    z = np.zeros(prob.n_z)
    z[prob.runs[0].hit_k] = HIT_Z
    assert prob.lbw[prob.runs[0].hit_k] == prob.ubw[prob.runs[0].hit_k] == 0.0  # collocation
    R = polish.simulate(prob, z, sharp)[0]
    tau = np.maximum(prob.runs[0].data.t_s - 0.1 * HIT_Z, 0.0)
    assert np.array_equal(prob.model_times(z, 0), tau)
    shifted = _forward_cost(prob, z, sharp, tau)
    assert 0.5 * R @ R == pytest.approx(shifted, rel=1e-5)
    assert abs(_forward_cost(prob, z, sharp) - shifted) > 0.05 * shifted


def test_the_hit_offsets_jacobian_column_matches_finite_differences(hit_problem):
    """dR/d offset = -dy/dt / sigma along the simulation, against central differences."""
    prob = hit_problem
    sharp = problem.sharpness_vector(model.Sharpness())
    k = prob.runs[0].hit_k
    z = np.zeros(prob.n_z)
    z[k] = HIT_Z
    _, _, _, trajs = polish.simulate(prob, z, sharp)
    J = polish.simulated_jacobian(prob, z, sharp, trajs)
    e = np.zeros(prob.n_z)
    e[k] = 1e-3
    col = (polish.simulate(prob, z + e, sharp)[0]
           - polish.simulate(prob, z - e, sharp)[0]) / 2e-3
    assert np.linalg.norm(J[:, k] - col) < 1e-3 * np.linalg.norm(col)
    assert np.linalg.norm(col) > 0.0


def test_a_mapped_sparse_output_times_a_matrix_on_its_nonzeros():
    """``_Buffered.times``: the nonzeros of n copies of a sparse output times the sparse map
    give each copy's dense product with M (the sensitivity equations' df/dp dp/dz)."""
    x = ca.SX.sym("x", 4)
    # a 3 x 4 Jacobian (not square, as df/dp is not), 6 of its 12 entries nonzero
    J = ca.jacobian(ca.vertcat(x[0] * x[1], ca.sin(x[2]) + x[3], x[0] ** 2 * x[3]), x)
    f = ca.Function("f", [x], [J])
    n = 7
    b = polish._Buffered(f.map(n), [(n, 3, 4)], f)
    X = np.random.default_rng(1).normal(size=(4, n))
    b.evaluate(X)
    M = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, -1.0], [0.0, 0.5]])
    got = (b.nonzeros(0, 2, 6) @ b.times(0, M)).reshape(4, 3, 2)
    want = b.dense(0, 2, 6) @ M
    np.testing.assert_allclose(got, want, rtol=1e-14)
    # control: the copies differ, and the dense Jacobians are the function's own
    np.testing.assert_allclose(b.dense(0, 3, 4)[0], np.asarray(f(X[:, 3])), rtol=1e-14)
    assert J.nnz() == 6
    assert not np.allclose(want[0], want[1])
