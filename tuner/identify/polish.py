"""Polish a collocation fit on the simulated model.

The collocation optimum is the optimum of the discretised model: on a 20 ms mesh the finger
releases (a few ms each) are not resolved exactly, and scored by an accurate simulation its
cost sits 0.1-0.2 % above the true optimum. The polish removes that bias: damped Gauss-Newton
steps on the residuals of a CVODES simulation of the same smooth model (tolerance 1e-8). The
Jacobian comes from the forward sensitivity equations integrated by the trapezoidal rule in
1 ms steps along the simulated trajectory: 0.26 s for 49 parameters, where CasADi's CVODES
forward sensitivities take 10 s and a finite-difference Jacobian about 2 s. (The collocation's
own reduced Jacobian is not accurate enough: with it the polish stopped 0.04-0.15 % above the
optimum.) A fitted car whose simulation departs from the fitted trajectory is detected here
(``Polish.departs``) and refused by ``fit``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tuner import interrupt

from .problem import TIMER_GAP_S, Problem

SIM_RTOL = 1e-8
SIM_ATOL = 1e-9  # on the scaled states (order 1)
SENS_STEP_S = 1e-3  # trapezoidal steps of the sensitivity equations along the simulation
REFRESH_REL = 1e-4  # a first polish step that gains more than this (of the cost) moved far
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
    J: np.ndarray | None  # the simulated Jacobian (last taken)
    sample_states: list[np.ndarray] | None = None  # per run, scaled, at its sample times
    message: str = ""
    label: str = "polish on the simulated model"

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
        return (f"  {self.label}: cost {self.cost_start:.6g} -> "
                f"{self.cost:.6g} in {self.iterations} steps, {self.message}, "
                f"{self.wall_s:.2f} s")


def _run_sims(prob: Problem) -> list[_RunSim]:
    if "polish_sims" in prob.extras:
        return prob.extras["polish_sims"]
    sims = []
    for rn in prob.runs:
        m = rn.m
        tm, ts = rn.mesh.times_s(), rn.data.t_s
        fine = np.arange(0.0, tm[-1], SENS_STEP_S)
        grid = np.unique(np.round(np.concatenate([[0.0], fine, tm, ts]), 10))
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
             ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]] | None:
    """(R, w, states at the samples, trajectories) at ``z`` from CVODES simulations of every
    run: all residual rows in the order of ``prob.residual_fn``, the decision vector with the
    simulated (scaled) states on the mesh, per run the scaled states at its sample times and
    on its whole output grid. None when a simulation fails."""
    sims = _run_sims(prob)
    data, w_parts, at_samples, trajs = [], [z], [], []
    for r, (rn, sim) in enumerate(zip(prob.runs, sims, strict=True)):
        p = prob.p_of(z, r, sharp)
        x0 = np.asarray(rn.m.x0(p)).ravel() / rn.x_scale
        try:
            X = np.asarray(sim.integ(x0=x0, p=p)["xf"])
        except RuntimeError as exc:
            interrupt.reraise_if_interrupted(exc)  # CVODES stopped by Ctrl-C
            return None
        X = np.hstack([x0[:, None], X])
        if not np.all(np.isfinite(X)):
            return None
        d = rn.data
        Xs = X[:, sim.samp_idx]
        at_samples.append(Xs)
        trajs.append(X)
        Y = np.asarray(rn.yfun.map(len(d.t_s))(Xs, np.tile(p[:, None], (1, len(d.t_s))),
                                                d.t_s[None, :]))
        data.append((Y.ravel(order="F")[rn.obs_idx] - rn.ymeas) / rn.sig_vec)
        w_parts.append(X[:, sim.mesh_idx].ravel(order="F"))
    R = np.concatenate([*data, prob.prior_matrix() @ z, prob.smooth_rows @ z])
    return R, np.concatenate(w_parts), at_samples, trajs


def _sens_functions(prob: Problem, r: int, ns: int, n_grid: int, n_samples: int
                    ) -> tuple[ca.Function, ...]:
    """(df/dx, df/dz) of the scaled ODE mapped over the ``n_grid`` output times,
    (dy/dx, dy/dz) of the fitted outputs mapped over the samples, and dx0/dz, for run ``r``,
    as functions of (states, z, sharpness, times)."""
    key = f"polish_sens_{r}"
    if key not in prob.extras:
        from .solve import _p_sx

        rn = prob.runs[r]
        m, S = rn.m, ca.DM(rn.x_scale)
        zs, shs, p_sx = _p_sx(rn, prob.n_z, ns)
        xs, t = ca.SX.sym("xs", m.nx), ca.SX.sym("t")
        f = m.f(xs * S, p_sx, t) / S
        y = rn.yfun(xs, p_sx, t)
        x0 = m.x0(p_sx) / S
        prob.extras[key] = (
            ca.Function("fj", [xs, zs, shs, t], [ca.jacobian(f, xs), ca.jacobian(f, zs)]
                        ).map(n_grid),
            ca.Function("yj", [xs, zs, shs, t], [ca.jacobian(y, xs), ca.jacobian(y, zs)]
                        ).map(n_samples),
            ca.Function("x0j", [zs, shs], [ca.jacobian(x0, zs)]))
    return prob.extras[key]


_TRIPLETS: dict = {}


def _dense(M: ca.DM) -> np.ndarray:
    """A sparse DM as a numpy array, from its nonzeros (DM.full is 50x slower here); the
    sparsity's triplets are cached (the same pattern comes back at every call)."""
    sp_ = M.sparsity()
    key = (sp_.hash(), M.shape)
    if key not in _TRIPLETS:
        if len(_TRIPLETS) > 64:
            _TRIPLETS.clear()
        _TRIPLETS[key] = tuple(np.asarray(v, dtype=np.int64) for v in sp_.get_triplet())
    rows, cols = _TRIPLETS[key]
    out = np.zeros(M.shape)
    out[rows, cols] = np.asarray(M.nonzeros())
    return out


