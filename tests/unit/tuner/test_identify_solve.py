"""The NLP pieces on a tiny problem: the assembled exact Hessian and constraint Jacobian
against CasADi's own AD, the homotopy path, and a converged small fit."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import model
from tuner.identify import problem, solve
from tuner.identify.fit import run_params
from tuner.identify.synthetic import synthetic_run


@pytest.fixture(scope="module")
def prob():
    ps = model.ParameterSet.load()
    run = synthetic_run(ps.set("car.aero.drag_coefficient", 0.72), t_end_s=0.6, noise_seed=3)
    run.setup = ps.setup
    d = problem.run_data(run, run_params(run, None))
    return problem.build([d], ["timers", "aero", "finger_weights"], intervals_per_s=20,
                         start_refine_s=0.05)


def test_assembled_derivatives_match_casadi(prob):
    ex = prob.extras
    base = problem.sharpness_vector(model.Sharpness())
    rng = np.random.default_rng(0)
    w = prob.w0 + 0.01 * rng.standard_normal(prob.w0.size)
    lam = rng.standard_normal(prob.lbg.size)
    lam_sym = ca.MX.sym("lam", prob.lbg.size)
    lag = 0.7 * prob.nlp["f"] + ca.dot(lam_sym, ex["g"])
    ref = ca.Function("ref", [ex["w"], ex["sharp"], lam_sym],
                      [ca.triu(ca.hessian(lag, ex["w"])[0]), ca.jacobian(ex["g"], ex["w"]),
                       ca.jacobian(ex["R"], ex["w"])])
    H_ref, J_ref, JR_ref = (np.array(M) for M in ref(w, base, lam))
    H = np.array(solve._exact_hessian(prob)(w, base, 0.7, lam))
    J = np.array(solve.constraint_jacobian(prob)(w, base)[1])
    JR = np.array(ca.Function("jr", [ex["w"], ex["sharp"]], [solve.residual_jacobian(prob)])(
        w, base))
    assert np.abs(JR - JR_ref).max() <= 1e-9 * np.abs(JR_ref).max()
    assert np.abs(H - H_ref).max() <= 1e-9 * np.abs(H_ref).max()
    assert np.abs(J - J_ref).max() <= 1e-9 * np.abs(J_ref).max()


def test_homotopy_runs_widest_first_after_a_failed_direct_solve(prob):
    lines = []
    sol = solve.solve(prob, hessian="gauss-newton", max_iter=2, homotopy=(3.0, 1.0),
                      log=lines.append)
    # direct from the simulation, again from the data, then the homotopy widest first
    assert [s.sharpness_factor for s in sol.stages][:3] == [1.0, 1.0, 3.0]
    assert any("from the data" in ln for ln in lines) and any("homotopy" in ln for ln in lines)
    assert not sol.success and sol.status == "Maximum_Iterations_Exceeded"


def test_small_fit_converges(prob):
    lines = []
    sol = solve.solve(prob, log=lines.append)
    assert sol.success, sol.status
    assert all(line.startswith("  ipopt") for line in lines)  # one line per stage


class _Scripted:
    """A stand-in for an IPOPT solver: each call returns the next scripted (status, cost),
    at a point that names the call."""

    def __init__(self, n_w: int, n_g: int, script: list[tuple[str, float]]):
        self.n_w, self.n_g, self.script, self.calls = n_w, n_g, script, 0
        self.last = {}

    def __call__(self, **args):
        status, cost = self.script[self.calls]
        self.calls += 1
        self.last = {"return_status": status, "iter_count": 4}
        return {"x": np.full(self.n_w, float(self.calls)), "f": cost,
                "lam_g": np.zeros(self.n_g), "lam_x": np.zeros(self.n_w)}

    def stats(self):
        return self.last


def test_an_exact_stage_that_climbs_leaves_the_gauss_newton_point(prob, monkeypatch):
    def solved(script):
        fake = _Scripted(prob.w0.size, prob.lbg.size, script)
        monkeypatch.setattr(solve, "make_solver", lambda *a, **k: fake)
        lines = []
        sol = solve.solve(prob, homotopy=(), log=lines.append, w0=prob.w0, iter_budget=8,
                          extend=False)
        return sol, lines

    # Gauss-Newton to cost 900, then the exact Hessian climbs to 3000 without converging
    sol, lines = solved([("Maximum_Iterations_Exceeded", 900.0),
                         ("Maximum_Iterations_Exceeded", 3000.0)])
    assert np.all(sol.w == 1.0)  # the first call's point: Gauss-Newton's
    assert sol.cost_collocation == 900.0 and sol.status == "Maximum_Iterations_Exceeded"
    assert sum(st.iterations for st in sol.stages) == 8  # the two calls' 4 + 4, once
    assert any("ended above the Gauss-Newton point" in ln for ln in lines)
    # control: an exact stage that falls, converged or not, is where the solve goes on
    sol, lines = solved([("Maximum_Iterations_Exceeded", 900.0),
                         ("Maximum_Iterations_Exceeded", 850.0)])
    assert np.all(sol.w == 2.0) and not any("ended above" in ln for ln in lines)
    assert sol.cost_collocation == 850.0


def _climb_stops(fs) -> list[int]:
    cb = solve._ClimbStop(2, 1, 0)
    out = []
    for f in fs:
        out.append(int(cb.eval([ca.DM.zeros(2), ca.DM(f), ca.DM.zeros(1), ca.DM.zeros(2),
                                ca.DM.zeros(1), ca.DM.zeros(0)])[0]))
    return out


def test_the_climb_rule_stops_after_three_iterations_above_one_and_a_half_the_start():
    # SYNTHETIC campaign run camp11's exact stage: 909.7 at its start, then climbing
    assert _climb_stops([909.7, 1383.5, 1274.0, 1256.2, 1732.1, 3832.9, 3344.4]) == \
        [0, 0, 0, 0, 0, 0, 1]
    # controls: two iterations above, then back below, and a stage that falls, go on
    assert _climb_stops([900.0, 1400.0, 1400.0, 1300.0, 1400.0, 1400.0, 1000.0]) == [0] * 7
    assert _climb_stops([900.0, 850.0, 700.0, 650.0, 640.0]) == [0] * 5


def test_the_climb_stop_judges_a_climb_by_the_simulated_cost_of_the_start():
    # min x^2 subject to x^3 = 1000 from x = 0.1: the objective climbs from 0.01 to 100 as
    # IPOPT restores feasibility. Against the feasible cost of the start's parameters (here
    # 100: what simulating them gives) that is no climb: the solve runs to its solution
    x = ca.MX.sym("x")
    nlp = {"x": x, "f": x**2, "g": x**3 - 1000.0}
    cb = solve._ClimbStop(1, 1, 0)
    s = ca.nlpsol("toy", "ipopt", nlp, {"ipopt.print_level": 0, "ipopt.sb": "yes",
                                       "print_time": False, "iteration_callback": cb})

    def run(reference):
        cb.reset(reference)
        r = s(x0=0.1, lbg=0.0, ubg=0.0)
        return s.stats()["return_status"], s.stats()["iter_count"], float(r["x"])

    status, its_free, x_end = run(100.0)
    assert status == "Solve_Succeeded" and x_end == pytest.approx(10.0) and not cb.stopped
    # against a start whose simulation fits at 1.0 the same path climbs: stopped after
    # CLIMB_ITERS iterations above 1.5
    status, its, _ = run(1.0)
    assert status == "User_Requested_Stop" and cb.stopped and its == solve.CLIMB_ITERS
    assert its_free > its
    # and with no simulation (None) the objective's own start is the yardstick
    assert run(None)[0] == "User_Requested_Stop"


class _Climbing(_Scripted):
    """A scripted solver that feeds its iteration callback (when it was given one) a
    climbing objective and stops when the callback asks."""

    def __init__(self, n_w, n_g, script, callback, trace):
        super().__init__(n_w, n_g, script)
        self.callback, self.trace = callback, trace

    def __call__(self, **args):
        out = super().__call__(**args)
        if self.callback is not None:
            for k, f in enumerate(self.trace):
                ret = self.callback.eval([ca.DM.zeros(self.n_w), ca.DM(f),
                                          ca.DM.zeros(self.n_g), ca.DM.zeros(self.n_w),
                                          ca.DM.zeros(self.n_g), ca.DM.zeros(
                                              self.callback.n["lam_p"])])
                if int(ret[0]):
                    self.last = {"return_status": "User_Requested_Stop", "iter_count": k}
                    out["f"] = f
                    break
        return out


def test_solve_hands_the_climb_stop_to_its_exact_stages_against_the_simulated_start(
        prob, monkeypatch):
    def solved(simulated_cost):
        made = []

        def make(prob_, kind, its, extra=None, casadi_opts=None):
            cb = (casadi_opts or {}).get("iteration_callback")
            made.append((kind, cb is not None))
            return _Climbing(prob.w0.size, prob.lbg.size, [
                ("Maximum_Iterations_Exceeded", 900.0),
                ("Maximum_Iterations_Exceeded", 1800.0)][len(made) - 1:], cb,
                [900.0, 1400.0, 1600.0, 1700.0, 1800.0])

        monkeypatch.setattr(solve, "make_solver", make)
        # the stage start's parameters simulated: a residual of cost simulated_cost
        monkeypatch.setattr(solve.polish_mod, "simulate", lambda p, z, s: (
            np.array([np.sqrt(2.0 * simulated_cost)]), None, None, None))
        sol = solve.solve(prob, homotopy=(), log=None, w0=prob.w0, iter_budget=8,
                          extend=False)
        return sol, made

    # against a start that simulates at 1000 the objective stays above 1500 for three
    # iterations: stopped, the Gauss-Newton point kept; only the exact stage had the callback
    sol, made = solved(1000.0)
    assert made == [("gauss-newton", False), ("exact", True)]
    assert [st.status for st in sol.stages][:2] == ["Maximum_Iterations_Exceeded",
                                                    "Stopped_Climbing"]
    assert np.all(sol.w == 1.0)
    # one point a stage: the kept stage's is the Gauss-Newton point it holds
    assert len(sol.points) == len(sol.stages) == 3
    np.testing.assert_array_equal(sol.points[2], sol.points[0])
    # control: against a start that simulates at 1200 (a yardstick of 1800) it is no climb
    sol, _ = solved(1200.0)
    assert "Stopped_Climbing" not in [st.status for st in sol.stages]
