"""Solve the collocation NLP with IPOPT: exact Hessian or Gauss-Newton, with a homotopy on the
sharpness of the smooth model when the direct solve fails. One summary line per stage."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import model
from tuner import interrupt

from . import polish as polish_mod
from .polish import Polish
from .problem import Problem, sharpness_vector

OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
HOPELESS_COST = 20.0  # cost per observation after Gauss-Newton beyond which polishing is futile
# Budgets are counted in IPOPT iterations, so that a fit gives the same result on a fast
# machine, a slow one or a loaded one (a batch worker beside another): a wall-time budget
# made the growing-window stages stop at different points under load and the fit end in
# another basin. The wall caps are only a safety net against a pathological stage.
COLLOCATION_MAX_ITER = 25  # IPOPT iterations of all stages of one solve() together
# ... extended, at most EXTEND_MAX times by COLLOCATION_MAX_ITER more, while the exact-Hessian
# stage ends on its iteration limit with the cost still falling by more than EXTEND_REL over
# its iterations (camp11 of the campaign stopped at 847 after falling from 1023 in 17
# iterations; single shooting from there did not converge in 60 Jacobians) [ours]
EXTEND_MAX = 2
EXTEND_REL = 0.01
STAGE_WALL_S = 300.0  # safety net: IPOPT wall-time cap per stage
# An exact-Hessian stage warm-started from the Gauss-Newton point is a polish. That point is
# often infeasible (its defects unmet), and restoring feasibility raises the objective; but
# the model simulated at the point's parameters is a feasible trajectory of known cost. Once
# the objective has stayed above CLIMB_FACTOR x that cost (and x its start) for CLIMB_ITERS
# iterations in a row, the stage is climbing to fits worse than the simulation already has,
# and it is stopped (stage() then keeps the Gauss-Newton point). SYNTHETIC campaign run
# camp11 (seed 2026): from 909.7 (simulated 967.5; max defect 7.5) to 1383.5, 1274.0,
# 1256.2, 1732.1, 3832.9, 3344.4, ... 3032 after 17 iterations and 227 s [ours: the rule,
# not fitted to that run]
CLIMB_FACTOR, CLIMB_ITERS = 1.5, 3
COLLOCATION_WALL_S = 900.0  # safety net: all stages together; then single shooting (fit.py)


@dataclass
class Stage:
    """One IPOPT solve (one sharpness level)."""

    sharpness_factor: float
    status: str
    iterations: int
    cost: float
    wall_s: float
    hessian: str = ""

    @property
    def success(self) -> bool:
        return self.status in OK_STATUS

    def line(self) -> str:
        return (f"  ipopt {self.hessian:<12s} sharpness x{self.sharpness_factor:<4g} "
                f"{self.status:<28s} "
                f"{self.iterations:4d} it  cost {self.cost:12.6g}  {self.wall_s:6.2f} s")


@dataclass
class Solution:
    w: np.ndarray
    lam_g: np.ndarray
    stages: list[Stage] = field(default_factory=list)
    sharp: np.ndarray | None = None
    build_s: float = 0.0
    polish: Polish | None = None  # set when the simulation polish lowered the cost
    fallback: Polish | None = None  # single shooting, run when the collocation failed
    # z at each stage's end, one a stage, in the order of ``stages``
    points: list[np.ndarray] = field(default_factory=list)

    @property
    def collocation_success(self) -> bool:
        return bool(self.stages) and self.stages[-1].success and \
            self.stages[-1].sharpness_factor == 1.0

    @property
    def success(self) -> bool:
        if self.fallback is not None:
            return self.fallback.converged
        return self.collocation_success

    @property
    def method(self) -> str:
        """Which solver produced the result."""
        if self.fallback is not None:
            return "single shooting (the collocation did not converge)"
        if self.polish is not None:
            return "collocation, polished on the simulated model"
        return "collocation"

    @property
    def iterations(self) -> int:
        return sum(s.iterations for s in self.stages)

    @property
    def cost_collocation(self) -> float:
        return self.stages[-1].cost if self.stages else float("nan")

    @property
    def cost(self) -> float:
        """The final cost: of the simulated model after a polish, else the collocation's."""
        return self.polish.cost if self.polish is not None else self.cost_collocation

    @property
    def status(self) -> str:
        if self.fallback is not None:
            return "Shooting_Converged" if self.fallback.converged else \
                f"Shooting_Failed ({self.fallback.message})"
        return self.stages[-1].status if self.stages else "not_run"


