"""``fit``: one call from runs to a ``FitResult`` (problem, solve, covariance, result)."""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

import model
from tuner import interrupt
from tuner.errors import UserError

from . import covariance as cov_mod
from . import noise as noise_mod
from . import polish as polish_mod
from . import problem, run_pool, solve, start, timer_flips
from . import shooting as shooting_mod
from .result import DEPARTS_STATUS, FitResult, make_result


def run_params(run, car: str | os.PathLike | model.ParameterSet | None = None
               ) -> model.ParameterSet:
    """The car (a name, a path, or a ParameterSet) with the run's setup and track if it has
    them, else the car's default setup and track."""
    if isinstance(car, model.ParameterSet):
        base = car
    else:
        base = model.ParameterSet.load(car=car or getattr(run, "car", None)
                                       or "lex_joon_top_fuel")
    setup = getattr(run, "setup", None) or base.setup
    track = getattr(run, "track", None) or base.track
    return model.ParameterSet.from_docs(base.car, setup, track, dict(base.sources))


def refine_multiplier(ps: model.ParameterSet, t_end_s: float, step_s: float
                      ) -> model.ParameterSet:
    """The car with its engine-multiplier table on nodes every ``step_s`` up to ``t_end_s``
    (values interpolated from the car's table; nodes after ``t_end_s`` kept), so that a fit
    can follow the fuel and boost changes over the run."""
    mult = ps.car["engine"]["multiplier"]
    t_old, f_old = np.asarray(mult["time_s"], float), np.asarray(mult["factor"], float)
    t_new = np.arange(0.0, t_end_s + 0.5 * step_s, step_s)
    t_new = np.unique(np.concatenate([t_new, t_old[t_old > t_new[-1] + 1e-9]]))
    if len(t_new) <= len(t_old) and np.allclose(t_new, t_old[: len(t_new)]):
        return ps
    f_new = np.interp(t_new, t_old, f_old)
    return ps.set("car.engine.multiplier", {"time_s": [round(float(t), 6) for t in t_new],
                                            "factor": [float(f) for f in f_new]})


def smoke_diagnosis(prob: problem.Problem) -> list[str]:
    """Why a fit may not have converged: the prior car smokes the tyres on the run's setup
    (its forward simulation, the initial guess) while the log shows the tyres hooked up."""
    from .transcription import outputs_at

    out = []
    for rn in prob.runs:
        t = rn.mesh.times_s()
        ys = outputs_at(rn.m, rn.X_guess * rn.x_scale[:, None], rn.p_base, t)
        prior_slip = float(np.nanmax(ys[rn.m.outputs.index("tyre_slip")]))
        d = rn.data
        if {"wheel_speed_m_s", "vehicle_speed_m_s"} <= set(d.channels):
            wh = d.y[d.channels.index("wheel_speed_m_s")]
            ve = d.y[d.channels.index("vehicle_speed_m_s")]
            ok = np.isfinite(wh) & np.isfinite(ve) & (ve > 5.0)
            log_slip = float(np.nanmax((wh[ok] - ve[ok]) / ve[ok])) if ok.any() else np.nan
            if prior_slip > 0.5 and log_slip < 0.3:
                out.append(f"run {d.name}: the prior car smokes the tyres on this setup "
                           f"(peak slip {prior_slip:.2f}) while the log hooks up "
                           f"({log_slip:.2f}); start from a car closer to this run (--car)")
    return out


SHOOTING_MAX_ITER = 60
# The launch joins last: the first LAUNCH_LAST_S after the hit (the driveline rings there)
# is left out of every collocation stage, then added by Levenberg-Marquardt on the simulated
# model from the fit of the rest. Fitted from the prior with the launch in, a ringing out of
# phase twisted the clutch table into a basin at 3.9x the cost (2 of the first 8 campaign
# runs; camp05 reaches the noise floor this way) [ours, benchmarks/identify_campaign.py]
LAUNCH_LAST_S = 0.2
# ... unless the model cannot follow it (a channel's RMS over the launch above this many
# sigmas once refined with it: ringing out of phase pulls the friction table off the rest's
# optimum, on camp02 to 3x the truth at the cells the rest hardly sees) or adding it spoils
# the rest: then the fit of the rest is kept, and said so [ours]
LAUNCH_MISFIT_SIGMA = 3.0
LAUNCH_SPOIL_FACTOR = 1.3

# A joint fit of this many runs or more starts with single shooting over all of them, the
# runs simulated in parallel (run_pool.py): the joint collocation NLP of six bundled runs
# (80,820 states) had not converged after 11 minutes, where shooting from the prior
# reached the optimum in 22 Jacobians [ours, measured 2026-12-17]; the collocation stays
# the fallback (from shooting's last point)
JOINT_SHOOTING_MIN_RUNS = 2
# ... whose tables-as-levels stage is a warm start only: on the six bundled runs, capped at 5
# steps it reached the same optimum as uncapped (78 free: 9673.2, 40 s against 29 + 40 steps
# and 53 s) or a lower one (31 free: 24092 against 24625) [ours, measured 2026-12-17]
JOINT_COARSE_MAX_ITER = 5
# One run: single shooting over the collocation's growing windows first (at most this many
# Jacobians a window), kept only when every channel ends within SHOOT_ACCEPT_NOISE x the
# noise the log itself shows (noise.py). On 8 campaign runs it reached the collocation's
# cost on 5 in 9-17 s (against 22-67 s), a 7 % lower one on camp02 (the collocation had
# left its launch out), and on camp05 one 5 % above it at 1.22x the log's noise; from the
# prior with the launch in, 2 of 8 ended at 4-8x the cost [ours, measured 2026-12-17]
SHOOT_STAGE_MAX_ITER = 15
SHOOT_ACCEPT_NOISE = 1.5

