"""Forward simulation with CVODES (casadi.integrator) for both formulations.

``smooth``: one integrator over the whole output grid. ``switched``: fixed steps (1 ms by
default, with the timer times added to the grid) with the finger latch (one-way, with a
hysteresis band for the plate retreating with wear) and the timer flags updated between
steps (design.md, "Integration notes": CasADi integrators have no events).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from . import hoist, jit_cache, topfuel
from .buffered import Buffered
from .columns import Columns
from .errors import SimulationError
from .layout import Layout, Sharpness, build
from .params.io import ParameterSet

if TYPE_CHECKING:
    import pandas as pd

FT_TO_M = 0.3048


@dataclass
class Simulation:
    """Every output channel on the time grid, the energy terms, and the inputs used.
    ``columns`` holds them as numpy arrays; ``data`` is the same as a DataFrame (built on
    first use: the metrics read the arrays, and pandas loads only when asked for). ``data``
    is a copy: the metrics read ``columns``, whatever is done to the frame."""

    columns: Columns
    params: ParameterSet
    formulation: str
    wall_s: float
    layout: Layout = field(repr=False)
    p: np.ndarray = field(repr=False)
    states: np.ndarray | None = field(default=None, repr=False)  # len(STATES) x samples

    @cached_property
    def data(self) -> pd.DataFrame:
        return self.columns.frame()

    def metrics(self, shake: bool = True) -> dict:
        """Run metrics (model/metrics.py); ``shake=False`` skips the shake margin."""
        from .metrics import run_metrics

        return run_metrics(self, shake=shake)


# typical magnitudes of the states: the integrator works on x / STATE_SCALE so that one
# tolerance fits engine speed (1e3 rad/s) and bled volume (1e-5 m^3) alike
STATE_SCALE = np.array(list(topfuel.STATE_SCALES.values()))
ENERGY_SCALE = 1e6


@dataclass(eq=False)
class _Runner:
    """An integrator over a fixed output grid and the mapped output function (cached), both
    evaluated into numpy buffers (model/buffered.py: 2-3 ms a run less than through DMs);
    the integrator's parameters are ``lift(p)`` (``_smooth_functions``)."""

    integrator: Buffered
    outputs: Buffered
    grid: np.ndarray
    lift: Buffered


@lru_cache(maxsize=32)
def _smooth_runner(model: topfuel.TopFuel, np_: int, grid: tuple, rtol: float, atol: float,
                   jit: bool, energy: bool = True) -> _Runner:
    dae, yfun, lift = _smooth_functions(model, np_, jit, energy)
    integ = ca.integrator("run", "cvodes", dae, 0.0, list(grid[1:]), _cvodes_opts(rtol, atol))
    return _Runner(Buffered(integ), Buffered(yfun.map(len(grid), [False, True, False],
                                                      [False])),
                   np.asarray(grid), Buffered(lift))


# BDF orders up to 3 at the default tolerances: the smooth releases and steps (fingers,
# timers, the lock-up knee) have large higher derivatives that bound the steps of orders 4-5
# (a 4.5 s run at 1e-6: 3221 steps at order 5, 2743 at 4, 2576 at 3, 4369 at 2; the ET moves
# 18 us from a run at 1e-10 tolerances, against 1 us at order 5). Tighter, the higher orders
# win again (at 1e-7: 3405 steps at order 5, 4508 at 3): there CVODES keeps its 5
LOW_ORDER_RTOL = 1e-6  # at this relative tolerance and looser
LOW_BDF_ORDER = 3


def _cvodes_opts(rtol: float, atol: float) -> dict:
    return {"reltol": rtol, "abstol": atol, "max_num_steps": 200000,
            "max_order": LOW_BDF_ORDER if rtol >= LOW_ORDER_RTOL else 5}