def _sample_selection(rn, nz: int, n_w: int) -> ca.DM:
    """P (n_samples * nv x n_w): the (interpolated state, z) of every sample, stacked."""
    nx = rn.m.nx
    nv = nx + nz
    sl = rn.w_slice
    Wc = rn.W.tocsc()
    rows, cols, vals = [], [], []
    for k in range(Wc.shape[1]):
        for idx in range(Wc.indptr[k], Wc.indptr[k + 1]):
            j, wv = Wc.indices[idx], Wc.data[idx]
            for i in range(nx):
                rows.append(k * nv + i)
                cols.append(sl.start + j * nx + i)
                vals.append(wv)
        for jz in range(nz):
            rows.append(k * nv + nx + jz)
            cols.append(jz)
            vals.append(1.0)
    return ca.DM.triplet(rows, cols, ca.DM(vals), Wc.shape[1] * nv, n_w)


def residual_jacobian(prob: Problem) -> ca.MX:
    """dR/dw assembled from one SX Jacobian of the outputs per sample (mapped): the data
    rows, then the prior rows (``problem.prior_rows``) and the smoothness rows (constant)."""
    if "J_R" in prob.extras:
        return prob.extras["J_R"]
    w, sharp = prob.extras["w"], prob.extras["sharp"]
    n_w, nz, ns = w.shape[0], prob.n_z, sharp.shape[0]
    z = w[:nz]
    blocks = []
    for rn in prob.runs:
        nx, d = rn.m.nx, rn.data
        nch, nsamp = d.y.shape
        zs, shs, p_sx = _p_sx(rn, nz, ns)
        xs, t = ca.SX.sym("xs", nx), ca.SX.sym("t")
        Jy = ca.Function("jy", [xs, zs, shs, t],
                         [ca.jacobian(rn.yfun(xs, p_sx, t), ca.vertcat(xs, zs))])
        X = ca.reshape(w[rn.w_slice.start:rn.w_slice.stop], nx, rn.mesh.n_points)
        Js = Jy.map(nsamp, "serial")(ca.mtimes(X, ca.DM(rn.W)), z, sharp, ca.DM(d.t_s).T)
        nv = nx + nz
        # rows (sample, channel) of vec(Y): the vertical stack of the per-sample blocks
        Jstack = ca.vertcat(*[Js[:, k * nv:(k + 1) * nv] for k in range(nsamp)])
        sel = ca.DM.triplet(list(range(len(rn.obs_idx))), rn.obs_idx.tolist(),
                            ca.DM(1.0 / rn.sig_vec), len(rn.obs_idx), nch * nsamp)
        blocks.append(ca.mtimes(sel, ca.mtimes(
            ca.diagcat(*[Jstack[k * nch:(k + 1) * nch, :] for k in range(nsamp)]),
            _sample_selection(rn, nz, n_w))))
    rest = np.vstack([prob.prior_matrix(), prob.smooth_rows.toarray()])
    blocks.append(ca.horzcat(ca.DM(rest), ca.DM(rest.shape[0], n_w - nz)))
    J = ca.vertcat(*blocks)
    prob.extras["J_R"] = J
    return J