WINDOW_STAGE_MAX_ITER = 15  # IPOPT iterations of a growing-window stage (a warm start only)
STAGE_WINDOWS_S = (1.0, 2.5)  # the fit's data windows grow through these ends to the full one
# A shooting ladder that ends off the floor after a window that ran out of Jacobians is fitted
# again in halves (1.0, 1.75, 2.5 s) from the first window's point: on the SYNTHETIC
# campaign's camp11 (seed 2026) 378.18 at the floor in 26 s where the collocation took 69 s,
# on seed 31's camp03 518 in 27 s against the collocation's 2335 in 106 s. A fit off the
# floor that follows the launch gets the same second ladder as a second opinion; both at the
# same cost (polish.BETTER_COST), it is kept without the collocation: on the six bundled
# runs with the reference recipe the two ladders ended 0.00-0.04 apart, where the
# collocation, 19-37 s, also reached that cost [ours, measured 2026-12-18; the halving and
# the agreement are the rule, no value tuned]. A window that ran out off the noise floor on
# its own samples (SHOOT_ACCEPT_NOISE) is halved before the whole run is fitted from it:
# SYNTHETIC seed 31's camp03 10 s against 28 s, seed 2026's camp11 10 s against 24 s, seed
# 4242's camp08 7 s against 17 s, at the same costs; a window that ran out at its own floor
# goes on to the whole run (seed 4242: 0.98-1.08x against 3.05-4.69x for the two halved)
# [ours, measured 2026-12-18 evening, the fit's own floor rule]


def _launch_misfit(prob: problem.Problem, R: np.ndarray) -> tuple[float, str]:
    """The largest RMS over sigma of one channel of one run in the launch, and its name."""
    worst, name = 0.0, ""
    for d, k, r, t in prob.channel_residuals(R):
        m = t < LAUNCH_LAST_S
        if m.sum() >= 3:
            v = float(np.sqrt(np.mean(r[m] ** 2)))
            if v > worst:
                worst, name = v, f"{d.name} {d.channels[k]}"
    return worst, name


def _residuals_at(prob: problem.Problem, sol: solve.Solution) -> np.ndarray | None:
    """All residual rows at the solution: of the simulated model after a polish or a
    shooting fit, else of the collocation."""
    if sol.polish is not None:
        r = polish_mod.simulate(prob, sol.w[: prob.n_z], sol.sharp)
        return None if r is None else r[0]
    return np.asarray(prob.residual_fn(sol.w, sol.sharp)).ravel()


def _stop(window: tuple[float, float], t_stop: float | None) -> tuple[float, float]:
    return window if t_stop is None else (window[0], min(window[1], t_stop))


def warm_start(prob: problem.Problem, z: np.ndarray | None) -> np.ndarray | None:
    """The decision vector at free values ``z`` with every run's states simulated (None:
    the problem's own guess, or when a simulation fails)."""
    from .transcription import simulate_states

    if z is None:
        return None
    sharp = problem.sharpness_vector(model.Sharpness.collocation())
    parts = [z]
    for r, rn in enumerate(prob.runs):
        try:
            xs = simulate_states(rn.m, prob.p_of(z, r, sharp), rn.mesh.times_s())
        except RuntimeError as exc:
            interrupt.reraise_if_interrupted(exc)  # CVODES stopped by Ctrl-C
            return None
        if not np.all(np.isfinite(xs)):
            return None
        parts.append((xs / rn.x_scale[:, None]).ravel(order="F"))
    return np.concatenate(parts)


