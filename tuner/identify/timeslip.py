"""Timeslip-only fits: the car's levels and a few shape parameters from the increments, by
least squares over forward simulations of the smooth model (scipy ``least_squares``, forward
differences).

A timeslip has a handful of numbers, so every free parameter carries a Gaussian prior (in log
space for factors) that keeps the fit posed when the slip is short:

- levels: the engine (the whole fuel tune scaled), the clutch friction (the whole table), the
  drag coefficient and the track grip;
- shape: a shift of all six timers, the launch rpm, the counterweights on the primary and on
  the secondary levers (each group scaled), and the fuel tune's shape over the run (a
  multiplicative correction with nodes at 0, 0.5, 1, 2, 3 and 4 s, interpolated between, with a
  smoothness prior on its second differences). The levels alone cannot move the increments
  against each other; these can, each by a bounded, physically plain amount.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

import model
from tuner import interrupt
from tuner.errors import SolverError, UserError

# group -> (parameter names, prior sd in z units, z unit)
SHAPE_NODES_S = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0)
GROUPS = {
    "engine_level": (("engine_level",), 0.1),
    "clutch_mu_level": (("clutch_mu_level",), 0.2),
    "drag_coefficient": (("drag_coefficient",), 0.3),
    "grip_factor": (("grip_factor",), 0.1),
    "timer_shift": (("timer_shift",), 1.0),  # z x TIMER_SHIFT_S: a 50 ms sd
    "launch_rpm": (("launch_rpm",), 0.07),  # log: ~300 rpm at 4200
    "finger_weights": (("primary_weights", "secondary_weights"), 0.2),
    "engine_shape": (tuple(f"engine_shape_{t:g}s" for t in SHAPE_NODES_S), 0.1),
}
LEVELS = GROUPS  # the timeslip groups (``tuner fit --free`` for a timeslip)
TIMER_SHIFT_S = 0.05
SHAPE_SMOOTH_SD = 0.08  # second differences of the tune's log-correction [ours]
SIGMA_ET_S = 0.003  # [ours] model error of an increment, above the 1 ms slip resolution
SIGMA_MPH = 1.5  # facts.md residual scale of speeds
FD_STEP = 2e-3  # z units: 0.2 % of a level
WARN_SIGMA = 3.0  # a residual beyond this many sigma is a warning


def parse_groups(text: str | None) -> tuple[str, ...]:
    """The timeslip groups named in ``--free`` (all when none is given)."""
    names = [g.strip() for g in (text or "").split(",") if g.strip()]
    unknown = [g for g in names if g not in GROUPS]
    if unknown:
        raise UserError(f"unknown timeslip group {unknown[0]!r} (a timeslip fits: "
                        f"{', '.join(GROUPS)})")
    return tuple(names) or tuple(GROUPS)


def _expand(groups: tuple[str, ...]) -> tuple[list[str], np.ndarray]:
    names, sd = [], []
    for g in groups:
        ps, s = GROUPS[g]
        names += list(ps)
        sd += [s] * len(ps)
    return names, np.array(sd)


def apply_levels(ps: model.ParameterSet, z: dict[str, float]) -> model.ParameterSet:
    """The parameter set with each parameter's ``z`` applied."""
    car, setup, track = (copy.deepcopy(d) for d in (ps.car, ps.setup, ps.track))
    mult = car["engine"]["multiplier"]
    f = np.asarray(mult["factor"], float)
    if "engine_level" in z:
        f = f * math.exp(z["engine_level"])
    shape = [z.get(f"engine_shape_{t:g}s", 0.0) for t in SHAPE_NODES_S]
    if any(shape):
        # the correction lives on the shape nodes: put them in the table so it is exact
        t_old = np.asarray(mult["time_s"], float)
        t_new = np.unique(np.concatenate([t_old, SHAPE_NODES_S]))
        f = np.interp(t_new, t_old, f) * np.exp(np.interp(t_new, SHAPE_NODES_S, shape))
        mult["time_s"] = [float(t) for t in t_new]
    mult["factor"] = [float(v) for v in f]
    if "clutch_mu_level" in z:
        k = math.exp(z["clutch_mu_level"])
        car["clutch"]["mu"]["value"] = [[v * k for v in row] for row in car["clutch"]["mu"]
                                        ["value"]]
    if "drag_coefficient" in z:
        car["aero"]["drag_coefficient"] *= math.exp(z["drag_coefficient"])
    if "grip_factor" in z:
        track["grip_factor"] *= math.exp(z["grip_factor"])
    if "timer_shift" in z:
        setup["timers"]["fire_s"] = [t + TIMER_SHIFT_S * z["timer_shift"]
                                     for t in setup["timers"]["fire_s"]]
    if "launch_rpm" in z:
        setup["engine"]["launch_rpm"] *= math.exp(z["launch_rpm"])
    groups = [f["group"] for f in car["clutch"]["finger"]]
    for grp in ("primary", "secondary"):
        if f"{grp}_weights" in z:
            k = math.exp(z[f"{grp}_weights"])
            setup["fingers"]["added_mass_g"] = [
                g * k if fg == grp else g
                for g, fg in zip(setup["fingers"]["added_mass_g"], groups, strict=True)]
    return model.ParameterSet.from_docs(car, setup, track, dict(ps.sources))


