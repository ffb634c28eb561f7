"""Radau collocation of the smooth model over a window, with measurement times inside the mesh.

States are decision variables at the window start and at the ``degree`` Radau points of each of
``intervals`` equal intervals (the last Radau point is the interval end, so continuity is by
construction). States are scaled: the decision variable is ``x / x_scale``. A sample at time
``t`` is the collocation polynomial of its interval evaluated at ``t`` (a sparse linear map of
the state variables), so samples need not lie on the mesh.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np
import scipy.sparse as sp

import model

# floors of the state scales (SI), so that a state at rest in the guess still gets a sane scale
STATE_SCALE_FLOOR = 0.01 * np.array(list(model.topfuel.STATE_SCALES.values()))


@lru_cache(maxsize=8)
def radau(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Points tau (0 then the Radau points) and derivative matrix C[j, r] = dL_j/dtau(tau_r)."""
    tau = np.array([0.0] + ca.collocation_points(degree, "radau"))
    n = degree + 1
    C = np.zeros((n, n))
    for j in range(n):
        coef = np.array([1.0])
        for r in range(n):
            if r != j:
                coef = np.convolve(coef, [1.0, -tau[r]]) / (tau[j] - tau[r])
        dcoef = np.polyder(coef)
        C[j, :] = np.polyval(dcoef, tau)
    return tau, C


def lagrange_weights(tau_pts: np.ndarray, tau: float) -> np.ndarray:
    """L_j(tau) for the Lagrange basis on ``tau_pts``."""
    w = np.ones(len(tau_pts))
    for j in range(len(tau_pts)):
        for r in range(len(tau_pts)):
            if r != j:
                w[j] *= (tau - tau_pts[r]) / (tau_pts[j] - tau_pts[r])
    return w


@dataclass
class Mesh:
    """Intervals over [t0_s, t1_s] with Radau points of ``degree``: equal ones of
    ``(t1 - t0) / intervals``, except that the first ``start_s`` after the hit is cut finer
    (intervals growing geometrically from ``start_h_s``), where the clutch takes up the pack
    in a few milliseconds."""

    t0_s: float
    t1_s: float
    intervals: int
    degree: int = 3
    start_s: float = 0.0
    start_h_s: float = 2e-3
    tau: np.ndarray = field(init=False, repr=False)
    C: np.ndarray = field(init=False, repr=False)
    edges: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.tau, self.C = radau(self.degree)
        h = (self.t1_s - self.t0_s) / self.intervals
        fine = []
        if self.start_s > 0 and self.start_h_s < h:
            t, hk = self.t0_s, self.start_h_s
            while t + hk < self.t0_s + self.start_s and hk < h:
                fine.append(t)
                t += hk
                hk *= 1.5
            rest = max(1, int(round((self.t1_s - t) / h)))
            self.edges = np.concatenate([fine, np.linspace(t, self.t1_s, rest + 1)])
        else:
            self.edges = np.linspace(self.t0_s, self.t1_s, self.intervals + 1)
        self.intervals = len(self.edges) - 1

    @property
    def h_s(self) -> np.ndarray:
        """Interval lengths."""
        return np.diff(self.edges)

    @property
    def n_points(self) -> int:
        """State columns: the window start plus ``degree`` points per interval."""
        return self.intervals * self.degree + 1

    def times_s(self) -> np.ndarray:
        """Times of the state columns."""
        t = self.edges[:-1, None] + self.h_s[:, None] * self.tau[None, 1:]
        return np.concatenate([[self.t0_s], t.ravel()])

    def interval_columns(self) -> np.ndarray:
        """Column indices (intervals x (degree+1)) of the points of each interval."""
        k = np.arange(self.intervals)[:, None] * self.degree
        return k + np.arange(self.degree + 1)[None, :]

    def sample_matrix(self, t_s: np.ndarray) -> sp.csc_matrix:
        """Sparse W (n_points x n_samples): state at t = X @ W (collocation polynomial)."""
        t_s = np.asarray(t_s, float)
        if np.any(t_s < self.t0_s - 1e-9) or np.any(t_s > self.t1_s + 1e-9):
            raise ValueError("sample times outside the mesh")
        rows, cols, vals = [], [], []
        cols_of = self.interval_columns()
        ks = np.clip(np.searchsorted(self.edges, t_s, side="left") - 1, 0, self.intervals - 1)
        for i, (t, k) in enumerate(zip(t_s, ks, strict=True)):
            tau = float(np.clip((t - self.edges[k]) / (self.edges[k + 1] - self.edges[k]),
                                0.0, 1.0))
            w = lagrange_weights(self.tau, tau)
            for j in range(self.degree + 1):
                if abs(w[j]) > 1e-14:
                    rows.append(cols_of[k, j])
                    cols.append(i)
                    vals.append(w[j])
        return sp.csc_matrix((vals, (rows, cols)), shape=(self.n_points, len(t_s)))