def _shooting_fallback(prob: problem.Problem, sol: solve.Solution, max_iter: int,
                       log: Callable[[str], None] | None):
    """Single shooting from the best of the collocation stages' end points (simulated), then,
    only if that does not converge, from the prior (the better converged result wins). The
    collocation's point first: on the campaign of unseen runs, LM from the prior ended in a
    worse basin on 5 of 10 runs, and from far off it spends its whole budget (a smooth-model
    run: 124 s to cost 5156 from the prior, 12 s to 1549 from the collocation's point)."""
    sharp = problem.sharpness_vector(model.Sharpness())
    lo, hi = [f.lo for f in prob.free], [f.hi for f in prob.free]
    # the collocation's point: of its stages' end points, the one whose simulation fits best
    # (a later stage can end worse: a stage stopped climbing, a homotopy stage at wider
    # widths; SYNTHETIC campaign run camp11 shot from a x8 stage's point, simulated cost
    # 25622 against the Gauss-Newton point's 967, and ended at 1637 instead of 377.5); only
    # points in the timer order (a failed stage can end outside it, and LM cannot leave it)
    named = (zip([f"the end of its {st.hessian} stage at sharpness x{st.sharpness_factor:g}"
                  for st in sol.stages], sol.points, strict=True)
             if len(sol.points) == len(sol.stages)
             else ((f"the end of its stage {k + 1}", z) for k, z in enumerate(sol.points)))
    ends = []
    for where, z in [*named, ("its last point", sol.w[: prob.n_z])]:
        if np.all(np.isfinite(z)) and np.any(z != 0.0):
            z = np.clip(z, lo, hi)
            if polish_mod.timers_ok(prob, z) and not any(np.array_equal(z, e[1])
                                                         for e in ends):
                r = polish_mod.simulate(prob, z, sharp)
                ends.append((0.5 * float(r[0] @ r[0]) if r is not None else np.inf, z, r,
                             f"the collocation's point ({where})"))
    ends = [e for e in ends if np.isfinite(e[0])]
    starts = [min(ends, key=lambda e: e[0])[1:]] if ends else []
    starts.append((np.zeros(prob.n_z), None, "the prior"))
    best = None
    for z, r, where in starts:
        if best is not None and best.converged:
            break
        r = polish_mod.simulate(prob, z, sharp) if r is None else r
        c0 = 0.5 * float(r[0] @ r[0]) if r is not None else np.inf
        if not np.isfinite(c0):
            continue
        if log:
            log(f"  collocation failed: single shooting from {where} (cost {c0:.6g})")
        sh = shooting_mod.shoot(prob, z, sharp, max_iter=min(max_iter, SHOOTING_MAX_ITER))
        if log:
            log(sh.line())
        if best is None or (sh.converged, -sh.cost) > (best.converged, -best.cost):
            best = sh
    if best is None:  # neither start simulates: shoot from the prior and report its failure
        best = shooting_mod.shoot(prob, np.zeros(prob.n_z), sharp,
                                  max_iter=min(max_iter, SHOOTING_MAX_ITER))
    return best


def parse_groups(text: str | Sequence[str]) -> list[str]:
    groups = [g.strip() for g in (text.split(",") if isinstance(text, str) else text)
              if g.strip()]
    unknown = [g for g in groups if g not in problem.GROUPS]
    if unknown:
        raise UserError(f"unknown free group {unknown[0]!r} "
                        f"(groups: {', '.join(problem.GROUPS)})")
    if not groups:
        raise UserError("no free group given")
    return groups


def fit(runs: Sequence, free: str | Sequence[str], *,
        car: str | os.PathLike | model.ParameterSet | None = None,
        window: tuple[float, float] | None = None, sigma: dict[str, float] | None = None,
        channels: list[str] | None = None, intervals_per_s: float = 50.0, degree: int = 3,
        hessian: str = "gn-exact", max_rate_hz: float | None = None,
        homotopy: tuple[float, ...] = (8.0, 3.0, 1.0), max_iter: int = 150,
        prior_scale: float = 1.0, with_covariance: bool = True,
        multiplier_step_s: float | None = None, skip_start_s: float = 0.0,
        smooth_sd: float = 0.02, polish: bool = True, shooting: bool = True,
        workers: int | None = None, first: str = "shooting",
        log: Callable[[str], None] | None = print) -> FitResult:
    """Fit the free groups to one or several runs (objects with ``name``, ``data``,
    ``window`` and optionally ``setup``, ``track``, ``car``).

    ``multiplier_step_s``: with ``engine_multiplier`` free, refine the multiplier table to
    nodes this far apart (the fitted car keeps the finer table). ``skip_start_s``: samples in
    the first seconds after the hit are not fitted (the collocation still starts at the hit);
    the hit found by a loader is a few ms off and the clutch take-up there is the least
    faithful part of the smooth model. ``polish``: after convergence, Gauss-Newton steps on
    the simulated model remove the collocation's discretisation bias (``polish.py``); the
    result is kept only when it lowers the simulated cost. ``shooting``: when the
    collocation does not converge (or its fitted car, simulated, departs from the fitted
    trajectory), single shooting with sensitivity Jacobians takes over from the better of
    the collocation's point and the prior (``shooting.py``); the result says which won.
    A joint fit of several runs starts with shooting over all of them, in ``workers``
    processes (default one per core, ``run_pool.py``), and falls back to the collocation.
    One run (``first="shooting"``): single shooting over the growing windows first (after a
    window that ran out off its own floor, or ending off the floor or unconverged, over the
    ladder in halves too), kept when it ends at
    the log's own noise floor, or off it when both ladders end at the same cost and follow
    the launch (``_shooting_first``); ``first="collocation"``
    goes straight to the collocation."""
    if first not in ("shooting", "collocation"):
        raise UserError(f"first: {first!r} is not 'shooting' or 'collocation'")
    t0 = time.perf_counter()
    groups = parse_groups(free)
    params = [run_params(r, car) for r in runs]
    if multiplier_step_s and "engine_multiplier" in groups:
        t_end = max((window or r.window)[1] for r in runs)
        params = [refine_multiplier(ps, t_end, multiplier_step_s) for ps in params]

    def win(r):
        lo, hi = window if window is not None else r.window
        return (max(lo, skip_start_s), hi) if skip_start_s else (lo, hi)

    if "clutch_mu" in groups:  # a prior in tyre smoke where the log hooks up: start closer
        params = [start.level_start(r, ps, win(r), log)
                  for r, ps in zip(runs, params, strict=True)]
    kw = dict(groups=groups, win=win, sigma=sigma, channels=channels,
              intervals_per_s=intervals_per_s, degree=degree, hessian=hessian,
              max_rate_hz=max_rate_hz, homotopy=homotopy, max_iter=max_iter,
              prior_scale=prior_scale, with_covariance=with_covariance, smooth_sd=smooth_sd,
              polish=polish, shooting=shooting, log=log)
    z_joint = None
    if shooting and polish and first == "shooting" and len(runs) == 1 and all(
            win(r)[1] - LAUNCH_LAST_S >= 0.5 for r in runs):
        res, runner_up = _shooting_first(runs, params, **kw)
        if res is not None:
            res.wall_s = time.perf_counter() - t0
            return res
    else:
        runner_up = None
    if shooting and len(runs) >= JOINT_SHOOTING_MIN_RUNS:
        res, z_joint = _joint_shooting(runs, params, workers=workers, **kw)
        if res is not None:
            res.wall_s = time.perf_counter() - t0
            return res
    lo = min(win(r)[0] for r in runs)
    # (the launch is added by the simulated-model LM: without the polish, fitted as it comes)
    if polish and lo < LAUNCH_LAST_S and all(win(r)[1] - LAUNCH_LAST_S >= 0.5 for r in runs):
        def late(r):
            a, b = win(r)
            return (max(a, LAUNCH_LAST_S), b)

        res = _solve(runs, params, z_joint, **{**kw, "win": late})
        if res.success:
            res = _add_launch(runs, params, res, **kw)
    else:
        res = _solve(runs, params, z_joint, **kw)
    if runner_up is not None:
        res = _better_of(res, runner_up, with_covariance, hessian, t0, log)
    res.wall_s = time.perf_counter() - t0
    return res