def increment_keys(slip: dict[str, float]) -> list[str]:
    """The slip's finite figures in track order: 60 ft, 330 ft, 330 ft mph, 660 ft, ..."""
    keys = [k for k in slip if (k.startswith("et_") or k.startswith("mph_"))
            and math.isfinite(slip[k])]

    def order(k: str) -> tuple[int, int]:
        ft = int(k[3:-4]) if k.startswith("et_") else int(k[4:-2])
        return ft, 0 if k.startswith("et_") else 1

    return sorted(keys, key=order)


@dataclass
class TimeslipFit:
    names: list[str]
    factors: np.ndarray  # fitted factor on the prior (levels, shape) or shift (timers, s)
    stderr_log: np.ndarray  # standard error in z units (log for factors; 50 ms for timers)
    residuals: dict[str, float]  # model - slip, per increment (s or mph), track order
    success: bool
    status: str
    nfev: int
    wall_s: float
    params: model.ParameterSet = field(repr=False, default=None)
    sigmas: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    measured: dict[str, float] = field(default_factory=dict)

    def relative_errors(self) -> dict[str, float]:
        """|model - slip| / slip per increment."""
        return {k: abs(v) / self.measured[k] for k, v in self.residuals.items()}


def fit_timeslip(ps: model.ParameterSet, slip: dict[str, float],
                 groups: tuple[str, ...] = tuple(GROUPS), max_nfev: int = 60) -> TimeslipFit:
    """Fit the named groups to a timeslip (keys like ``et_60ft_s``, ``mph_1000ft``)."""
    if not slip:
        raise UserError("the run has no timeslip")
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise UserError(f"unknown timeslip group {unknown[0]!r} (a timeslip fits: "
                        f"{', '.join(GROUPS)})")
    names, sd = _expand(tuple(groups))
    keys = increment_keys(slip)
    if not keys:
        raise UserError("the timeslip has no increments")
    last_ft = max(int(k[3:-4]) for k in keys if k.startswith("et_")) if any(
        k.startswith("et_") for k in keys) else 1000
    ps = ps.set("track.distance_ft", 1320.0 if last_ft > 1000 else 1000.0)
    meas = np.array([slip[k] for k in keys])
    sig = np.array([SIGMA_ET_S if k.startswith("et_") else SIGMA_MPH for k in keys])
    shape_idx = [names.index(f"engine_shape_{t:g}s") for t in SHAPE_NODES_S
                 if f"engine_shape_{t:g}s" in names]
    t0 = time.perf_counter()

    def metrics(z):
        sim = model.simulate(apply_levels(ps, dict(zip(names, z, strict=True))), "smooth",
                             rate_hz=200.0, rtol=1e-9, atol=1e-9, jit=True)
        mt = sim.metrics(shake=False)
        return np.array([mt.get(k, np.nan) for k in keys])

    def resid(z):
        try:
            m = metrics(z)
        except model.SimulationError as exc:
            interrupt.reraise_if_interrupted(exc)  # CVODES stopped by Ctrl-C
            m = np.full(len(keys), np.nan)
        r = (m - meas) / sig
        r = np.where(np.isfinite(r), r, 1e3)
        smooth = (np.diff(z[shape_idx], 2) / SHAPE_SMOOTH_SD if len(shape_idx) > 2
                  else np.zeros(0))
        return np.concatenate([r, z / sd, smooth])

    def jac(z, h=FD_STEP):
        # forward differences with an absolute step: scipy's relative step shrinks to
        # nothing near z = 0 and then differentiates the integrator's noise
        r0 = resid(z)
        return np.column_stack([(resid(z + h * e) - r0) / h for e in np.eye(len(z))])

    lo = np.full(len(names), -1.5)
    hi = np.full(len(names), 1.5)
    if "timer_shift" in names:
        k = names.index("timer_shift")
        first = min(ps.setup["timers"]["fire_s"])
        lo[k] = max(-4.0, -(first - 0.05) / TIMER_SHIFT_S)  # the first timer after 50 ms
        hi[k] = 4.0
    try:
        sol = least_squares(resid, np.zeros(len(names)), jac=jac, method="trf", x_scale=sd,
                            max_nfev=max_nfev, bounds=(lo, hi))
    except model.SimulationError as exc:
        raise SolverError(f"timeslip fit: the simulation failed: {exc}") from None
    J = sol.jac
    try:
        cov = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(J.T @ J)
    m = metrics(sol.x)
    res = dict(zip(keys, map(float, m - meas), strict=True))
    factors = np.array([TIMER_SHIFT_S * v if n == "timer_shift" else math.exp(v)
                        for n, v in zip(names, sol.x, strict=True)])
    warn = []
    for k, s_ in zip(keys, sig, strict=True):
        if abs(res[k]) > WARN_SIGMA * s_:
            unit = "s" if k.startswith("et_") else "mph"
            warn.append(f"{k}: model - slip {res[k]:+.3f} {unit} is {abs(res[k]) / s_:.1f} "
                        f"sigma: the model cannot match this increment")
    return TimeslipFit(names, factors, np.sqrt(np.clip(np.diag(cov), 0, None)), res,
                       bool(sol.success), sol.message, int(sol.nfev),
                       time.perf_counter() - t0,
                       apply_levels(ps, dict(zip(names, sol.x, strict=True))),
                       dict(zip(keys, map(float, sig), strict=True)), warn,
                       {k: float(slip[k]) for k in keys})