def simulated_jacobian(prob: Problem, z: np.ndarray, sharp: np.ndarray,
                       trajs: list[np.ndarray], basis: np.ndarray | None = None) -> np.ndarray:
    """dR/dz of the simulated residuals: the forward sensitivity equations
    dS/dt = f_x S + f_z, S(0) = dx0/dz, integrated by the trapezoidal rule along the CVODES
    trajectories (steps of at most SENS_STEP_S), then dy/dz = y_x S + y_z at the samples.
    All rows of ``prob.residual_fn``. With ``basis`` (n_z x k), dR/dy for z = z + basis y:
    only k sensitivity columns are integrated."""
    sims = _run_sims(prob)
    nz, ns = prob.n_z, len(sharp)
    Bz = np.eye(nz) if basis is None else np.asarray(basis, float)
    nk = Bz.shape[1]
    rows = []
    for r, (rn, sim, X) in enumerate(zip(prob.runs, sims, trajs, strict=True)):
        nx, d = rn.m.nx, rn.data
        FJ, YJ, X0J = _sens_functions(prob, r, ns, len(sim.grid), len(sim.samp_idx))
        n = len(sim.grid)
        A, B = (_dense(M) for M in FJ(X, z, sharp, sim.grid[None, :]))
        A = A.reshape(nx, n, nx).transpose(1, 0, 2)
        B = B.reshape(nx, n, nz).transpose(1, 0, 2) @ Bz
        h = np.diff(sim.grid)[:, None, None]
        eye = np.eye(nx)
        # (I - h/2 A_k+1) S_k+1 = (I + h/2 A_k) S_k + h/2 (B_k + B_k+1): S_k+1 = P_k S_k + Q_k
        inv = np.linalg.inv(eye - 0.5 * h * A[1:])
        P = inv @ (eye + 0.5 * h * A[:-1])
        Q = inv @ (0.5 * h * (B[:-1] + B[1:]))
        Sk = np.asarray(X0J(z, sharp)) @ Bz
        S_at = np.empty((n, nx, nk))
        S_at[0] = Sk
        for k in range(n - 1):
            Sk = P[k] @ Sk + Q[k]
            S_at[k + 1] = Sk
        ns_ = len(sim.samp_idx)
        Yx, Yz = (_dense(M) for M in YJ(X[:, sim.samp_idx], z, sharp, d.t_s[None, :]))
        nch = Yx.shape[0]
        Yx = Yx.reshape(nch, ns_, nx).transpose(1, 0, 2)
        Yz = Yz.reshape(nch, ns_, nz).transpose(1, 0, 2) @ Bz
        Jd = (Yx @ S_at[sim.samp_idx] + Yz).reshape(ns_ * nch, nk)  # (sample, channel) rows
        rows.append(Jd[rn.obs_idx] / rn.sig_vec[:, None])
    return np.vstack([*rows, prob.prior_matrix() @ Bz, prob.smooth_rows.toarray() @ Bz])