class _RunnerUp(NamedTuple):
    """A converged shooting fit set aside off the noise floor (``_shooting_first``)."""

    prob: problem.Problem
    sh: object  # its shooting.Polish
    target: np.ndarray  # the sharpness it was simulated at
    R: np.ndarray  # its residual rows
    why: str  # why it was set aside
    launch_in: bool | None  # the launch in its window
    t_build: float  # perf_counter at its problem's build and at its shooting's start
    t_shoot: float
    halved: bool = False  # the fit of the window ladder in halves (``_finer_windows``)


def _better_of(res: FitResult, runner_up: _RunnerUp, with_covariance: bool, hessian: str,
               t0: float, log: Callable[[str], None] | None) -> FitResult:
    """The collocation's result, unless the converged shooting fit it was started after
    (``runner_up``, off the noise floor) fits better: compared on the collocation result's
    own samples (its window may leave the launch out), at the same widths (against the
    collocation's own objective when its result was not refined on the simulated model,
    which leans towards the collocation). On the SYNTHETIC
    ref01 with the fit report's recipe the collocation failed and its fallback ended at
    cost 826 without the launch, where the discarded shooting fit had cost 192 with it."""
    sh = runner_up.sh
    mine = np.inf
    if res.success and res.problem is not None:
        r = polish_mod.simulate(res.problem, sh.z, runner_up.target)
        mine = 0.5 * float(r[0] @ r[0]) if r is not None else np.inf
    if res.success and not mine < res.cost - polish_mod.BETTER_COST:
        return res  # (as good a fit stays the collocation's result)
    if log:
        theirs = f"cost {mine:.7g} against {res.cost:.7g}" if res.success else res.status
        log(f"  the shooting fit fits better than the collocation's result ({theirs}): "
            f"it is kept")
    u = runner_up
    best = _from_shooting(u.prob, sh, u.target, with_covariance, hessian, u.t_build,
                          u.t_shoot, u.R)
    more = " (finer windows)" if u.halved else ""
    best.method = f"single shooting over growing windows{more} (the collocation ended worse)"
    best.warnings.insert(0, f"the fit ends off the noise floor: {u.why}; the model misses "
                            f"something this log shows (see the misfit per channel)")
    best.launch_fitted = u.launch_in
    return best