@lru_cache(maxsize=16)
def _smooth_functions(model: topfuel.TopFuel, np_: int, jit: bool, energy: bool = True
                      ) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The DAE (scaled states; with ``energy``, the energy quadratures), the output function
    ``y(x, p, t)`` and ``lift``: p -> the DAE's parameters, p with its parameter-only
    subexpressions (model/hoist.py: a 4.5 s run evaluates the right-hand side about 3000
    times, these once). With ``jit``, the DAE and the outputs compiled (model/jit_cache.py:
    once per machine), else interpreted. Without a compiler: interpreted, with one
    warning."""
    xs = ca.SX.sym("xs", model.nx)
    p = ca.SX.sym("p", np_)
    t = ca.SX.sym("t")
    x = xs * STATE_SCALE
    none = ca.SX(0, 1)
    # common subexpressions merged (ca.cse): the right-hand side 3275 -> 2817 operations,
    # the quadratures, which share most of theirs, 881 -> 46 more
    if energy:
        ode, quad = ca.cse([model.f(x, p, t) / STATE_SCALE, model.q(x, p, t) / ENERGY_SCALE])
    else:
        ode, quad = ca.cse(model.f(x, p, t) / STATE_SCALE), none
    (ode, quad), pe, pe_of_p = hoist.lift([ode, quad], p)
    dae = ca.Function("dae", [t, xs, none, pe, none], [ode, none, quad, none], ca.dyn_in(),
                      ca.dyn_out())
    lift = ca.Function("lift", [p], [pe_of_p])
    xo = ca.SX.sym("x", model.nx)
    yfun = ca.Function("y", [xo, p, t], [model.y(xo, p, t)])
    if not jit:  # lift stays interpreted: once a run, 0.05 ms, where gcc takes 6 s over it
        return dae, yfun, lift
    try:
        dae_c, y_c = jit_cache.load([dae, yfun], lambda: [*_cvodes_functions(dae), yfun],
                                    tag="cvodes", check=_cvodes_probe)
    except jit_cache.JitError as exc:
        warnings.warn(f"JIT compilation failed, running interpreted: {exc}", RuntimeWarning,
                      stacklevel=5)
        return dae, yfun, lift
    return dae_c, y_c, lift


def _cvodes_functions(dae: ca.Function) -> list[ca.Function]:
    """What CVODES builds from ``dae`` (it looks them up by name in a compiled library: the
    right-hand side, the quadratures, the Jacobian), and ``dae`` itself as calls to them."""
    probe = ca.integrator("probe", "cvodes", dae, 0.0, [1.0], _cvodes_opts(1e-6, 1e-6))
    made = [probe.get_function(n) for n in probe.get_function() if n != dae.name()]
    ins = [ca.MX.sym(dae.name_in(i), dae.sparsity_in(i)) for i in range(dae.n_in())]
    found: dict[str, ca.MX] = {}
    for f in made:
        if f.name_in() == dae.name_in() and set(f.name_out()) & set(dae.name_out()):
            found.update(zip(f.name_out(), f.call(ins), strict=True))
    outs = []
    for i, name in enumerate(dae.name_out()):
        if name in found and found[name].sparsity() == dae.sparsity_out(i):
            outs.append(found[name])
        elif dae.nnz_out(i) == 0:
            outs.append(ca.MX(dae.sparsity_out(i)))
        else:  # not covered by what CVODES made: compile the DAE itself too
            return [dae, *made]
    return [ca.Function(dae.name(), ins, outs, dae.name_in(), dae.name_out()), *made]


def _cvodes_probe(compiled: list[ca.Function]) -> None:
    """Raises ``RuntimeError`` if CVODES does not find what it needs in the library."""
    ca.integrator("probe", "cvodes", compiled[0], 0.0, [1.0], _cvodes_opts(1e-6, 1e-6))


def _grid(t_end: float, rate_hz: float) -> np.ndarray:
    n = int(round(t_end * rate_hz))
    return np.linspace(0.0, n / rate_hz, n + 1)


def _frame(model, ys, ts, xs, qs) -> tuple[Columns, np.ndarray]:
    ys = np.asarray(ys)
    cols = {"time_s": np.asarray(ts, dtype=float)}
    cols.update((name, ys[i]) for i, name in enumerate(model.outputs))
    if qs is not None:  # the energy terms (not integrated for a run that needs no audit)
        cols.update((name, np.asarray(qs[i])) for i, name in enumerate(topfuel.ENERGY))
    cols["clutch_heat_J"] = np.asarray(xs[9])
    return Columns(cols), np.asarray(xs)


def simulate(params: ParameterSet, formulation: str = "smooth", *, t_end_s: float | None = None,
             rate_hz: float = 100.0, sharpness: Sharpness | None = None,
             rtol: float = 1e-6, atol: float = 1e-6, switched_step_s: float = 1e-3,
             jit: bool = False, energy: bool = True) -> Simulation:
    """Run the car from the hit to the finish line of the track (a little beyond, so the trap
    speed is defined; at most 12 s), or to ``t_end_s``.

    ``rate_hz`` is the output rate. ``jit`` runs the equations compiled with the system C
    compiler, about twice as fast: compiled once per machine (seconds) and cached on disk
    (``TOPFUEL_JIT_CACHE``, model/jit_cache.py), later loaded in milliseconds.
    Tolerances apply to the scaled states (``STATE_SCALE``). ``energy=False`` (smooth only)
    leaves the energy quadratures out (no energy audit, the same trajectory: CVODES does not
    control their error), which a sweep does not read."""
    t0 = time.perf_counter()
    lay, p = build(params, sharpness)
    model = topfuel.build(lay, formulation)
    distance_m = params.track["distance_ft"] * FT_TO_M + params.track["rollout_m"]
    horizon = t_end_s if t_end_s is not None else 5.5
    while True:
        if formulation == "smooth":
            df, xs = _run_smooth(model, lay, p, horizon, rate_hz, rtol, atol, jit, energy)
        else:
            df, xs = _run_switched(model, lay, p, horizon, rate_hz, switched_step_s, rtol, atol)
        if t_end_s is not None or df["distance_m"][-1] > distance_m + 1.0:
            break
        if horizon >= 12.0:
            raise SimulationError(
                f"the car did not reach {params.track['distance_ft']:g} ft within 12 s "
                f"(covered {df['distance_m'][-1] / FT_TO_M:.0f} ft)")
        horizon = min(12.0, horizon * 1.6)
    return Simulation(df, params, formulation, time.perf_counter() - t0, lay, p, xs)


def _run_smooth(model, lay, p, t_end, rate_hz, rtol, atol, jit, energy=True):
    grid = _grid(t_end, rate_hz)
    run = _smooth_runner(model, lay.size, tuple(grid), rtol, atol, jit, energy)
    x0 = np.asarray(model.x0(p)).ravel()
    run.lift.evaluate(p)
    try:
        run.integrator.evaluate(x0=x0 / STATE_SCALE, p=run.lift.outs[0])
    except RuntimeError as exc:
        raise SimulationError(f"CVODES failed: {str(exc).splitlines()[-1]}") from None
    xs = np.hstack([x0[:, None], run.integrator.out("xf") * STATE_SCALE[:, None]])
    qs = (np.hstack([np.zeros((len(topfuel.ENERGY), 1)),
                     run.integrator.out("qf") * ENERGY_SCALE]) if energy else None)
    run.outputs.evaluate(xs, p, grid)
    return _frame(model, run.outputs.out(0), grid, xs, qs)


@lru_cache(maxsize=8)
def _step_integrator(model: topfuel.TopFuel, np_: int, rtol: float, atol: float):
    x = ca.SX.sym("x", model.nx)
    pe = ca.SX.sym("pe", np_ + model.nu + 2)  # p, u, t_start, dt
    tau = ca.SX.sym("tau")  # normalised time in [0, 1]
    p, u = pe[:np_], pe[np_:np_ + model.nu]
    t_start, dt = pe[np_ + model.nu], pe[np_ + model.nu + 1]
    t = t_start + tau * dt
    xu = x * STATE_SCALE
    dae = {"x": x, "p": pe, "t": tau, "ode": dt * model.f(xu, p, t, u) / STATE_SCALE,
           "quad": dt * model.q(xu, p, t, u) / ENERGY_SCALE}
    opts = {"reltol": rtol, "abstol": atol, "max_num_steps": 100000}
    return ca.integrator("step", "cvodes", dae, 0.0, 1.0, opts)


def _run_switched(model, lay, p, t_end, rate_hz, step_s, rtol, atol):
    off = lay.offsets()
    fire = p[off["setup.timers.fire_s"]]
    out_grid = _grid(t_end, rate_hz)
    steps = np.unique(np.round(np.concatenate([np.arange(0.0, t_end + 1e-12, step_s),
                                               fire[fire < t_end], out_grid]), 9))
    integ = _step_integrator(model, lay.size, rtol, atol)
    latch = topfuel.initial_latch(lay, p)
    x = np.asarray(model.x0(p)).ravel() / STATE_SCALE
    q = np.zeros(len(topfuel.ENERGY))
    xs, qs, us, ts = [x.copy()], [q.copy()], [], [0.0]
    margin = model.margin
    # the latch's band (topfuel.LATCH_BAND_RAD): the default smooth release's half-width,
    # where the smooth status reaches 0. Narrower, a finger that wear and the bearing hold at
    # its release point chatters between 1 ms steps; wider, the switched model keeps clamping
    # a finger that wear has handed back to the bearing long after the smooth one has let it
    # go (with a band 3x wider, 40 ms later and 1.5x the logger noise in cannon pressure)
    band = topfuel.LATCH_BAND_RAD
    for k in range(len(steps) - 1):
        ta, tb = steps[k], steps[k + 1]
        flags = (fire <= ta + 1e-12).astype(float)
        u = np.concatenate([latch, flags])
        if k == 0:
            us.append(u)
        try:
            res = integ(x0=x, p=np.concatenate([p, u, [ta, tb - ta]]))
        except RuntimeError as exc:
            raise SimulationError(f"CVODES failed at t = {ta:.3f} s: "
                                  f"{str(exc).splitlines()[-1]}") from None
        x = np.asarray(res["xf"]).ravel()
        q = q + np.asarray(res["qf"]).ravel()
        # the seed's one-way switch, against chatter: a finger reaching the pressure plate
        # (margin 0) stays free; only when pack wear has moved the plate back by more than
        # the band (margin below -band) does the bearing catch it again
        mg = np.asarray(margin(x * STATE_SCALE, p)).ravel()
        latch = np.where(mg >= 0.0, 1.0, np.where(mg < -band, 0.0, latch))
        xs.append(x)
        qs.append(q.copy())
        ts.append(tb)
        us.append(np.concatenate([latch, (fire <= tb + 1e-12).astype(float)]))
    ts_a = np.asarray(ts)
    keep = np.isin(np.round(ts_a, 9), np.round(out_grid, 9))
    xs_a = np.array(xs).T[:, keep] * STATE_SCALE[:, None]
    qs_a = np.array(qs).T[:, keep] * ENERGY_SCALE
    us_a = np.array(us).T[:, keep]
    ts_k = ts_a[keep]
    ys = model.y.map(len(ts_k), [False, True, False, False], [False])(xs_a, p, ts_k[None, :],
                                                                   us_a)
    return _frame(model, ys, ts_k, xs_a, qs_a)
