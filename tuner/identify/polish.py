"""Polish a collocation fit on the simulated model.

The collocation optimum is the optimum of the discretised model: on a 20 ms mesh the finger
releases (a few ms each) are not resolved exactly, and scored by an accurate simulation its
cost sits 0.1-0.2 % above the true optimum. The polish removes that bias: damped Gauss-Newton
steps on the residuals of a CVODES simulation of the same smooth model (tolerance 1e-8). The
Jacobian comes from the forward sensitivity equations integrated by the trapezoidal rule in
1 ms steps along the simulated trajectory: 0.24 s for 50 parameters on a 4.5 s run, where
CasADi's CVODES forward sensitivities take 10 s and a finite-difference Jacobian about 2 s. Its
derivatives of the model (and the simulation's right-hand side) are compiled once per machine
and hold no run's numbers (``_model_jacobian``, ``_scaled_dae``); their results are read
through ``Function.buffer`` and the grid is taken in cache-sized chunks. (The collocation's
own reduced Jacobian is not accurate enough: with it the polish stopped 0.04-0.15 % above the
optimum.) A fitted car whose simulation departs from the fitted trajectory is detected here
(``Polish.departs``) and refused by ``fit``.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy import sparse

from model import hoist, jit_cache
from model.buffered import Buffered
from tuner import interrupt

from .problem import TIMER_GAP_S, TIMER_SCALE_S, Problem

SIM_RTOL = 1e-8
SIM_ATOL = 1e-9  # on the scaled states (order 1)
SENS_STEP_S = 1e-3  # trapezoidal steps of the sensitivity equations along the simulation
SENS_CHUNK = 256  # grid steps whose matrices are formed at once (a few MB: in the cache)
REFRESH_REL = 1e-4  # a first polish step that gains more than this (of the cost) moved far
# The simulated fitted car departs from the fitted trajectory when its cost exceeds the
# collocation optimum's by this factor plus this margin (a fit that reproduces the run is
# within 1 %: the bias of the discretisation).
DEPART_FACTOR = 1.5
DEPART_MARGIN = 10.0
# a Gauss-Newton step that would gain less than this (cost units, chi2 / 2) has arrived: it
# would move no parameter by more than sqrt(2 x 0.01) = 0.14 of its standard error
# (``at_minimum``) [ours: on that scale; 1e-6 of the cost alone asked for 0.03 of one]
CONVERGED_GAIN = 0.01
BETTER_COST = 0.5  # a cost lower by one unit of chi-square (cost = chi2 / 2) or more is a
#                   better fit; less is no evidence of one [ours]


@dataclass
class _RunSim:
    dae: ca.Function  # the scaled ODE (``_scaled_dae``) of lift([p; S])
    lift: ca.Function
    name: str
    grid: np.ndarray  # output times, grid[0] = 0 (the hit)
    mesh_idx: np.ndarray  # grid positions of the mesh's state columns
    samp_idx: np.ndarray  # grid positions of the sample times
    _integ: Buffered | None = None
    _outputs: Buffered | None = None

    def outputs(self, yfun: ca.Function) -> Buffered:
        """The run's outputs ``yfun`` (xs, p, t) mapped over its samples, p not mapped; built
        once (a map made and called through DMs at every simulation took 21 ms of its 70)."""
        if self._outputs is None:
            self._outputs = Buffered(yfun.map(len(self.samp_idx), [False, True, False],
                                              [False]))
        return self._outputs

    @property
    def integ(self) -> Buffered:
        """Scaled x0, p -> scaled states on grid[1:] (into numpy buffers, model/buffered.py);
        built when first asked for."""
        if self._integ is None:
            self._integ = Buffered(ca.integrator(self.name, "cvodes", self.dae, 0.0,
                                                 list(self.grid[1:]),
                                                 {"reltol": SIM_RTOL, "abstol": SIM_ATOL,
                                                  "max_num_steps": 200000}))
        return self._integ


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
                            prob.model_times(self.z, r))
            out.append(float(np.nanmax(ys[rn.m.outputs.index(output)])))
        return max(out)

    def line(self) -> str:
        return (f"  {self.label}: cost {self.cost_start:.6g} -> "
                f"{self.cost:.6g} in {self.iterations} steps, {self.message}, "
                f"{self.wall_s:.2f} s")


@lru_cache(maxsize=16)
def _scaled_dae(m, n_p: int) -> tuple[ca.Function, ca.Function]:
    """The scaled ODE f(xs * S, p, t) / S for CVODES and ``lift``: [p; S] -> its parameters
    (the scales S appended to p, with the parameter-only subexpressions, model/hoist.py):
    they hold no run's numbers, so one library serves every run; compiled once per machine
    with what CVODES derives from the ODE (model/jit_cache.py), interpreted where no compiler
    works."""
    from model.simulate import _cvodes_functions, _cvodes_probe

    xs, pa, t = ca.SX.sym("xs", m.nx), ca.SX.sym("p", n_p + m.nx), ca.SX.sym("t")
    (ode,), pe, pe_of_pa = hoist.lift([ca.cse(m.f(xs * pa[n_p:], pa[:n_p], t) / pa[n_p:])],
                                      pa)
    none = ca.SX(0, 1)
    dae = ca.Function("dae", [t, xs, none, pe, none], [ode, none, none, none], ca.dyn_in(),
                      ca.dyn_out())
    lift = ca.Function("lift", [pa], [pe_of_pa])
    try:  # lift interpreted: once a simulation (model/simulate.py, _smooth_functions)
        return jit_cache.load([dae], lambda: _cvodes_functions(dae), tag="cvodes",
                              check=_cvodes_probe)[0], lift
    except jit_cache.JitError as exc:
        warnings.warn(f"JIT compilation failed, the fit's simulations interpreted: {exc}",
                      RuntimeWarning, stacklevel=2)
        return dae, lift


def _run_sim(prob: Problem, r: int, z: np.ndarray) -> _RunSim:
    """Run ``r``'s output grid (the mesh, 1 ms steps and its samples on the model's clock,
    ``Problem.model_times``) and its integrator: made once, and again when the hit offset at
    ``z`` moves the samples (and with it every horizon's, ``_cut_sim``)."""
    rn = prob.runs[r]
    ts = np.round(prob.model_times(z, r), 10)
    cache = prob.extras.setdefault("polish_sims", {})
    sim = cache.get(r)
    if sim is not None and np.array_equal(sim.grid[sim.samp_idx], ts):
        return sim
    cuts = prob.extras.setdefault("polish_cut_sims", {})
    for key in [k for k in cuts if k[0] == r]:
        del cuts[key]
    tm = np.round(rn.mesh.times_s(), 10)
    fine = np.arange(0.0, tm[-1], SENS_STEP_S)
    grid = np.unique(np.round(np.concatenate([[0.0], fine, tm, ts]), 10))
    pos = {v: k for k, v in enumerate(grid)}
    cache[r] = _RunSim(*_scaled_dae(rn.m, len(rn.p_base)), f"polish_{rn.data.name}", grid,
                       np.array([pos[v] for v in tm]), np.array([pos[v] for v in ts]))
    return cache[r]


def _cut_sim(prob: Problem, r: int, sim: _RunSim, n_keep: int | None) -> _RunSim:
    """``sim`` (run ``r``'s whole grid) ending at the last of its first ``n_keep`` samples
    (all of it for None or more): the start of the same grid, so the same states to within
    the integration tolerance (CVODES stops at the grid's end); made once per horizon and
    again when the whole grid moves (``_run_sim``)."""
    if n_keep is None or n_keep >= len(sim.samp_idx):
        return sim
    cuts = prob.extras.setdefault("polish_cut_sims", {})
    if (r, n_keep) not in cuts:
        grid = sim.grid[: max(int(sim.samp_idx[max(n_keep, 1) - 1]), 1) + 1]
        cuts[(r, n_keep)] = _RunSim(sim.dae, sim.lift, f"{sim.name}_{n_keep}", grid,
                                    sim.mesh_idx[sim.mesh_idx < len(grid)],
                                    sim.samp_idx[:n_keep])
    return cuts[(r, n_keep)]


def horizon(prob: Problem, mask: np.ndarray | None) -> list[int | None] | None:
    """Per run, how many of its first samples hold every residual row ``mask`` weighs
    (None: all of them): a fit on a window of the data simulates only to its end."""
    if mask is None:
        return None
    out: list[int | None] = []
    for rn in prob.runs:
        m = mask[rn.data_rows]
        used = rn.obs_idx[m != 0.0] // rn.data.y.shape[0]
        n = int(used.max()) + 1 if len(used) else 1
        out.append(None if n >= len(rn.data.t_s) else n)
    return out if any(n is not None for n in out) else None


def simulate(prob: Problem, z: np.ndarray, sharp: np.ndarray,
             keep: list[int | None] | None = None
             ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list] | None:
    """(R, w, states at the samples, trajectories) at ``z`` from CVODES simulations of every
    run: all residual rows in the order of ``prob.residual_fn``, the decision vector with the
    simulated (scaled) states on the mesh, per run the scaled states at its sample times and
    on its whole output grid (None for a run simulated by a worker process of
    ``run_pool``, which keeps it). None when a simulation fails. With ``keep``
    (``horizon``), run r is simulated only over its first ``keep[r]`` samples: its later rows
    are zero, its later mesh states NaN, and its sample states end there."""
    keep = keep or [None] * len(prob.runs)
    pool = prob.extras.get("run_pool")
    parts = (pool.simulate(z, sharp, keep) if pool is not None
             else [simulate_run(prob, r, z, sharp, keep[r]) for r in range(len(prob.runs))])
    if any(part is None for part in parts):
        return None
    data, w_parts, at_samples, trajs = zip(*parts, strict=True)
    R = np.concatenate([*data, prob.prior_matrix() @ z, prob.smooth_rows @ z])
    return R, np.concatenate([z, *w_parts]), list(at_samples), list(trajs)


def simulate_run(prob: Problem, r: int, z: np.ndarray, sharp: np.ndarray,
                 n_keep: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Run ``r`` simulated at ``z``: (its data residual rows, its scaled states at the mesh
    points, at its samples, on its whole output grid); None when the simulation fails. With
    ``n_keep``, only over its first ``n_keep`` samples: the rows of later samples are zero,
    the later mesh states NaN, and the states at the samples and on the grid end there."""
    rn, full = prob.runs[r], _run_sim(prob, r, z)
    sim = _cut_sim(prob, r, full, n_keep)
    p = prob.p_of(z, r, sharp)
    x0 = np.asarray(rn.m.x0(p)).ravel() / rn.x_scale
    try:
        sim.integ.evaluate(x0=x0, p=sim.lift(np.concatenate([p, rn.x_scale])))
        X = sim.integ.out("xf")
    except RuntimeError as exc:
        interrupt.reraise_if_interrupted(exc)  # CVODES stopped by Ctrl-C
        return None
    X = np.hstack([x0[:, None], X])
    if not np.all(np.isfinite(X)):
        return None
    tau = sim.grid[sim.samp_idx]  # the samples on the model's clock
    Xs = X[:, sim.samp_idx]
    outputs = sim.outputs(rn.yfun)
    outputs.evaluate(Xs, p, tau)
    Y = outputs.out(0)
    kept = rn.obs_idx < Y.size  # every row unless the horizon ends the run early
    rows = np.zeros(len(rn.obs_idx))
    rows[kept] = (Y.ravel(order="F")[rn.obs_idx[kept]] - rn.ymeas[kept]) / rn.sig_vec[kept]
    mesh = X[:, sim.mesh_idx]
    if sim is not full:
        mesh = np.hstack([mesh, np.full((X.shape[0], len(full.mesh_idx) - mesh.shape[1]),
                                        np.nan)])
    return rows, mesh.ravel(order="F"), Xs, X


def _active_columns(prob: Problem, r: int) -> np.ndarray:
    """The free parameters that can move run ``r``: the shared ones and its own."""
    name = prob.runs[r].data.name
    return np.array([k for k, f in enumerate(prob.free) if f.run is None or f.run == name],
                    dtype=np.int64)


class _Buffered(Buffered):
    """A mapped function's outputs read as (copies, rows, cols) arrays through its buffers
    (model/buffered.py: without the DM conversions that cost more than the evaluation
    itself, 0.47 s against 0.28 s per run)."""

    def __init__(self, f: ca.Function, blocks: list[tuple[int, int, int]],
                 base: ca.Function | None = None):
        """``blocks[i]`` = (n, rows, cols): output i is ``rows x (n * cols)`` (``base``, a
        function of ``rows x cols`` outputs, mapped ``n`` times: ``f``), returned as an
        ``(n, rows, cols)`` array."""
        super().__init__(f)
        # each copy's nonzeros: the first copy's pattern (base's, in the same column-major
        # order), shifted; read from base, not from the n copies (n x nnz triplets)
        self.shapes, self.first = [], []
        for i, (n, nr, nc) in enumerate(blocks):
            rows, cols = (np.asarray(v, dtype=np.int64)
                          for v in (base or f).sparsity_out(i).get_triplet())
            if len(rows) * n != f.nnz_out(i):
                raise ValueError(f"{f.name()} output {i}: not {n} copies of one pattern")
            self.shapes.append((n, nr, nc))
            self.first.append(rows * nc + cols)

    def __call__(self, *args) -> list[np.ndarray]:
        self.evaluate(*args)
        return [self.dense(i, 0, shape[0]) for i, shape in enumerate(self.shapes)]

    def dense(self, i: int, a: int, b: int) -> np.ndarray:
        """Copies ``a:b`` of output ``i`` (a mapped output holds each copy's nonzeros in
        one run, in the same order) as a ``(b - a, rows, cols)`` array."""
        n, nr, nc = self.shapes[i]
        first = self.first[i]
        q = len(first)
        d = np.zeros((b - a) * nr * nc)
        idx = (np.arange(b - a)[:, None] * (nr * nc) + first[None, :]).ravel()
        d[idx] = self.outs[i][a * q: b * q]
        return d.reshape(b - a, nr, nc)

    def times(self, i: int, M: np.ndarray) -> sparse.csr_matrix:
        """The sparse map E with ``nonzeros(i, a, b) @ E`` = ``dense(i, a, b) @ M``, flat per
        copy as ``(b - a, rows * M.shape[1])``: one product per nonzero and nonzero of M,
        where the dense product takes rows x cols x M.shape[1]."""
        _, _, nc = self.shapes[i]
        rows, cols = np.divmod(self.first[i], nc)
        Ms = sparse.csr_matrix(M)[cols].tocoo()  # per nonzero of output i, its row of M
        k = M.shape[1]
        return sparse.csr_matrix((Ms.data, (Ms.row, rows[Ms.row] * k + Ms.col)),
                                 shape=(len(rows), self.shapes[i][1] * k))

    def nonzeros(self, i: int, a: int, b: int) -> np.ndarray:
        """The nonzeros of copies ``a:b`` of output ``i``, one row a copy (a view)."""
        q = len(self.first[i])
        return self.outs[i][a * q: b * q].reshape(b - a, q)


@lru_cache(maxsize=16)
def _model_jacobian(m, n_p: int, targets: tuple[int, ...]) -> tuple[ca.Function, ca.Function]:
    """(df/dxs, df/dp[targets]) of the scaled ODE f(xs * S, p, t) / S as a function of
    (xs, lift([p; S]), t), and ``lift`` (the parameter-only subexpressions, model/hoist.py):
    they hold no run's numbers, so one library serves every run and every fit freeing the
    same entries of p; compiled once per machine (model/jit_cache.py), and interpreted, with
    one warning, where no compiler works."""
    xs, p = ca.SX.sym("xs", m.nx), ca.SX.sym("p", n_p)
    t, S = ca.SX.sym("t"), ca.SX.sym("S", m.nx)
    f = m.f(xs * S, p, t) / S
    pt = ca.vertcat(*[p[i] for i in targets])
    pa = ca.vertcat(p, S)
    (jx, jp), pe, pe_of_pa = hoist.lift(ca.cse([ca.jacobian(f, xs), ca.jacobian(f, pt)]), pa)
    fun = ca.Function("sens_fj", [xs, pe, t], [jx, jp])
    lift = ca.Function("sens_lift", [pa], [pe_of_pa])
    try:  # lift interpreted: once a Jacobian
        return jit_cache.load([fun], tag="sensitivity")[0], lift
    except jit_cache.JitError as exc:
        warnings.warn(f"JIT compilation failed, sensitivities interpreted: {exc}",
                      RuntimeWarning, stacklevel=2)
        return fun, lift


@dataclass
class _RunSens:
    """The derivative functions of one run's sensitivity equations."""

    fj: _Buffered  # (xs, lift([p; S]), t) over a chunk of the grid -> (n, nx, nx),
    #                (n, nx, n_targets); one per run, shared by its horizons
    fj_lift: ca.Function
    yj: _Buffered  # (xs, z, sharp, t) over the samples -> (n, ny, nx), (n, ny, n_active),
    #                and (n, ny, 1): dy/dt along the trajectory (for the hit offset)
    x0j: _Buffered  # (z, sharp) -> (1, nx, n_active)
    act: np.ndarray  # the active columns of z
    targets: np.ndarray  # the entries of p they set
    lin: np.ndarray  # dp[targets]/dz[act] = lin + log * exp(z[act])
    log: np.ndarray

    def dp_dz(self, z: np.ndarray) -> np.ndarray:
        return self.lin + self.log * np.exp(z[self.act])[None, :]


def _sens_functions(prob: Problem, r: int, ns: int, n_samples: int) -> _RunSens:
    """The derivatives run ``r``'s sensitivity equations need, over its output grid (in
    chunks of ``SENS_CHUNK + 1`` points) and its first ``n_samples`` sample times, with z's
    derivatives only in the run's active columns (``_active_columns``)."""
    # one set per horizon (n_samples: the whole run, or a window's first samples); the
    # model's Jacobian is mapped over a chunk of the grid, not over the grid: a map's
    # construction grows with its length (68 ms for a whole 5.5 s run's 5496 points, made
    # anew for every window and every grid the hit offset moves), and one chunk's serves
    # every horizon and every grid of the run
    cache = prob.extras.setdefault("polish_sens", {})
    if (r, n_samples) not in cache:
        from .solve import _p_sx

        rn = prob.runs[r]
        m, S = rn.m, ca.DM(rn.x_scale)
        act = _active_columns(prob, r)
        M_lin = rn.M_lin.toarray()[:, act]
        M_log = rn.M_log.toarray()[:, act]
        targets = np.flatnonzero(np.any(M_lin != 0.0, axis=1) | np.any(M_log != 0.0, axis=1))
        fj, fj_lift = _model_jacobian(m, len(rn.p_base), tuple(int(i) for i in targets))
        zs, shs, p_sx = _p_sx(rn, prob.n_z, ns)
        za = zs[[int(k) for k in act]]
        xs, t = ca.SX.sym("xs", m.nx), ca.SX.sym("t")
        y = rn.yfun(xs, p_sx, t)
        x0 = m.x0(p_sx) / S
        nx, na, ny, nt = m.nx, len(act), y.numel(), len(targets)
        y_x = ca.jacobian(y, xs)
        ydot = ca.mtimes(y_x, m.f(xs * S, p_sx, t) / S) + ca.jacobian(y, t)
        yj = ca.Function("yj", [xs, zs, shs, t], [y_x, ca.jacobian(y, za), ydot])
        x0j = ca.Function("x0j", [zs, shs], [ca.jacobian(x0, za)])
        once = [False, True, True, False]  # z and sharpness: not mapped
        n_chunk = SENS_CHUNK + 1
        chunks = prob.extras.setdefault("polish_fj_chunk", {})  # one per run, every horizon
        if r not in chunks:
            chunks[r] = _Buffered(fj.map(n_chunk, [False, True, False], [False, False]),
                                  [(n_chunk, nx, nx), (n_chunk, nx, nt)], fj)
        cache[(r, n_samples)] = _RunSens(
            chunks[r], fj_lift,
            _Buffered(yj.map(n_samples, once, [False, False, False]),
                      [(n_samples, ny, nx), (n_samples, ny, na), (n_samples, ny, 1)], yj),
            _Buffered(x0j, [(1, nx, na)]), act, targets, M_lin[targets], M_log[targets])
    return cache[(r, n_samples)]


def simulated_jacobian(prob: Problem, z: np.ndarray, sharp: np.ndarray,
                       trajs: list, basis: np.ndarray | None = None,
                       keep: list[int | None] | None = None) -> np.ndarray:
    """dR/dz of the simulated residuals (all rows of ``prob.residual_fn``) along the
    trajectories ``simulate`` returned at ``z``; with ``basis`` (n_z x k), dR/dy for
    z = z + basis y (only k sensitivity columns are integrated). ``jacobian_rows`` per run,
    in the worker processes of ``run_pool`` when the problem has them; with ``keep``, the
    horizons ``simulate`` had (the rows of later samples zero)."""
    Bz = np.eye(prob.n_z) if basis is None else np.asarray(basis, float)
    keep = keep or [None] * len(prob.runs)
    pool = prob.extras.get("run_pool")
    rows = (pool.jacobian(z, sharp, Bz, keep) if pool is not None
            else [jacobian_rows(prob, r, z, sharp, X, Bz, keep[r])
                  for r, X in enumerate(trajs)])
    return np.vstack([*rows, prob.prior_matrix() @ Bz, prob.smooth_rows.toarray() @ Bz])


def jacobian_rows(prob: Problem, r: int, z: np.ndarray, sharp: np.ndarray, X: np.ndarray,
                  Bz: np.ndarray, n_keep: int | None = None) -> np.ndarray:
    """Run ``r``'s data rows of dR/dz B along its trajectory ``X``: the forward sensitivity
    equations dS/dt = f_x S + f_z, S(0) = dx0/dz, integrated by the trapezoidal rule (steps
    of at most SENS_STEP_S), then dy/dz = y_x S + y_z at the samples. Only the columns of
    the parameters that move the run are integrated (the shared ones and its own: in a joint
    fit, the other runs' timers leave it alone). With ``n_keep``, along the trajectory
    ``simulate_run`` gave for it: the rows of the samples after it are zero."""
    rn = prob.runs[r]
    sim = _cut_sim(prob, r, _run_sim(prob, r, z), n_keep)
    if X.shape[1] != len(sim.grid):
        raise ValueError(f"run {r}: a trajectory of {X.shape[1]} points for a grid of "
                         f"{len(sim.grid)}")
    nx = rn.m.nx
    fns = _sens_functions(prob, r, len(sharp), len(sim.samp_idx))
    Ba = Bz[fns.act]
    cols = np.flatnonzero(np.any(Ba != 0.0, axis=0))  # the directions that move this run
    Ba = Ba[:, cols]
    n = len(sim.grid)
    p = prob.p_of(z, r, sharp)
    lifted = fns.fj_lift(np.concatenate([p, rn.x_scale]))
    E = fns.fj.times(1, fns.dp_dz(z) @ Ba)  # df/dp dp/dz on df/dp's nonzeros (sparse)
    n_chunk = fns.fj.shapes[0][0]
    eye = np.eye(nx)
    Sk = fns.x0j(z, sharp)[0][0] @ Ba
    S_samp = np.empty((len(sim.samp_idx), nx, len(cols)))
    S_samp[sim.samp_idx == 0] = Sk
    # in chunks of the grid, so that the step matrices stay in the cache
    for c0 in range(0, n - 1, SENS_CHUNK):
        c1 = min(c0 + SENS_CHUNK, n - 1)  # the steps c0 .. c1 - 1, from point k to k + 1
        k = c1 + 1 - c0  # the chunk's points (the last chunk padded with its last point)
        pad = np.minimum(np.arange(c0, c0 + n_chunk), c1)
        fns.fj.evaluate(X[:, pad], lifted, sim.grid[pad])
        A = fns.fj.dense(0, 0, k)
        B = (fns.fj.nonzeros(1, 0, k) @ E).reshape(k, nx, len(cols))
        h = np.diff(sim.grid[c0: c1 + 1])[:, None, None]
        # (I - h/2 A_k+1) S_k+1 = (I + h/2 A_k) S_k + h/2 (B_k + B_k+1): S_k+1 = P_k S_k + Q_k
        inv = np.linalg.inv(eye - 0.5 * h * A[1:])
        P = inv @ (eye + 0.5 * h * A[:-1])
        Q = inv @ (0.5 * h * (B[:-1] + B[1:]))
        S_c = Q  # S_k+1 = P_k S_k + Q_k, in place of Q_k
        for P_k, S_next in zip(P, S_c, strict=True):
            S_next += P_k @ Sk
            Sk = S_next
        here = (sim.samp_idx > c0) & (sim.samp_idx <= c1)
        S_samp[here] = S_c[sim.samp_idx[here] - c0 - 1]
    ns_ = len(sim.samp_idx)
    tau = sim.grid[sim.samp_idx]
    Yx, Yz, Yt = fns.yj(X[:, sim.samp_idx], z, sharp, tau)
    nch = Yx.shape[1]
    Jd = (Yx @ S_samp + Yz @ Ba).reshape(ns_ * nch, len(cols))
    Jr = np.zeros((len(rn.obs_idx), Bz.shape[1]))
    kept = rn.obs_idx < ns_ * nch  # every row unless the trajectory ends early
    obs = rn.obs_idx[kept]
    Jr[np.ix_(kept, cols)] = Jd[obs] / rn.sig_vec[kept, None]  # (sample, channel) rows
    if rn.hit_k is not None:  # y(t - offset): dy/d offset = -dy/dt (0 before the hit)
        dy = (-TIMER_SCALE_S * Yt[:, :, 0] * (tau > 0.0)[:, None]).ravel()[obs]
        dy /= rn.sig_vec[kept]
        Jr[kept] += np.outer(dy, Bz[rn.hit_k])
    return Jr


def timers_ok(prob: Problem, z: np.ndarray) -> bool:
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
    decrease of a full step is below ``rel_tol`` x the cost or ``CONVERGED_GAIN``
    (``at_minimum``);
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
            trial = simulate(prob, zt, sharp) if timers_ok(prob, zt) else None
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
               cost: float, rel_tol: float, gain_tol: float = CONVERGED_GAIN) -> bool:
    """A (lightly damped) Gauss-Newton step would gain less than ``rel_tol`` of the cost or
    less than ``gain_tol`` (cost units): such a step is sqrt(2 gain) long in the metric of
    H = J'J, the information, so it would move no parameter by more than sqrt(2 gain) of
    its standard error. A step whose model predicts a loss (a near-singular H, a step cut
    by the bounds) is no proof of a minimum."""
    pred = _decrease(z, g, H, 1e-8, lo, hi)[1]
    return 0.0 <= pred <= max(rel_tol * max(cost, 1.0), gain_tol)


def _decrease(z: np.ndarray, g: np.ndarray, H: np.ndarray, lam: float, lo: np.ndarray,
              hi: np.ndarray) -> tuple[np.ndarray, float]:
    """The damped Gauss-Newton point (inside the bounds) and the decrease the model predicts."""
    reg = lam * np.diag(np.maximum(np.diag(H), 1e-12)) + 1e-12 * np.eye(len(z))
    zt = np.clip(z - np.linalg.solve(H + reg, g), lo, hi)
    s = zt - z
    return zt, float(-(g @ s) - 0.5 * s @ H @ s)