def _joint_shooting(runs, params, *, groups, win, sigma, channels, intervals_per_s, degree,
                    hessian, max_rate_hz, max_iter, prior_scale, with_covariance, smooth_sd,
                    log, workers, **_) -> tuple[FitResult | None, np.ndarray | None]:
    """Single shooting over all runs at once from the prior, the runs simulated in worker
    processes: (the result, None) when it converges, else (None, its last point, or None if
    it gained nothing) for the collocation to go on from."""
    t0 = time.perf_counter()
    prob = _build(runs, params, win, groups=groups, sigma=sigma, channels=channels,
                  max_rate_hz=max_rate_hz, intervals_per_s=intervals_per_s, degree=degree,
                  prior_scale=prior_scale, smooth_sd=smooth_sd)
    n_workers = run_pool.usable_workers(len(runs), workers)
    if log:
        n_obs = prob.n_data
        log(f"fit: {len(runs)} runs jointly, {prob.n_z} free parameters, {n_obs} "
            f"observations: single shooting, the runs simulated in "
            f"{n_workers or 'this'} process{'es' if n_workers else ''}")
    target = problem.sharpness_vector(model.Sharpness())
    t1 = time.perf_counter()
    with run_pool.attached(prob, n_workers) as pool:
        sh = shooting_mod.shoot(prob, np.zeros(prob.n_z), target,
                                max_iter=min(max_iter, SHOOTING_MAX_ITER),
                                coarse_max_iter=JOINT_COARSE_MAX_ITER,
                                wall_s=solve.COLLOCATION_WALL_S, log=log)
    sh.label = f"joint single shooting over {len(runs)} runs (sensitivity LM)"
    if log:
        log(sh.line())
        for err in pool.errors if pool is not None else ():
            log(f"  a worker process failed and left its runs to this one: {err}")
    if not sh.converged:
        if log:
            log("  joint shooting did not converge: the collocation takes over")
        # (LM takes only steps that lower the cost: its point is never worse than the prior)
        return None, (sh.z if np.isfinite(sh.cost) else None)
    res = _from_shooting(prob, sh, target, with_covariance, hessian, t0, t1, None)
    res.method = (f"joint single shooting over {len(runs)} runs, simulated in "
                  f"{max(n_workers, 1)} process{'es' if n_workers > 1 else ''}")
    return res, None


def _from_shooting(prob, sh, target, with_covariance: bool, hessian: str, t0: float,
                   t1: float, R: np.ndarray | None) -> FitResult:
    """The result of a converged shooting fit (``R``: its residuals, if already simulated)."""
    t2 = time.perf_counter()
    sol = solve.Solution(w=sh.w, lam_g=np.zeros(0), sharp=target, fallback=sh)
    sol.polish = sh
    cov = None
    if with_covariance:
        if R is None:
            r = polish_mod.simulate(prob, sh.z, target)
            R = None if r is None else r[0]
        cov = cov_mod.covariance(prob, sh.w, target, J=sh.J, R=R)
    t3 = time.perf_counter()
    res = make_result(prob, sol, cov, time.perf_counter() - t0, hessian)
    res.problem, res.solution = prob, sol
    res.timing = {"setup_s": t1 - t0, "solve_s": t2 - t1, "polish_s": 0.0, "ipopt_s": 0.0,
                  "covariance_s": t3 - t2, "result_s": time.perf_counter() - t3}
    return res


