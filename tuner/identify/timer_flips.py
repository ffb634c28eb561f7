"""A timer on the wrong side of a finger release: the basin across it, tried.

In the seed's cannon (eqs 13-17) a jet's bleed shows only at the finger releases after it
(eqs 1-12; ``timers_seen.py``), so the cost of a run is a staircase in each timer with a step
at every release, smoothed by the sigmoidal release. A local fit can end with a timer just
before a release that it truly fired after (or the other way round): the other side needs
the rest of the car to move with it (the fuel tune and drag that pace the releases, the
counterweights), which no step along the timer alone finds. Each timer that ends within
``FLIP_WINDOW_S`` of a release of the fitted run is put at its mirror image across that
release and held there while every other parameter follows (Levenberg-Marquardt, until it
beats the fit or a step gains less than ``HOLD_MIN_GAIN``), then all are freed; the lower
cost is kept.

SYNTHETIC campaign run camp05 (``benchmarks/identify_campaign.py``, seed 2026): the shooting
ended at cost 397.59 (every channel within 1.22x the log's noise) with timer 6 9.7 ms before
a release it truly fires 9.5 ms after; put across it (cost 877), the rest of the car followed
to 389 in four steps, and freed the fit ended at 379.86 (the collocation's optimum): the
worst error of what the log shows of the timers went from 34.5 ms to 9.1 ms.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .polish import BETTER_COST, Polish, simulate, timers_ok
from .problem import TIMER_GAP_S, TIMER_SCALE_S, Problem
from .shooting import lm
from .timers_seen import release_times_s
from .transcription import outputs_at

FLIP_WINDOW_S = 0.015  # a timer this close to a release may be on its wrong side (ours: the
#                        three found on two SYNTHETIC campaigns sat 4.6-9.7 ms from theirs)
FLIP_MIN_S = 0.005  # the mirror image at least this far across the release (ours)
MAX_FLIPS = 3  # candidates tried per fit, the closest first (ours: a failed try costs 1.6-3 s,
#               a kept one about 5 s)
HOLD_MAX_ITER = 12  # Jacobians with the timer held across the release (ours: camp05's
#                    held fit beat the kept one in 4)
FREE_MAX_ITER = 30  # then all free (ours: camp05's ended in 6)
HOLD_MIN_GAIN = 0.5  # a held step that gains less than one chi-square unit: it stays (ours)


def releases_s(prob: Problem, z: np.ndarray, sharp: np.ndarray, sim: tuple | None = None
               ) -> list[list[float]] | None:
    """Per run, the finger release events of the simulated fit at ``z`` (``sim``: its
    ``polish.simulate`` if already taken; None when a simulation fails or a run is simulated
    by a worker process)."""
    if prob.extras.get("run_pool") is not None:  # the trajectories stay in the workers
        return None
    sim = simulate(prob, z, sharp) if sim is None else sim
    if sim is None or any(tr is None for tr in sim[3]):
        return None
    out = []
    for r, rn in enumerate(prob.runs):
        grid = prob.extras["polish_sims"][r].grid
        free = outputs_at(rn.m, sim[3][r] * rn.x_scale[:, None], prob.p_of(z, r, sharp), grid,
                          ("fingers_free",))[0]
        out.append(release_times_s(grid, free))
    return out


def candidates(prob: Problem, z: np.ndarray, releases: list[list[float]]
               ) -> list[tuple[float, int, float, float]]:
    """(distance s, parameter index, release s, mirrored time s) of every free timer within
    ``FLIP_WINDOW_S`` of a release of its run whose mirror image across the nearest release
    keeps the timer order and the parameter's bounds, the closest first."""
    prior = prob.prior_values()
    names = [rn.data.name for rn in prob.runs]
    out = []
    for k, f in enumerate(prob.free):
        if f.group != "timers":
            continue
        r = 0 if f.run is None else names.index(f.run)
        t = f.value(z[k], prior[k])
        if not releases[r]:
            continue
        e = min(releases[r], key=lambda x: abs(x - t))
        d = t - e
        if abs(d) >= FLIP_WINDOW_S:
            continue
        t_new = e - np.sign(d or 1.0) * max(abs(d), FLIP_MIN_S)
        z_new = z.copy()
        z_new[k] = (t_new - prior[k]) / TIMER_SCALE_S
        if t_new >= TIMER_GAP_S and f.lo <= z_new[k] <= f.hi and timers_ok(prob, z_new):
            out.append((abs(d), k, e, t_new))
    return sorted(out)


def across_releases(prob: Problem, sh: Polish, sharp: np.ndarray,
                    log: Callable[[str], None] | None = None, sim: tuple | None = None
                    ) -> Polish:
    """``sh`` (a converged shooting fit; ``sim`` its simulation, if taken), or the better
    fit found with one of its timers moved across the release it ended next to (module
    docstring)."""
    t0 = time.perf_counter()
    rel = releases_s(prob, sh.z, sharp, sim)
    if rel is None:
        return sh
    best, tried, done = sh, 0, set()
    prior = prob.prior_values()
    todo = candidates(prob, sh.z, rel)
    while todo and tried < MAX_FLIPS:
        d, k, e, t_new = todo.pop(0)
        tried += 1
        done.add(k)
        f = prob.free[k]
        t_was = f.value(best.z[k], prior[k])
        z2 = best.z.copy()
        z2[k] = (t_new - prior[k]) / TIMER_SCALE_S
        # held until it beats the fit (then all free), or gains too little to reach it
        held = lm(prob, z2, sharp, np.delete(np.eye(prob.n_z), k, axis=1), HOLD_MAX_ITER,
                   1e-4, None, None, stop_below=best.cost - BETTER_COST,
                   min_gain=HOLD_MIN_GAIN)
        if not held.cost < best.cost - BETTER_COST:  # the car does not follow: the basin holds
            if log:
                log(f"  {f.name} {t_was:.3f} s, {d * 1e3:.1f} ms from the release at "
                    f"{e:.3f} s: across it at {t_new:.3f} s the fit ends at cost "
                    f"{held.cost:.6g} (against {best.cost:.6g}): it stays")
            continue
        free = lm(prob, held.z, sharp, np.eye(prob.n_z), FREE_MAX_ITER, 1e-6, None, None)
        if log:
            log(f"  {f.name} {t_was:.3f} s, {d * 1e3:.1f} ms from the release at {e:.3f} s: "
                f"across it the fit ends at cost {free.cost:.6g} (against {best.cost:.6g}, "
                f"{'converged' if free.converged else free.message}), "
                f"{f.name} {f.value(free.z[k], prior[k]):.3f} s")
        if free.converged and free.cost < best.cost - BETTER_COST:
            free.iterations += best.iterations + held.iterations
            free.cost_start = sh.cost_start
            free.label = sh.label
            best = free
            rel = releases_s(prob, best.z, sharp)  # the releases have moved with the car
            todo = [c for c in candidates(prob, best.z, rel) if c[1] not in done] if rel else []
    if best is not sh:
        best.wall_s = sh.wall_s + (time.perf_counter() - t0)
        best.message = f"{best.message}; a timer moved across a finger release"
    elif tried and log:
        log(f"  {tried} timer{'s' if tried > 1 else ''} next to a release tried across it: "
            f"no better fit ({time.perf_counter() - t0:.1f} s)")
    return best