def interval_function(m: model.TopFuel, n_p: int, mesh: Mesh, x_scale: np.ndarray) -> ca.Function:
    """Scaled collocation residuals of one interval:
    (Xk[nx, d+1], p, t_start, h) -> [nx, d]."""
    nx, d = m.nx, mesh.degree
    Xk = ca.SX.sym("Xk", nx, d + 1)
    p = ca.SX.sym("p", n_p)
    tk = ca.SX.sym("tk")
    h = ca.SX.sym("h")
    S = ca.DM(x_scale)
    res = []
    for r in range(1, d + 1):
        xp = ca.mtimes(Xk, ca.DM(mesh.C[:, r]))
        xr = Xk[:, r] * S
        res.append(xp - h * m.f(xr, p, tk + h * mesh.tau[r]) / S)
    return ca.Function("colloc", [Xk, p, tk, h], [ca.horzcat(*res)], ["Xk", "p", "tk", "h"],
                       ["res"])


def output_function(m: model.TopFuel, n_p: int, channels: list[str],
                    x_scale: np.ndarray) -> ca.Function:
    """Selected outputs at one scaled state: (xs[nx], p, t) -> y[channels]."""
    xs = ca.SX.sym("xs", m.nx)
    p = ca.SX.sym("p", n_p)
    t = ca.SX.sym("t")
    rows = [m.outputs.index(c) for c in channels]
    y = m.y(xs * ca.DM(x_scale), p, t)
    return ca.Function("ysel", [xs, p, t], [y[rows]], ["xs", "p", "t"], ["y"])


@lru_cache(maxsize=32)
def _integrator(m: model.TopFuel, n_p: int, grid: tuple, rtol: float, atol: float):
    x = ca.SX.sym("x", m.nx)
    p = ca.SX.sym("p", n_p)
    t = ca.SX.sym("t")
    dae = {"x": x, "p": p, "t": t, "ode": m.f(x, p, t)}
    opts = {"reltol": rtol, "abstol": atol, "max_num_steps": 200000}
    return ca.integrator("fwd", "cvodes", dae, grid[0], list(grid[1:]), opts)


def simulate_states(m: model.TopFuel, p: np.ndarray, t_s: np.ndarray, rtol: float = 1e-8,
                    atol: float = 1e-8) -> np.ndarray:
    """States (nx x len(t_s)) from the hit (t = 0) with CVODES; ``t_s`` increasing, >= 0."""
    t_s = np.asarray(t_s, float)
    grid = np.concatenate([[0.0], t_s]) if t_s[0] > 0.0 else t_s
    x0 = np.asarray(m.x0(p)).ravel()
    integ = _integrator(m, len(p), tuple(np.round(grid, 12)), rtol, atol)
    xs = np.hstack([x0[:, None], np.asarray(integ(x0=x0, p=p)["xf"])])
    return xs[:, -len(t_s):]


OUTPUTS_CHUNK = 512  # points a call of the mapped outputs takes (``outputs_at``)


@lru_cache(maxsize=16)
def _outputs_map(m: model.TopFuel, names: tuple[str, ...] | None = None) -> ca.Function:
    """The model's outputs (``names``: only those) mapped over ``OUTPUTS_CHUNK`` points, p
    shared: made once per model (a map over a whole run's 5496-point grid took 0.2 s a
    call, p tiled)."""
    f = m.y
    if names is not None:
        ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
        rows = [m.outputs.index(c) for c in names]
        f = ca.Function("ysel", ins, [f(*ins)[rows]])
    return f.map(OUTPUTS_CHUNK, [False, True, False], [False])


def outputs_at(m: model.TopFuel, xs: np.ndarray, p: np.ndarray, t_s: np.ndarray,
               names: Sequence[str] | None = None) -> np.ndarray:
    """All outputs (ny x n; ``names``: only those, in that order) at states ``xs``
    (nx x n)."""
    n = xs.shape[1]
    f = _outputs_map(m, None if names is None else tuple(names))
    t = np.asarray(t_s, float).ravel()
    out = np.empty((f.size1_out(0), n))
    for a in range(0, n, OUTPUTS_CHUNK):  # the last chunk padded with its last point
        b = min(a + OUTPUTS_CHUNK, n)
        idx = np.minimum(np.arange(a, a + OUTPUTS_CHUNK), b - 1)
        out[:, a:b] = np.asarray(f(xs[:, idx], p, t[None, idx]))[:, : b - a]
    return out