def _shooting_first(runs, params, *, groups, win, sigma, channels, intervals_per_s, degree,
                    hessian, max_rate_hz, max_iter, prior_scale, with_covariance, smooth_sd,
                    log, **_) -> tuple[FitResult | None, _RunnerUp | None]:
    """Single shooting over the growing windows of the collocation (the launch left out
    until the whole run), kept only when it ends at the noise floor the log itself shows
    (every channel within ``SHOOT_ACCEPT_NOISE`` x ``noise.log_noise``) and follows the
    launch (``LAUNCH_MISFIT_SIGMA``): (its result, None). A window after the first that ran
    out of Jacobians off the floor of its own samples (``_window_off_floor``) has the
    ladder tried in halves from the first window's point (``_finer_windows``) before the
    whole run; the whole run from the first ladder's last window is fitted only when the
    halved ladder ends off the floor.
    When the first ladder ends elsewhere, the ladder in halves is tried if a window after
    the first ran out, or, as a second opinion, if the fit follows the launch; the better
    of the two goes on. Two that follow the launch and
    end at the same cost (``polish.BETTER_COST``) off the floor are kept there, said in the
    method and the first warning: the model, not a basin. Else the collocation fits: (None,
    the converged shooting fit for ``_better_of``, or None when neither converged)."""
    t0 = time.perf_counter()
    prob = _build(runs, params, win, groups=groups, sigma=sigma, channels=channels,
                  max_rate_hz=max_rate_hz, intervals_per_s=intervals_per_s, degree=degree,
                  prior_scale=prior_scale, smooth_sd=smooth_sd)
    if log:
        log(f"fit: {len(runs)} run, {prob.n_z} free parameters, {prob.n_data} observations: "
            f"single shooting over growing windows first")
    target = problem.sharpness_vector(model.Sharpness())
    t_end = max(rn.data.window[1] for rn in prob.runs)
    stages = [(LAUNCH_LAST_S, w, SHOOT_STAGE_MAX_ITER) for w in STAGE_WINDOWS_S
              if w < t_end - 0.3]
    t1 = time.perf_counter()
    points: list[tuple[np.ndarray, bool]] = []
    its = min(max_iter, SHOOTING_MAX_ITER)
    finer, agree = _finer_windows(stages), False
    # the windows first (``max_iter`` 0: not the whole run yet)
    ladder = shooting_mod.windowed(prob, target, stages, max_iter=0, points=points, log=log,
                                   coarse_max_iter=JOINT_COARSE_MAX_ITER)
    ran_out = not all(ok for _, ok in points[1:])  # a window after the first did not arrive
    second, halved = None, False

    def in_halves():  # the ladder in halves, from the first window's point, judged
        sh2 = shooting_mod.windowed(prob, target, finer[1:], max_iter=its, z0=points[0][0],
                                    log=log)
        return _settle(prob, sh2, target, log, " (finer windows)")

    if ran_out and len(finer) > len(stages) and _window_off_floor(prob, target, stages,
                                                                  points, log):
        # a step of the ladder too long for this run: the ladder in halves from the first
        # window's point (the same first window) before the whole run
        if log:
            log(f"  a window ran out of Jacobians off its floor: the ladder in halves "
                f"first, over windows to {', '.join(f'{b:g}' for _, b, _ in finer)} s")
        second = in_halves()
        if second[2] == "":  # at the floor: the first ladder's whole run is not needed
            (sh, r, why, launch_ok), halved = second, True
    if not halved:  # the first ladder's whole run, from its last window
        sh = shooting_mod.windowed(prob, target, [], max_iter=its,
                                   z0=points[-1][0] if points else None)
        sh.iterations += ladder.iterations
        sh.wall_s += ladder.wall_s
        sh, r, why, launch_ok = _settle(prob, sh, target, log)
        if why != "" and len(finer) > len(stages) and (ran_out or (r is not None and launch_ok)):
            # the ladder in halves, from the first window's point (the same first window): a
            # step of the ladder too long for this run (a window ran out of Jacobians before it
            # arrived), or a second opinion on a fit off the floor that follows the launch (a
            # launch the model misses is for the collocation, which can leave it out)
            if second is None:
                if log:
                    log(f"  shooting ends "
                        f"{f'off the noise floor ({why})' if why else 'unconverged'}: again over "
                        f"windows to {', '.join(f'{b:g}' for _, b, _ in finer)} s")
                second = in_halves()
            sh2, r2, why2, launch2 = second
            # the same fit twice: both converged, both follow the launch, at the same cost
            agree = (r is not None and r2 is not None and launch_ok and launch2
                     and abs(sh2.cost - sh.cost) <= polish_mod.BETTER_COST)
            # the better of the two: one at the floor, else the lower cost
            if r2 is not None and (r is None or (why2 == "", -sh2.cost) > (why == "", -sh.cost)):
                sh, r, why, launch_ok, halved = sh2, r2, why2, launch2, True
    if r is None:
        if log:
            log("  shooting did not converge: the collocation fits")
        return None, None
    launch_in = True if min(win(r_)[0] for r_ in runs) < LAUNCH_LAST_S else None
    if why and not agree:
        if log:
            log(f"  shooting ends off the noise floor ({why}): the collocation fits")
        return None, _RunnerUp(prob, sh, target, r[0], why, launch_in, t0, t1, halved)
    res = _from_shooting(prob, sh, target, with_covariance, hessian, t0, t1, r[0])
    more = " (finer windows)" if halved else ""
    if why:  # two ladders, one in halves, end at the same cost: the model, not a basin
        res.method = (f"single shooting over growing windows{more} (two window ladders end "
                      f"at the same cost, off the noise floor: {why})")
        res.warnings.insert(0, f"the fit ends off the noise floor: {why}; two window "
                               f"ladders end there: the model misses something in this log")
        if log:
            log(f"  two window ladders end at the same cost off the noise floor ({why}): "
                f"that fit is kept")
    else:
        worst = noise_mod.misfit_over_noise(prob, r[0])[0]
        res.method = (f"single shooting over growing windows{more} (every channel within "
                      f"{worst:.2f}x the noise the log shows)")
    res.launch_fitted = launch_in
    return res, None


def _window_off_floor(prob, target, stages, points, log) -> bool:
    """A window after the first ran out of Jacobians before it arrived and ends off the
    noise floor on its own samples (a channel above ``SHOOT_ACCEPT_NOISE`` x the log's
    noise): the step of the ladder to it was too long for this run."""
    for (a, b, _), (z, arrived) in zip(stages[1:], points[1:], strict=False):
        if arrived:
            continue
        r = polish_mod.simulate(prob, z, target)
        worst, where = (noise_mod.misfit_over_noise(prob, r[0], (a or 0.0, b))
                        if r is not None else (np.inf, "no simulation"))
        if log:
            log(f"  the window to {b:g} s ran out of Jacobians at {worst:.2f}x the noise on "
                f"its samples ({where})")
        if worst > SHOOT_ACCEPT_NOISE:
            return True
    return False


def _finer_windows(stages: list[tuple[float | None, float, int]]
                   ) -> list[tuple[float | None, float, int]]:
    """The window ladder (t_start, t_end, Jacobians) with a window halfway between each two
    of its windows' ends (the start and budget of the earlier)."""
    out = list(stages[:1])
    for (a, b0, n), later in zip(stages, stages[1:], strict=False):
        out += [(a, 0.5 * (b0 + later[1]), n), later]
    return out


