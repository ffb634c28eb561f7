"""Single shooting on the simulated model: Levenberg-Marquardt with forward-sensitivity
Jacobians, refreshed at every accepted step.

The robust way to the optimum when the collocation NLP does not converge (a start far from the
data, a model on the edge of tyre smoke), and the peer the collocation is benchmarked against:
the same residuals, priors and bounds, the same CVODES simulation and sensitivity equations as
the polish (``polish.py``). Each iteration is one simulation (per trial step) and one
sensitivity Jacobian. Damping follows the gain ratio (Nielsen): a step that does as well as
its linear model predicts loosens the damping, a poor one tightens it. Converged when a full
Gauss-Newton step would gain almost nothing (``polish.CONVERGED_GAIN``: it would move no
parameter by more than 0.14 of its standard error), or when the last ``STALL_STEPS`` steps
together gained less than ``STALL_GAIN`` (a crawl along a valley the data cannot tell apart).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from tuner import interrupt

from .polish import (
    CONVERGED_GAIN,
    Polish,
    _decrease,
    at_minimum,
    horizon,
    simulate,
    simulated_jacobian,
    timers_ok,
)
from .problem import Problem

# the trust box: the largest move of one parameter in one step, in prior standard deviations;
# it grows while the linear model predicts well and shrinks when it does not
START_RADIUS_SD, MIN_RADIUS_SD, MAX_RADIUS_SD = 1.0, 1e-3, 1.0
# a crawl: the last STALL_STEPS accepted steps gained less than STALL_GAIN together (cost
# units: 0.5 chi-square; 0.05 is a tenth of a chi-square unit, below any weight of evidence).
# [ours]: chosen on that scale, not fitted to a campaign; on the 80 runs of four seeds it
# cut crawls of up to 20 steps and moved no fit's cost by more than 0.71
STALL_STEPS, STALL_GAIN = 5, 0.05
# a growing window's stage is a warm start for the next: it has arrived when a full
# Gauss-Newton step would move no parameter by more than one standard error of that window
# (a gain of 0.5, ``polish.at_minimum``) [ours: on that scale, not fitted to a campaign]
WINDOW_GAIN = 0.5


def level_basis(prob: Problem) -> np.ndarray:
    """Columns spanning the coarse directions of z: each table-valued group (the friction
    table, the downforce table, the fuel tune, both wear tables) moved as a whole, every other
    parameter on its own."""
    tables = ("clutch_mu", "engine_multiplier")
    cols, seen = [], set()
    for k, f in enumerate(prob.free):
        key = (f.group, f.run) if f.group in tables or f.name.startswith(
            "car.aero.downforce") else None
        if f.name.startswith("car.aero.downforce"):
            key = ("downforce", f.run)
        if key is None:
            c = np.zeros(prob.n_z)
            c[k] = 1.0
            cols.append(c)
        elif key not in seen:
            seen.add(key)
            c = np.array([1.0 if (g.group == f.group and g.run == f.run
                                  and (key[0] != "downforce"
                                       or g.name.startswith("car.aero.downforce")))
                          else 0.0 for g in prob.free])
            cols.append(c)
    return np.column_stack(cols)


def shoot(prob: Problem, z0: np.ndarray, sharp: np.ndarray, *, max_iter: int = 40,
          rel_tol: float = 1e-6, wall_s: float | None = None, coarse_first: bool = True,
          coarse_max_iter: int | None = None, log: Callable[[str], None] | None = None
          ) -> Polish:
    """Levenberg-Marquardt from ``z0`` on the simulated residuals. With ``coarse_first`` the
    tables first move as a whole (``level_basis``: a few levels instead of dozens of nodes,
    where a friction table and the counterweights trade against each other), then every
    parameter is free from there. Converged when a full Gauss-Newton step would lower the
    cost by less than ``rel_tol`` of it or ``polish.CONVERGED_GAIN``, or when its steps
    stall (``lm``'s ``stall``); stopped after ``max_iter`` Jacobians (the coarse stage:
    ``coarse_max_iter``) or ``wall_s`` seconds."""
    t0 = time.perf_counter()
    z = np.asarray(z0, float)
    iters = 0
    if coarse_first:
        B = level_basis(prob)
        if B.shape[1] < prob.n_z:
            c = lm(prob, z, sharp, B, coarse_max_iter or max_iter, 1e-4, wall_s, log)
            if np.isfinite(c.cost):
                z, iters = c.z, c.iterations
                if log:
                    log(f"  shooting, tables as levels: cost {c.cost_start:.6g} -> "
                        f"{c.cost:.6g} in {c.iterations} steps")
    left = None if wall_s is None else max(1.0, wall_s - (time.perf_counter() - t0))
    out = lm(prob, z, sharp, np.eye(prob.n_z), max_iter, rel_tol, left, log)
    out.iterations += iters
    out.wall_s = time.perf_counter() - t0
    return out


def data_mask(prob: Problem, t_end_s: float | None, t_start_s: float | None = None
              ) -> np.ndarray | None:
    """Weights of the residual rows that keep the data from ``t_start_s`` to ``t_end_s``
    (and every prior and smoothness row); None for all the data."""
    if t_end_s is None and t_start_s is None:
        return None
    parts = []
    for rn in prob.runs:
        nch = rn.data.y.shape[0]
        t_obs = rn.data.t_s[rn.obs_idx // nch]
        keep = np.ones(len(t_obs), bool)
        if t_end_s is not None:
            keep &= t_obs <= t_end_s
        if t_start_s is not None:
            keep &= t_obs >= t_start_s
        parts.append(keep.astype(float))
    n_rest = prob.n_z + prob.smooth_rows.shape[0]
    return np.concatenate([*parts, np.ones(n_rest)])


def windowed(prob: Problem, sharp: np.ndarray, stages: list[tuple[float | None, float | None,
                                                                   int]],
             *, coarse_max_iter: int = 5, max_iter: int = 60, z0: np.ndarray | None = None,
             points: list[tuple[np.ndarray, bool]] | None = None,
             log: Callable[[str], None] | None = None) -> Polish:
    """Levenberg-Marquardt over growing data windows, from the prior (or from ``z0``):
    ``stages`` of (t_start, t_end, Jacobians) each start from the last one's point (the
    first, from the prior, with the tables as levels for ``coarse_max_iter`` steps), then
    all the data for ``max_iter`` Jacobians. The result is the last stage's; ``points``, if
    given, receives each window stage's end: (its point, whether it arrived before its
    Jacobians ran out); with ``max_iter`` 0 the whole run is not fitted (nor simulated: the
    result's cost is NaN); ``iterations`` counts this call's steps (from ``z0``: not those
    that led there). Each window is simulated to its end only (``polish.horizon``): the
    same cost in a fraction of the time."""
    t0 = time.perf_counter()
    z = np.zeros(prob.n_z) if z0 is None else np.asarray(z0, float).copy()
    steps = 0
    for k, (a, b, its) in enumerate(stages):
        m = data_mask(prob, b, a)
        if k == 0 and z0 is None:
            B = level_basis(prob)
            if B.shape[1] < prob.n_z:
                c = lm(prob, z, sharp, B, coarse_max_iter, 1e-4, None, None, m)
                if np.isfinite(c.cost):
                    z, steps = c.z, steps + c.iterations
        c = lm(prob, z, sharp, np.eye(prob.n_z), its, 1e-6, None, None, m,
               gain_tol=WINDOW_GAIN)
        if np.isfinite(c.cost):
            z, steps = c.z, steps + c.iterations
        if points is not None:
            points.append((z, bool(c.converged)))
        if log:
            log(f"  shooting, window {a or 0:g}-{b if b is not None else 'end'} s: cost "
                f"{c.cost:.6g} in "
                f"{c.iterations} steps")
    if max_iter == 0:  # the windows only: where they end, not simulated again
        return Polish(False, z, np.array([]), np.nan, np.nan, steps, time.perf_counter() - t0,
                      None, None, "the windows only")
    out = lm(prob, z, sharp, np.eye(prob.n_z), max_iter, 1e-6, None, None)
    out.iterations += steps
    out.wall_s = time.perf_counter() - t0
    return out


def lm(prob: Problem, z0: np.ndarray, sharp: np.ndarray, B: np.ndarray, max_iter: int,
        rel_tol: float, wall_s: float | None, log, mask: np.ndarray | None = None, *,
        stop_below: float | None = None, min_gain: float | None = None,
        stall: bool = True, gain_tol: float = CONVERGED_GAIN) -> Polish:
    """Levenberg-Marquardt in the span of B's columns (z = z0 + B y), on the residual rows
    weighted by ``mask`` (all of them by default; a window of the data is simulated only to
    its end, ``polish.horizon``: then its mesh states are NaN after the window, its sample
    states end there and it holds no Jacobian). Stopped early (not converged) once the cost
    is below ``stop_below``, or when an accepted step gains less than ``min_gain``. With
    ``stall``, converged when the last ``STALL_STEPS`` steps gained less than ``STALL_GAIN``
    together, none of them backed off a trial that broke the timer order or did not
    simulate (a fit pressed against that wall is not at a minimum). Converged, too, when a
    full Gauss-Newton step would gain less than ``rel_tol`` of the cost or ``gain_tol``
    (``polish.at_minimum``)."""
    t0 = time.perf_counter()
    lo_z = np.array([f.lo for f in prob.free])
    hi_z = np.array([f.hi for f in prob.free])
    z = np.clip(np.asarray(z0, float), lo_z, hi_z)
    full = B.shape[1] == prob.n_z and np.array_equal(B, np.eye(prob.n_z))
    lo, hi = (lo_z, hi_z) if full else (np.full(B.shape[1], -np.inf),
                                        np.full(B.shape[1], np.inf))
    keep = horizon(prob, mask)
    first = simulate(prob, z, sharp, keep)
    if first is None:
        return Polish(False, z, np.array([]), np.inf, np.inf, 0, time.perf_counter() - t0,
                      None, None, "the simulation at the start failed")
    R, w, xs, trajs = first
    m = np.ones(len(R)) if mask is None else mask
    R = R * m
    sd = np.array([f.prior_sd for f in prob.free])
    cost = cost0 = 0.5 * float(R @ R)
    lam, nu, steps, converged, msg = 1e-3, 2.0, 0, False, ""
    gain = np.inf  # of the last accepted step
    costs = [cost]  # after each accepted step
    radius = START_RADIUS_SD
    Jy = None
    for it in range(max_iter):
        interrupt.check()
        Jy = simulated_jacobian(prob, z, sharp, trajs, None if full else B, keep) * m[:, None]
        H, g = Jy.T @ Jy, Jy.T @ R
        y0 = z if full else np.zeros(B.shape[1])
        if at_minimum(y0, g, H, lo, hi, cost, rel_tol, gain_tol):
            converged, msg = True, "converged"
            break
        accepted = blocked = False
        for _ in range(12):
            yt, _ = _decrease(y0, g, H, lam, lo, hi)
            step = (yt - y0) if full else yt
            # a trust box: no parameter moves more than ``radius`` prior sds in one step
            dz = step if full else B @ step
            big = float(np.max(np.abs(dz) / sd)) / radius
            clipped = big > 1.0
            if clipped:
                step, dz = step / big, dz / big
            predicted = float(-(g @ step) - 0.5 * step @ H @ step)
            zt = np.clip(z + dz, lo_z, hi_z)
            trial = simulate(prob, zt, sharp, keep) if timers_ok(prob, zt) else None
            blocked = blocked or trial is None  # out of the timer order, or no simulation
            if trial is not None:
                trial = (trial[0] * m, *trial[1:])
            new = 0.5 * float(trial[0] @ trial[0]) if trial is not None else np.inf
            if new < cost and predicted > 0:
                gain = cost - new
                rho = (cost - new) / predicted
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                lam, nu = max(lam, 1e-9), 2.0
                if rho > 0.75 and clipped:
                    radius = min(2.0 * radius, MAX_RADIUS_SD)
                elif rho < 0.25:
                    radius = max(0.5 * radius, MIN_RADIUS_SD)
                z, (R, w, xs, trajs), cost = zt, trial, new
                accepted, steps = True, steps + 1
                break
            lam, nu = lam * nu, nu * 2.0
            radius = max(0.5 * radius, MIN_RADIUS_SD)
        if log:
            log(f"  shooting step {it + 1:3d}  cost {cost:12.6g}  damping {lam:8.2g}  "
                f"box {radius:6.3g} sd")
        if not accepted:
            msg = "no further decrease"
            # at a minimum the full step predicts no gain either: judge by the model
            converged = at_minimum(y0, Jy.T @ R, Jy.T @ Jy, lo, hi, cost, 1e-3, gain_tol)
            break
        if wall_s is not None and time.perf_counter() - t0 > wall_s:
            msg = f"stopped at the {wall_s:g} s cap"
            break
        if stop_below is not None and cost < stop_below:
            msg = f"below {stop_below:.6g}"
            break
        if min_gain is not None and gain < min_gain:
            msg = f"a step gained less than {min_gain:g}"
            break
        # a step that had to back off an infeasible trial creeps along a wall, not a valley:
        # the stall counts only unblocked steps
        costs = [cost] if blocked else [*costs, cost]
        if stall and len(costs) > STALL_STEPS and costs[-STALL_STEPS - 1] - cost < STALL_GAIN:
            converged = True
            msg = (f"converged: the last {STALL_STEPS} steps gained "
                   f"{costs[-STALL_STEPS - 1] - cost:.3g} together")
            if full and mask is None:  # the covariance's Jacobian, at the final point
                Jy = simulated_jacobian(prob, z, sharp, trajs, None, keep)
            break
    else:
        msg = f"stopped after {max_iter} Jacobians"
    # the full Jacobian (for the covariance), taken at the top of the last iteration when all
    # of z was free and all the data weighed: at the final z when converged, one step behind
    # it when stopped early
    J = Jy if full and mask is None else None
    return Polish(converged, z, w, cost, cost0, steps, time.perf_counter() - t0, J, xs, msg,
                  label="single shooting (sensitivity LM)")