def _timers_ok(prob: Problem, z: np.ndarray) -> bool:
    """The timer order constraints of the NLP (each timer at least TIMER_GAP_S after the
    previous one and after the hit)."""
    for r, rn in enumerate(prob.runs):
        fire = prob.p_of(z, r)[rn.lay.offsets()["setup.timers.fire_s"]]
        if len(fire) and (fire[0] < TIMER_GAP_S - 1e-9
                          or np.any(np.diff(fire) < TIMER_GAP_S - 1e-9)):
            base = rn.p_base[rn.lay.offsets()["setup.timers.fire_s"]]
            if not np.allclose(fire, base):  # timers not free: the file's, not ours to judge
                return False
    return True


def polish(prob: Problem, z0: np.ndarray, sharp: np.ndarray, *, max_iter: int = 3,
           rel_tol: float = 1e-6) -> Polish:
    """Levenberg-Marquardt on the simulated residuals from ``z0``, with the simulated
    Jacobian (``simulated_jacobian``) taken at the start, taken again once after a first step
    that lowered the cost by more than ``REFRESH_REL`` of it, and else kept (a chord method:
    each further step costs one simulation). Converged when the predicted
    decrease of a full step is below ``rel_tol`` x the cost (far below one chi-square unit);
    stopped when no damped step lowers the simulated cost."""
    t0 = time.perf_counter()
    lo = np.array([f.lo for f in prob.free])
    hi = np.array([f.hi for f in prob.free])
    z = np.clip(np.asarray(z0, float), lo, hi)
    first = simulate(prob, z, sharp)
    if first is None:
        return Polish(False, z, np.array([]), np.inf, np.inf, 0, time.perf_counter() - t0,
                      None, None, "the simulation at the collocation optimum failed")
    R, w, xs, trajs = first
    cost = cost0 = 0.5 * float(R @ R)
    J = simulated_jacobian(prob, z, sharp, trajs)
    H = J.T @ J
    lam, steps, converged, msg = 1e-6, 0, False, ""
    for _ in range(max_iter):
        g = J.T @ R
        if at_minimum(z, g, H, lo, hi, cost, rel_tol):
            converged, msg = True, "converged"
            break
        accepted = False
        for _ in range(5):  # damping x100 each time: near the onset of tyre smoke only
            zt = _decrease(z, g, H, lam, lo, hi)[0]  # a short step keeps the car hooked up
            trial = simulate(prob, zt, sharp) if _timers_ok(prob, zt) else None
            if trial is not None and 0.5 * float(trial[0] @ trial[0]) < cost:
                z, (R, w, xs, trajs) = zt, trial
                drop, cost = cost - 0.5 * float(R @ R), 0.5 * float(R @ R)
                lam, accepted, steps = max(lam / 10.0, 1e-9), True, steps + 1
                if steps == 1 and drop > REFRESH_REL * cost:
                    J = simulated_jacobian(prob, z, sharp, trajs)
                    H = J.T @ J
                break
            lam *= 100.0
        if not accepted:
            msg = "no further decrease"
            break
    else:
        msg = f"stopped after {max_iter} steps"
    return Polish(converged, z, w, cost, cost0, steps, time.perf_counter() - t0, J, xs, msg)


def at_minimum(z: np.ndarray, g: np.ndarray, H: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               cost: float, rel_tol: float) -> bool:
    """A (lightly damped) Gauss-Newton step would gain less than ``rel_tol`` of the cost.
    A step whose model predicts a loss (a near-singular H, a step cut by the bounds) is no
    proof of a minimum."""
    pred = _decrease(z, g, H, 1e-8, lo, hi)[1]
    return 0.0 <= pred <= rel_tol * max(cost, 1.0)


def _decrease(z: np.ndarray, g: np.ndarray, H: np.ndarray, lam: float, lo: np.ndarray,
              hi: np.ndarray) -> tuple[np.ndarray, float]:
    """The damped Gauss-Newton point (inside the bounds) and the decrease the model predicts."""
    reg = lam * np.diag(np.maximum(np.diag(H), 1e-12)) + 1e-12 * np.eye(len(z))
    zt = np.clip(z - np.linalg.solve(H + reg, g), lo, hi)
    s = zt - z
    return zt, float(-(g @ s) - 0.5 * s @ H @ s)