def _settle(prob, sh, target, log, more: str = ""
            ) -> tuple[object, tuple | None, str | None, bool]:
    """A windowed shooting fit judged: (the fit, with a timer tried across the finger
    release it ended next to; its simulation, None unless it converged; why it is off the
    noise floor: "" at the floor, None unless it converged; whether it follows the launch,
    ``LAUNCH_MISFIT_SIGMA``)."""
    sh.label = f"single shooting over growing windows{more} (sensitivity LM)"
    r = polish_mod.simulate(prob, sh.z, target) if sh.converged else None
    if r is not None:  # a timer ended next to a finger release: the other side tried
        flipped = timer_flips.across_releases(prob, sh, target, log, sim=r)
        if flipped is not sh:
            sh, r = flipped, polish_mod.simulate(prob, flipped.z, target)
    if log:
        log(sh.line())
    if r is None:
        return sh, None, None, False
    worst, where = noise_mod.misfit_over_noise(prob, r[0])
    launch, lwhere = _launch_misfit(prob, r[0])
    why = (f"{where} at {worst:.2f}x the noise the log shows" if worst > SHOOT_ACCEPT_NOISE
           else f"the launch missed by {launch:.1f} sigma RMS ({lwhere})"
           if launch > LAUNCH_MISFIT_SIGMA else "")
    return sh, r, why, bool(launch <= LAUNCH_MISFIT_SIGMA)


def _build(runs, params, window_of, *, groups, sigma, channels, max_rate_hz, intervals_per_s,
           degree, prior_scale, smooth_sd) -> problem.Problem:
    """The fit's problem over the data window ``window_of(run)`` of every run."""
    ds = [problem.run_data(r, ps, window_of(r), sigma, channels, max_rate_hz)
          for r, ps in zip(runs, params, strict=True)]
    return problem.build(ds, groups, intervals_per_s=intervals_per_s, degree=degree,
                         prior_scale=prior_scale, smooth_sd=smooth_sd)


def _add_launch(runs, params, late: FitResult, *, groups, win, sigma, channels,
                intervals_per_s, degree, hessian, max_rate_hz, max_iter, prior_scale,
                with_covariance, smooth_sd, log, **_) -> FitResult:
    """``late`` (a converged fit without the launch) refined on the whole window by
    Levenberg-Marquardt on the simulated model; kept without the launch, with a warning,
    when the launch cannot be added without spoiling the fit of the rest."""
    t0 = time.perf_counter()
    prob = _build(runs, params, win, groups=groups, sigma=sigma, channels=channels,
                  max_rate_hz=max_rate_hz, intervals_per_s=intervals_per_s, degree=degree,
                  prior_scale=prior_scale, smooth_sd=smooth_sd)
    target = problem.sharpness_vector(model.Sharpness())
    fin = shooting_mod.shoot(prob, late.z, target, coarse_first=False,
                             max_iter=min(max_iter, SHOOTING_MAX_ITER))
    fin.label = "the launch added (sensitivity LM)"
    if log:
        log(fin.line())
    rest = polish_mod.simulate(late.problem, fin.z, target) if fin.converged else None
    rest_cost = 0.5 * float(rest[0] @ rest[0]) if rest is not None else np.inf
    full = polish_mod.simulate(prob, fin.z, target) if fin.converged else None
    misfit, where = _launch_misfit(prob, full[0]) if full is not None else (np.inf, "")
    sol_late = late.solution
    lo = min(win(r)[0] for r in runs)
    why = ("refined with it, the fit did not converge"
           if full is None or not np.isfinite(rest_cost) else
           f"the model misses it by {misfit:.1f} sigma RMS ({where})"
           if misfit > LAUNCH_MISFIT_SIGMA else
           f"with it the rest of the run fits {rest_cost / late.cost:.1f}x worse"
           if rest_cost > LAUNCH_SPOIL_FACTOR * late.cost + 10.0 else "")
    if why:
        if log:
            log(f"  the launch is left out: {why}")
        late.warnings.append(
            f"the launch ({lo:.2f}-{LAUNCH_LAST_S:.2f} s after the hit) is not fitted: {why} "
            f"(the model does not follow this launch at the fitted car, e.g. driveline "
            f"ringing out of phase); the values fit the rest of the run")
        late.launch_fitted = False
        return late
    sol = copy.copy(sol_late)
    if sol.fallback is not None:  # single shooting fitted the rest: it goes on with the launch
        sol.fallback = fin
    sol.w, sol.polish, sol.sharp = fin.w, fin, target
    cov = None
    if with_covariance:  # the residuals of the simulation the misfit check ran
        cov = cov_mod.covariance(prob, sol.w, sol.sharp, J=fin.J, R=full[0])
    res = make_result(prob, sol, cov, late.wall_s + time.perf_counter() - t0, hessian)
    res.method = f"{late.method}; the launch added last"
    res.problem, res.solution, res.launch_fitted = prob, sol, True
    res.timing = {**late.timing, "launch_s": time.perf_counter() - t0}
    return res