def _gauss_newton_hessian(prob: Problem) -> ca.Function:
    """Lagrangian Hessian approximated by lam_f J_R^T J_R (constraint curvature dropped)."""
    w, sharp = prob.extras["w"], prob.extras["sharp"]
    J = residual_jacobian(prob)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", prob.nlp["g"].shape[0])
    H = lam_f * ca.triu(ca.mtimes(J.T, J))
    return ca.Function("hess_gn", [w, sharp, lam_f, lam_g], [H],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def _p_sx(rn, nz: int, ns: int):
    """(z, sharp, p(z, sharp)) in SX for one run: the map from free values to its full p."""
    base = rn.p_base.copy()
    base[rn.smooth_idx] = 0.0
    zs, shs = ca.SX.sym("z", nz), ca.SX.sym("sh", ns)
    S_s = np.zeros((len(base), ns))
    S_s[rn.smooth_idx, np.arange(ns)] = 1.0
    p_sx = (ca.DM(base) + ca.mtimes(ca.DM(rn.M_lin), zs)
            + ca.mtimes(ca.DM(rn.M_log), ca.exp(zs) - 1.0) + ca.mtimes(ca.DM(S_s), shs))
    return zs, shs, p_sx


def _interval_selection(rn, nz: int, n_w: int) -> ca.DM:
    """P (N * nv x n_w): the (states of interval k, z) of every interval, stacked."""
    nx, d, N = rn.m.nx, rn.mesh.degree, rn.mesh.intervals
    nv = nx * (d + 1) + nz
    cols = rn.mesh.interval_columns()
    sl = rn.w_slice
    rows, colsP = [], []
    for k in range(N):
        for c_local, c in enumerate(cols[k]):
            for i in range(nx):
                rows.append(k * nv + c_local * nx + i)
                colsP.append(sl.start + c * nx + i)
        for j in range(nz):
            rows.append(k * nv + nx * (d + 1) + j)
            colsP.append(j)
    return ca.DM.triplet(rows, colsP, ca.DM.ones(len(rows)), N * nv, n_w)


def constraint_jacobian(prob: Problem) -> ca.Function:
    """(x, p) -> (g, jac_g_x), the collocation blocks from one SX Jacobian per interval
    (mapped), the rest by CasADi's AD. Much cheaper than differentiating the mapped MX graph
    with respect to the shared parameters."""
    w, sharp = prob.extras["w"], prob.extras["sharp"]
    n_w, nz, ns = w.shape[0], prob.n_z, sharp.shape[0]
    z = w[:nz]
    blocks = []
    for part, kind in zip(prob.extras["g_parts"], prob.extras["g_kinds"], strict=True):
        if kind is None:
            blocks.append(ca.jacobian(part, w))
            continue
        rn = prob.runs[kind]
        nx, d, N = rn.m.nx, rn.mesh.degree, rn.mesh.intervals
        zs, shs, p_sx = _p_sx(rn, nz, ns)
        Xk = ca.SX.sym("Xk", nx, d + 1)
        tk, hk = ca.SX.sym("tk"), ca.SX.sym("hk")
        res = ca.vec(rn.colloc(Xk, p_sx, tk, hk))
        Jk = ca.Function("jk", [Xk, zs, shs, tk, hk],
                         [ca.jacobian(res, ca.vertcat(ca.vec(Xk), zs))])
        X = ca.reshape(w[rn.w_slice.start:rn.w_slice.stop], nx, rn.mesh.n_points)
        Xblk = X[:, rn.mesh.interval_columns().ravel().tolist()]
        Js = Jk.map(N, "serial")(Xblk, z, sharp, ca.DM(rn.mesh.edges[:-1]).T,
                                 ca.DM(rn.mesh.h_s).T)
        nv = Jk.size2_out(0)
        Jbig = ca.diagcat(*[Js[:, k * nv:(k + 1) * nv] for k in range(N)])
        blocks.append(ca.mtimes(Jbig, _interval_selection(rn, nz, n_w)))
    return ca.Function("jac_g", [w, sharp], [prob.extras["g"], ca.vertcat(*blocks)],
                       ["x", "p"], ["g", "jac_g_x"])


def _constraint_hessian(prob: Problem, lam_g: ca.MX, z: ca.MX, sharp: ca.MX) -> ca.MX:
    """Exact Hessian of lam_g^T g (collocation and initial-state equations), assembled from
    one SX Hessian per interval over (its states, z), mapped over the intervals."""
    n_w = prob.nlp["x"].shape[0]
    nz, ns = prob.n_z, sharp.shape[0]
    total = ca.MX(n_w, n_w)
    for rn in prob.runs:
        nx, d, N = rn.m.nx, rn.mesh.degree, rn.mesh.intervals
        zs, shs, p_sx = _p_sx(rn, nz, ns)
        Xk = ca.SX.sym("Xk", nx, d + 1)
        tk, hk = ca.SX.sym("tk"), ca.SX.sym("hk")
        lam = ca.SX.sym("lam", nx, d)
        L = ca.dot(lam, rn.colloc(Xk, p_sx, tk, hk))
        v = ca.vertcat(ca.vec(Xk), zs)
        Hk = ca.Function("hk", [Xk, zs, shs, tk, hk, lam], [ca.hessian(L, v)[0]])
        nv = v.shape[0]
        sl = rn.w_slice
        X = prob.extras["w"][sl.start:sl.stop]
        X = ca.reshape(X, nx, rn.mesh.n_points)
        cols = rn.mesh.interval_columns()
        Xblk = X[:, cols.ravel().tolist()]
        LAM = ca.reshape(lam_g[rn.g_colloc:rn.g_colloc + nx * d * N], nx, d * N)
        Hs = Hk.map(N, "serial")(Xblk, z, sharp, ca.DM(rn.mesh.edges[:-1]).T,
                                 ca.DM(rn.mesh.h_s).T, LAM)
        P = _interval_selection(rn, nz, n_w)
        Hbig = ca.diagcat(*[Hs[:, k * nv:(k + 1) * nv] for k in range(N)])
        total = total + ca.mtimes(P.T, ca.mtimes(Hbig, P))
        # initial state: X0 - x0(p(z)) / x_scale
        lam0 = ca.SX.sym("lam0", nx)
        L0 = -ca.dot(lam0, rn.m.x0(p_sx) / ca.DM(rn.x_scale))
        H0 = ca.Function("h0", [zs, shs, lam0], [ca.hessian(L0, zs)[0]])
        Pz = ca.DM(ca.Sparsity.triplet(nz, n_w, list(range(nz)), list(range(nz))), 1.0)
        total = total + ca.mtimes(Pz.T, ca.mtimes(
            H0(z, sharp, lam_g[rn.g_init:rn.g_init + nx]), Pz))
    return total


def _output_hessian(prob: Problem, R: ca.MX, z: ca.MX, sharp: ca.MX) -> ca.MX:
    """Exact sum_i r_i / sigma_i * Hessian of y_i (the curvature Gauss-Newton drops), one SX
    Hessian per sample over (its state, z), mapped over the samples."""
    w = prob.extras["w"]
    n_w = w.shape[0]
    nz, ns = prob.n_z, sharp.shape[0]
    total = ca.MX(n_w, n_w)
    for rn in prob.runs:
        nx = rn.m.nx
        d = rn.data
        nch, nsamp = d.y.shape
        zs, shs, p_sx = _p_sx(rn, nz, ns)
        xs, t = ca.SX.sym("xs", nx), ca.SX.sym("t")
        wts = ca.SX.sym("wts", nch)
        L = ca.dot(wts, rn.yfun(xs, p_sx, t))
        v = ca.vertcat(xs, zs)
        Hy = ca.Function("hy", [xs, zs, shs, t, wts], [ca.hessian(L, v)[0]])
        nv = nx + nz
        # weights r / sigma on the (channel, sample) grid, zero where nothing was measured
        n_obs = len(rn.obs_idx)
        scatter = ca.DM.triplet(rn.obs_idx.tolist(), list(range(n_obs)),
                                ca.DM(1.0 / rn.sig_vec), nch * nsamp, n_obs)
        WTS = ca.reshape(ca.mtimes(scatter, R[rn.r_start:rn.r_start + n_obs]), nch, nsamp)
        sl = rn.w_slice
        X = ca.reshape(w[sl.start:sl.stop], nx, rn.mesh.n_points)
        Xs = ca.mtimes(X, ca.DM(rn.W))
        Hs = Hy.map(nsamp, "serial")(Xs, z, sharp, ca.DM(d.t_s).T, WTS)
        P = _sample_selection(rn, nz, n_w)
        Hbig = ca.diagcat(*[Hs[:, k * nv:(k + 1) * nv] for k in range(nsamp)])
        total = total + ca.mtimes(P.T, ca.mtimes(Hbig, P))
    return total


def _exact_hessian(prob: Problem) -> ca.Function:
    """The exact Lagrangian Hessian, assembled from small SX Hessians (per interval, per
    sample) instead of differentiating the whole MX graph twice (which takes minutes)."""
    w, sharp, R = prob.extras["w"], prob.extras["sharp"], prob.extras["R"]
    J = residual_jacobian(prob)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", prob.nlp["g"].shape[0])
    z = w[: prob.n_z]
    H = lam_f * (ca.mtimes(J.T, J) + _output_hessian(prob, R, z, sharp)) \
        + _constraint_hessian(prob, lam_g, z, sharp)
    return ca.Function("hess_exact", [w, sharp, lam_f, lam_g], [ca.triu(H)],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def _hybrid_hessian(prob: Problem) -> ca.Function:
    """Gauss-Newton for the objective, exact curvature of the dynamics constraints."""
    w, sharp = prob.extras["w"], prob.extras["sharp"]
    J = residual_jacobian(prob)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", prob.nlp["g"].shape[0])
    H = lam_f * ca.mtimes(J.T, J) + _constraint_hessian(prob, lam_g, w[: prob.n_z], sharp)
    return ca.Function("hess_hybrid", [w, sharp, lam_f, lam_g], [ca.triu(H)],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def make_solver(prob: Problem, hessian: str = "gauss-newton", max_iter: int = 300,
                tol: float = 1e-8, extra: dict | None = None,
                casadi_opts: dict | None = None) -> ca.Function:
    ip = {"print_level": 0, "max_iter": max_iter, "tol": tol, "acceptable_tol": 1e-5,
          "max_wall_time": STAGE_WALL_S,
          "acceptable_iter": 10, "linear_solver": "mumps", "mu_strategy": "adaptive",
          "sb": "yes"}
    ip.update(prob.extras.get("ipopt", {}))
    ip.update(extra or {})
    opts: dict = {"ipopt": ip, "print_time": False, **(casadi_opts or {})}
    if "jac_g" not in prob.extras:
        prob.extras["jac_g"] = constraint_jacobian(prob)
    opts.setdefault("jac_g", prob.extras["jac_g"])
    if hessian == "gauss-newton":
        opts["hess_lag"] = _gauss_newton_hessian(prob)
    elif hessian == "hybrid":
        opts["hess_lag"] = _hybrid_hessian(prob)
    elif hessian == "exact":
        opts["hess_lag"] = _exact_hessian(prob)
    elif hessian == "exact-casadi":
        pass
    elif hessian == "lbfgs":
        ip["hessian_approximation"] = "limited-memory"
    else:
        raise ValueError(f"hessian must be hybrid, gauss-newton, exact or lbfgs, not "
                         f"{hessian!r}")
    return ca.nlpsol("fit", "ipopt", prob.nlp, opts)


class _ClimbStop(ca.Callback):
    """IPOPT's iteration callback (CasADi ``iteration_callback``): asks IPOPT to stop once the
    objective has stayed above ``CLIMB_FACTOR`` x the larger of the stage's first and
    ``reference`` (the simulated cost at the start's parameters) for ``CLIMB_ITERS`` calls
    in a row (restoration iterations count); ``reset`` before each stage. ``reference`` may
    be a function, called once, when the objective first rises above its start's level:
    a stage that never climbs costs no simulation."""

    def __init__(self, n_x: int, n_g: int, n_p: int):
        ca.Callback.__init__(self)
        self.n = {"x": n_x, "lam_x": n_x, "g": n_g, "lam_g": n_g, "p": n_p, "lam_p": n_p,
                  "f": 1}
        self.i_f = ca.nlpsol_out().index("f")
        self.reset()
        self.construct("climb_stop", {})

    def reset(self, reference: float | Callable[[], float | None] | None = None) -> None:
        self.start, self.above, self.stopped = None, 0, False
        self._reference = reference

    def _level(self) -> float:
        """The larger of the start and the reference (evaluated once, when first needed)."""
        if callable(self._reference):
            self._reference = self._reference()
        ref = self._reference
        return max(abs(self.start), ref if ref is not None and np.isfinite(ref) else 0.0)

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = self.n.get(ca.nlpsol_out(i), 0)
        return ca.Sparsity.dense(n) if n else ca.Sparsity(0, 0)

    def eval(self, arg):
        f = float(arg[self.i_f])
        if self.start is None:
            self.start = f
        climbs = f > CLIMB_FACTOR * abs(self.start) and f > CLIMB_FACTOR * self._level()
        self.above = self.above + 1 if climbs else 0
        self.stopped = self.stopped or self.above >= CLIMB_ITERS
        return [1 if self.stopped else 0]


def solve(prob: Problem, *, hessian: str = "gn-exact", homotopy: tuple[float, ...] =
          (8.0, 3.0, 1.0), sharpness: model.Sharpness | None = None, max_iter: int = 150,
          gn_iter: int = 8, log: Callable[[str], None] | None = print,
          w0: np.ndarray | None = None, wall_s: float = COLLOCATION_WALL_S,
          iter_budget: int = COLLOCATION_MAX_ITER, extend: bool = True) -> Solution:
    """Direct solve at the target sharpness (default: ``Sharpness.collocation()``, the widths
    the mesh resolves); if it fails, walk ``homotopy`` (width factors, widest first)
    warm-starting each stage from the last.

    ``gn-exact`` (default): up to ``gn_iter`` Gauss-Newton iterations (cheap, and enough on
    their own when the residuals are small), then, if not converged, the exact Hessian
    warm-started from there. Gauss-Newton alone stalls in a two-cycle on noisy data (it drops
    the curvature of the stiff dynamics times their multipliers); the exact Hessian alone
    converges but takes more iterations from the prior.

    Every stage honours ``max_iter`` and what is left of ``iter_budget`` (IPOPT iterations
    of all stages; deterministic), and a wall-time safety cap (``STAGE_WALL_S``, and what is
    left of ``wall_s``); a failed homotopy stage does not end the homotopy: the next, sharper
    stage starts from the last point that converged. With ``extend``, an exact-Hessian stage
    that ends on the iteration limit while its cost still falls goes on (``EXTEND_MAX``); one
    that climbs is stopped (``CLIMB_FACTOR``, ``CLIMB_ITERS``). ``Solution.points`` holds
    the free values at every stage's end (the shooting fallback starts from the best)."""
    t0 = time.perf_counter()
    solvers: dict[str, ca.Function] = {}
    climb = _ClimbStop(len(prob.lbw), len(prob.lbg), len(sharpness_vector(model.Sharpness())))

    def get(kind: str, cap_s: float) -> ca.Function:
        its = min(gn_iter, max_iter) if (kind == "gauss-newton" and hessian == "gn-exact") \
            else max_iter
        its = max(1, min(its, iters_left()))
        key = f"{kind}@{cap_s:.0f}/{its}"
        if key not in solvers:
            extra = {"max_wall_time": cap_s}
            if kind == "exact" and hessian == "gn-exact":
                extra.update({"warm_start_init_point": "yes", "mu_init": 1e-8,
                              "warm_start_bound_push": 1e-9,
                              "warm_start_mult_bound_push": 1e-9})
            solvers[key] = make_solver(
                prob, kind, its, extra=extra,
                casadi_opts={"iteration_callback": climb}
                if kind == "exact" and hessian == "gn-exact" else None)
        return solvers[key]

    def left() -> float:
        return wall_s - (time.perf_counter() - t0)

    budget = [iter_budget]
    extended = [0]  # extensions granted in this solve (at most EXTEND_MAX in all)

    def iters_left() -> int:
        return budget[0] - sum(x.iterations for x in sol.stages)

    def spent() -> bool:
        return left() <= 5.0 or iters_left() <= 0

    base = sharpness_vector(sharpness or model.Sharpness.collocation())
    w_start = prob.w0 if w0 is None else w0
    sol = Solution(w_start.copy(), np.zeros(len(prob.lbg)))

    def run(kind, factor, w_init, lam_init=None, lamx_init=None, climb_ref=None):
        solver = get(kind, max(1.0, min(STAGE_WALL_S, left())))
        t = time.perf_counter()
        args = dict(x0=w_init, p=base * factor, lbx=prob.lbw, ubx=prob.ubw, lbg=prob.lbg,
                    ubg=prob.ubg)
        if lam_init is not None:
            args["lam_g0"] = lam_init
        if lamx_init is not None:
            args["lam_x0"] = lamx_init
        climb.reset(climb_ref)
        res = solver(**args)
        interrupt.check()  # IPOPT stopped by Ctrl-C ends as a failed stage: not a result
        st = solver.stats()
        status = st.get("return_status", "unknown")
        if climb.stopped and status == "User_Requested_Stop":
            status = "Stopped_Climbing"
        stg = Stage(factor, status, int(st.get("iter_count", 0)),
                    float(res["f"]), time.perf_counter() - t, kind)
        sol.stages.append(stg)
        sol.points.append(np.asarray(res["x"]).ravel()[: prob.n_z].copy())
        if log:
            log(stg.line())
        return (stg, np.asarray(res["x"]).ravel(), np.asarray(res["lam_g"]).ravel(),
                np.asarray(res["lam_x"]).ravel())

    def stage(factor, w_init, lam_init=None):
        if hessian != "gn-exact":
            return run(hessian, factor, w_init, lam_init)[:3]
        stg, w, lam, lamx = run("gauss-newton", factor, w_init, lam_init)
        if stg.success or not np.isfinite(stg.cost):
            return stg, w, lam
        if stg.cost > HOPELESS_COST * prob.n_data:
            if log:
                log(f"  Gauss-Newton ended far from a fit (cost {stg.cost:.4g} for "
                    f"{prob.n_data} observations): no exact-Hessian polish")
            return stg, w, lam
        before, gn = stg.cost, (stg, w, lam)
        z_gn = w[: prob.n_z].copy()

        def ref() -> float | None:  # the climb's yardstick, simulated only if it is needed
            sim = polish_mod.simulate(prob, z_gn, base * factor)
            return 0.5 * float(sim[0] @ sim[0]) if sim is not None else None

        stg, w, lam, lamx = run("exact", factor, w, lam, lamx, ref)
        while extend and extended[0] < EXTEND_MAX:  # still falling at the iteration limit
            if not (stg.status == "Maximum_Iterations_Exceeded" and np.isfinite(stg.cost)
                    and stg.cost < (1.0 - EXTEND_REL) * before) or left() <= 5.0:
                break
            extended[0] += 1
            budget[0] += iter_budget
            if log:
                log(f"  the cost still falls ({before:.6g} -> {stg.cost:.6g}): "
                    f"{iter_budget} more IPOPT iterations")
            before = stg.cost
            stg, w, lam, lamx = run("exact", factor, w, lam, lamx, ref)
        if not stg.success and not stg.cost <= gn[0].cost:  # it climbed: not a better start
            if log:
                log(f"  the exact Hessian ended above the Gauss-Newton point ({stg.cost:.6g} "
                    f"> {gn[0].cost:.6g}): that point kept")
            # the solution's last stage is the point it holds (its cost and status); no
            # iterations, so the budget counts the exact stage's once
            kept = dataclasses.replace(gn[0], iterations=0, wall_s=0.0,
                                       hessian="gauss-newton (kept)")
            sol.stages.append(kept)
            sol.points.append(gn[1][: prob.n_z].copy())  # (``points`` pairs with ``stages``)
            return kept, gn[1], gn[2]
        return stg, w, lam

    s, w, lam = stage(1.0, w_start)
    if not s.success and w0 is None and "w0_data" in prob.extras and not spent():
        if log:
            log("  direct solve failed: again from the data (measured states)")
        w_start = prob.extras["w0_data"]
        s, w, lam = stage(1.0, w_start)
    if s.success:
        sol.w, sol.lam_g, sol.sharp = w, lam, base
        sol.build_s = time.perf_counter() - t0 - sum(x.wall_s for x in sol.stages)
        return sol
    if log:
        log("  direct solve failed: homotopy on the sharpness")
    w_cur, lam_cur = w_start, None
    for factor in homotopy:
        if spent():
            if log:
                log(f"  collocation: the budget ({iter_budget} IPOPT iterations, "
                    f"{wall_s:g} s) is spent")
            break
        s, w, lam = stage(factor, w_cur, lam_cur)
        if s.success:
            w_cur, lam_cur = w, lam
    sol.w, sol.lam_g, sol.sharp = w, lam, base
    sol.build_s = time.perf_counter() - t0 - sum(x.wall_s for x in sol.stages)
    return sol
