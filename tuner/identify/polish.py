"""Polish a collocation fit on the simulated model.

The collocation optimum is the optimum of the discretised model: on a 20 ms mesh the finger
releases (a few ms each) are not resolved exactly, and scored by an accurate simulation its
cost sits 0.1-0.2 % above the true optimum. The polish removes that bias: damped Gauss-Newton
steps on the residuals of a CVODES simulation of the same smooth model (tolerance 1e-8), with
the collocation's reduced Jacobian (states eliminated through the collocation equations at
the simulated states) as the sensitivity, corrected by Broyden rank-one updates from what each
trial simulation shows. The Jacobian costs one sparse factorisation, not one simulation per
parameter (CVODES forward sensitivities of the 41-parameter benchmark take 10 s, a finite
difference Jacobian 1.7 s), so each step costs about one simulation and one solve. The
approximate Jacobian leaves part of the bias: on the smooth-model benchmark run the polish
takes the simulated cost from 1542.77 to 1540.17 where the exact optimum is 1539.89.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .covariance import reduced_jacobian
from .problem import TIMER_GAP_S, Problem

SIM_RTOL = 1e-8
SIM_ATOL = 1e-9  # on the scaled states (order 1)
# The simulated fitted car departs from the fitted trajectory when its cost exceeds the
# collocation optimum's by this factor plus this margin (a fit that reproduces the run is
# within 1 %: the bias of the discretisation).
DEPART_FACTOR = 1.5
DEPART_MARGIN = 10.0


@dataclass
class _RunSim:
    integ: ca.Function  # scaled x0, p -> scaled states on grid[1:]
    grid: np.ndarray  # output times, grid[0] = 0 (the hit)
    mesh_idx: np.ndarray  # grid positions of the mesh's state columns
    samp_idx: np.ndarray  # grid positions of the sample times


@dataclass
class Polish:
    """Outcome of ``polish``."""

    converged: bool
    z: np.ndarray
    w: np.ndarray  # z, then the simulated (scaled) states at the mesh points
    cost: float  # 0.5 |R|^2 of the simulation
    cost_start: float
    iterations: int  # accepted steps
    wall_s: float
    J: np.ndarray | None  # the collocation's reduced Jacobian at the end point
    sample_states: list[np.ndarray] | None = None  # per run, scaled, at its sample times
    message: str = ""

    @property
    def improved(self) -> bool:
        return bool(np.isfinite(self.cost) and self.cost < self.cost_start)

    def departs(self, cost_collocation: float) -> bool:
        """The simulation of the fitted car does not reproduce the fitted trajectory (the
        collocation held an unstable path, e.g. on the edge of tyre smoke)."""
        return not (self.cost <= DEPART_FACTOR * cost_collocation + DEPART_MARGIN)

    def peak(self, prob: Problem, output: str, sharp: np.ndarray) -> float:
        """The largest value of a model output over the simulated samples of all runs."""
        from .transcription import outputs_at

        if not self.sample_states:
            return float("nan")
        out = []
        for r, (rn, xs) in enumerate(zip(prob.runs, self.sample_states, strict=True)):
            ys = outputs_at(rn.m, xs * rn.x_scale[:, None], prob.p_of(self.z, r, sharp),
                            rn.data.t_s)
            out.append(float(np.nanmax(ys[rn.m.outputs.index(output)])))
        return max(out)

    def line(self) -> str:
        return (f"  polish on the simulated model: cost {self.cost_start:.6g} -> "
                f"{self.cost:.6g} in {self.iterations} steps, {self.message}, "
                f"{self.wall_s:.2f} s")


def _run_sims(prob: Problem) -> list[_RunSim]:
    if "polish_sims" in prob.extras:
        return prob.extras["polish_sims"]
    sims = []
    for rn in prob.runs:
        m = rn.m
        tm, ts = rn.mesh.times_s(), rn.data.t_s
        grid = np.unique(np.round(np.concatenate([[0.0], tm, ts]), 10))
        S = ca.DM(rn.x_scale)
        xs = ca.SX.sym("xs", m.nx)
        p = ca.SX.sym("p", len(rn.p_base))
        t = ca.SX.sym("t")
        dae = {"x": xs, "p": p, "t": t, "ode": m.f(xs * S, p, t) / S}
        integ = ca.integrator(f"polish_{rn.data.name}", "cvodes", dae, 0.0, list(grid[1:]),
                              {"reltol": SIM_RTOL, "abstol": SIM_ATOL,
                               "max_num_steps": 200000})
        pos = {v: k for k, v in enumerate(grid)}
        sims.append(_RunSim(integ, grid,
                            np.array([pos[v] for v in np.round(tm, 10)]),
                            np.array([pos[v] for v in np.round(ts, 10)])))
    prob.extras["polish_sims"] = sims
    return sims


def simulate(prob: Problem, z: np.ndarray, sharp: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]] | None:
    """(R, w, states at the samples) at ``z`` from CVODES simulations of every run: all
    residual rows in the order of ``prob.residual_fn``, the decision vector with the
    simulated (scaled) states on the mesh, and per run the scaled states at its sample
    times. None when a simulation fails."""
    sims = _run_sims(prob)
    data, w_parts, at_samples = [], [z], []
    for r, (rn, sim) in enumerate(zip(prob.runs, sims, strict=True)):
        p = prob.p_of(z, r, sharp)
        x0 = np.asarray(rn.m.x0(p)).ravel() / rn.x_scale
        try:
            X = np.asarray(sim.integ(x0=x0, p=p)["xf"])
        except RuntimeError:
            return None
        X = np.hstack([x0[:, None], X])
        if not np.all(np.isfinite(X)):
            return None
        d = rn.data
        Xs = X[:, sim.samp_idx]
        at_samples.append(Xs)
        Y = np.asarray(rn.yfun.map(len(d.t_s))(Xs, np.tile(p[:, None], (1, len(d.t_s))),
                                                d.t_s[None, :]))
        data.append((Y.ravel(order="F")[rn.obs_idx] - rn.ymeas) / rn.sig_vec)
        w_parts.append(X[:, sim.mesh_idx].ravel(order="F"))
    sd = np.array([f.prior_sd for f in prob.free])
    R = np.concatenate([*data, z / sd, prob.smooth_rows @ z])
    return R, np.concatenate(w_parts), at_samples


def _timers_ok(prob: Problem, z: np.ndarray) -> bool:
    """The timer order constraints of the NLP (each timer at least TIMER_GAP_S after the
    previous one and after the hit)."""
    for r, rn in enumerate(prob.runs):
        fire = prob.p_of(z, r)[rn.lay.offsets()["setup.timers.fire_s"]]
        if len(fire) and (fire[0] < TIMER_GAP_S - 1e-9
                          or np.any(np.diff(fire) < TIMER_GAP_S - 1e-9)):
            base = rn.p_base[rn.lay.offsets()["setup.timers.fire_s"]]
            if not np.allclose(fire, base):  # the file's own timers are not ours to judge
                return False
    return True


def polish(prob: Problem, z0: np.ndarray, sharp: np.ndarray, *, max_iter: int = 12,
           rel_tol: float = 1e-6, broyden: bool = True) -> Polish:
    """Levenberg-Marquardt on the simulated residuals from ``z0``, with the collocation's
    reduced Jacobian at the simulated states (plus the Broyden corrections). Converged when
    the predicted decrease of a full step is below ``rel_tol`` x the cost (far below one
    chi-square unit); stopped when no damped step lowers the simulated cost."""
    t0 = time.perf_counter()
    lo = np.array([f.lo for f in prob.free])
    hi = np.array([f.hi for f in prob.free])
    z = np.clip(np.asarray(z0, float), lo, hi)
    first = simulate(prob, z, sharp)
    if first is None:
        return Polish(False, z, np.array([]), np.inf, np.inf, 0, time.perf_counter() - t0,
                      None, None, "the simulation at the collocation optimum failed")
    R, w, xs = first
    cost = cost0 = 0.5 * float(R @ R)
    lam, steps, converged, msg = 1e-6, 0, False, ""
    C = np.zeros((len(R), len(z)))  # Broyden correction of the collocation's Jacobian
    Jc = reduced_jacobian(prob, w, sharp)
    J = Jc.copy()
    for _ in range(max_iter):
        g, H = J.T @ R, J.T @ J
        if _decrease(z, g, H, 0.0, lo, hi)[1] <= rel_tol * max(cost, 1.0):
            converged, msg = True, "converged"
            break
        accepted = False
        for _ in range(4):  # damping x10 each time; beyond x1e3 the step is too short
            zt = _decrease(z, g, H, lam, lo, hi)[0]
            trial = simulate(prob, zt, sharp) if _timers_ok(prob, zt) else None
            if trial is None:
                lam *= 10.0
                continue
            if broyden:  # what the simulation says J s should be (a rank-one correction)
                st = zt - z
                dJ = np.outer(trial[0] - R - J @ st, st) / max(float(st @ st), 1e-300)
                C, J = C + dJ, J + dJ
            if 0.5 * float(trial[0] @ trial[0]) < cost:
                z, (R, w, xs) = zt, trial
                cost = 0.5 * float(R @ R)
                lam, accepted, steps = max(lam / 10.0, 1e-9), True, steps + 1
                break
            lam *= 10.0
            g, H = J.T @ R, J.T @ J
        if not accepted:
            msg = "no further decrease"
            break
        Jc = reduced_jacobian(prob, w, sharp)
        J = Jc + C
    else:
        msg = f"not converged in {max_iter} steps"
    return Polish(converged, z, w, cost, cost0, steps, time.perf_counter() - t0, Jc, xs, msg)


def _decrease(z: np.ndarray, g: np.ndarray, H: np.ndarray, lam: float, lo: np.ndarray,
              hi: np.ndarray) -> tuple[np.ndarray, float]:
    """The damped Gauss-Newton point (inside the bounds) and the decrease the model predicts."""
    reg = lam * np.diag(np.maximum(np.diag(H), 1e-12)) + 1e-12 * np.eye(len(z))
    zt = np.clip(z - np.linalg.solve(H + reg, g), lo, hi)
    s = zt - z
    return zt, float(-(g @ s) - 0.5 * s @ H @ s)