def _solve(runs, params, z_start, *, groups, win, sigma, channels, intervals_per_s, degree,
           hessian, max_rate_hz, homotopy, max_iter, prior_scale, with_covariance, smooth_sd,
           polish, shooting, log) -> FitResult:
    """One fit of ``runs`` with the priors ``params``: growing windows (unless ``z_start``
    is given: then the whole window from there), collocation, polish, shooting fallback."""
    t0 = time.perf_counter()

    def build(t_stop=None):
        return _build(runs, params, lambda r: _stop(win(r), t_stop), groups=groups,
                      sigma=sigma, channels=channels, max_rate_hz=max_rate_hz,
                      intervals_per_s=intervals_per_s, degree=degree,
                      prior_scale=prior_scale, smooth_sd=smooth_sd)

    prob = build()
    if log:
        n_states = sum(r.m.nx * r.mesh.n_points for r in prob.runs)
        log(f"fit: {len(runs)} run(s), {prob.n_z} free parameters, {n_states} state "
            f"variables, {prob.n_data} observations, hessian {hessian}")
    t1 = time.perf_counter()
    # the data window grows in stages: the launch first (the counterweights, the clutch at
    # its first temperatures, the first timers), then through lock-up, then the whole run;
    # each stage starts from the last one's parameters and their simulated states
    z_stage, budget = z_start, solve.COLLOCATION_WALL_S
    t_end = max(rn.data.window[1] for rn in prob.runs)
    stages = () if z_start is not None else STAGE_WINDOWS_S
    for t_stop in (w for w in stages if w < t_end - 0.3):
        sub = build(t_stop)
        its = min(max_iter, WINDOW_STAGE_MAX_ITER)
        st = solve.solve(sub, hessian=hessian, homotopy=(), max_iter=its, log=log,
                         w0=warm_start(sub, z_stage), wall_s=budget / 3,
                         iter_budget=2 * its, extend=False)
        if log:
            log(f"  window to {t_stop:g} s: {st.status}, cost {st.cost_collocation:.6g}")
        if np.all(np.isfinite(st.w[: sub.n_z])) and st.stages and np.isfinite(
                st.stages[-1].cost):
            z_stage = st.w[: sub.n_z]
    sol = solve.solve(prob, hessian=hessian, homotopy=homotopy, max_iter=max_iter, log=log,
                      w0=warm_start(prob, z_stage), wall_s=budget)
    J, pol = None, None
    departs = False
    if polish and sol.success:
        # the collocation solved the model at the widths its mesh resolves: from its optimum,
        # Levenberg-Marquardt on the simulated model at the default widths (the model that
        # `tuner simulate` runs, within a fraction of the noise of the switched reference)
        target = problem.sharpness_vector(model.Sharpness())
        pol = shooting_mod.shoot(prob, sol.w[: prob.n_z], target, coarse_first=False,
                                 max_iter=min(max_iter, SHOOTING_MAX_ITER))
        pol.label = "refined on the simulated model (sensitivity LM)"
        if log:
            log(pol.line())
        departs = pol.departs(sol.cost_collocation)
        if not departs and (pol.converged or pol.improved):
            sol.w, sol.polish, J, sol.sharp = pol.w, pol, pol.J, target
    # (a refinement that stops short of its convergence test keeps what it gained: the
    # collocation converged, and single shooting from elsewhere would only repeat it)
    if shooting and (not sol.success or departs):
        sh = _shooting_fallback(prob, sol, max_iter, log)
        if sh.converged or not departs:
            sol.fallback = sh
            pol = None
            if sh.converged:
                sol.w, sol.polish, J = sh.w, sh, sh.J
        departs = departs and not sh.converged
    t2 = time.perf_counter()
    cov = None
    if with_covariance and sol.success:
        R = _residuals_at(prob, sol)
        cov = cov_mod.covariance(prob, sol.w, sol.sharp, J=J, R=R)
    t3 = time.perf_counter()
    res = make_result(prob, sol, cov, time.perf_counter() - t0, hessian)
    res.method = sol.method
    if not sol.success:
        res.warnings += smoke_diagnosis(prob)
    elif departs:
        slip = pol.peak(prob, "tyre_slip", sol.sharp)
        res.success, res.status = False, DEPARTS_STATUS
        res.warnings.insert(0, (
            f"NOT REPRODUCED: the fitted car, simulated, departs from the fitted trajectory "
            f"(cost {pol.cost:.4g} against {sol.cost_collocation:.4g}; peak tyre slip "
            f"{slip:.2f}): the fit holds the smooth model on an unstable edge, such as the "
            f"onset of tyre smoke; free fewer groups or start from a car closer to the run"))
    res.problem = prob  # for diagnostics and the validation helpers
    res.solution = sol
    res.timing = {"setup_s": t1 - t0, "solve_s": t2 - t1, "polish_s": (
        pol.wall_s if pol else 0.0), "ipopt_s": sum(
        s.wall_s for s in sol.stages), "covariance_s": t3 - t2,
        "result_s": time.perf_counter() - t3}
    return res
