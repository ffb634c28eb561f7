"""What a run can tell about the timers: the bleed only shows when a finger lets go.

In the seed's cannon (eqs 13-17) a jet's bleed moves the bearing, and the bearing changes the
loads only at the finger releases (eqs 1-12: a finger's load sits on the cannon until its
release, on the pack after it). A logged run therefore measures the bled volume at each
release, nothing in between: timers that fire between the same two releases show only as
their combined bleed (equal jets: their mean time), and a timer that fires after the last
release in the window does not show at all. This module groups the fitted timers by the
releases of the fitted run and says so in words.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

TIMER_NAME = re.compile(r"(?:(?P<run>.+):)?setup\.timers\.fire_s\[(?P<k>\d+)\]$")
EVENT_MERGE_S = 0.02  # releases closer than this are one event (a group of fingers at once)


@dataclass(frozen=True)
class TimerGroup:
    """Timers (indices into the fit's parameters) fired between two finger releases."""

    run: str | None
    params: tuple[int, ...]  # indices into FitResult.names
    numbers: tuple[int, ...]  # timer numbers as the crew counts them (1-based)
    after_s: float | None  # the release before them (None: before the first)
    before_s: float | None  # the release after them (None: after the last: unseen)
    weights: tuple[float, ...]  # the best-known weighted mean time (weights sum to 1)
    mean_se_s: float  # standard error of that weighted mean
    each_se_s: float  # the largest standard error of one of them

    @property
    def seen(self) -> bool:
        return self.before_s is not None


def release_times_s(time_s: np.ndarray, fingers_free: np.ndarray,
                    merge_s: float = EVENT_MERGE_S) -> list[float]:
    """Times at which the count of released fingers crosses each half-integer, merged into
    events (fingers that let go within ``merge_s`` of each other; 0: every finger alone)."""
    t = np.asarray(time_s, float)
    f = np.asarray(fingers_free, float)
    out: list[float] = []
    for level in np.arange(0.5, max(float(np.nanmax(f)), 0.0) + 0.5, 1.0):
        above = np.flatnonzero(f >= level)
        if above.size == 0 or above[0] == 0:
            continue
        k = above[0]
        tc = t[k - 1] + (level - f[k - 1]) * (t[k] - t[k - 1]) / (f[k] - f[k - 1])
        if not out or tc - out[-1] > merge_s:
            out.append(float(tc))
    return out


def jet_flows(fire_s: np.ndarray, jet_diameter_m: np.ndarray, time_s: np.ndarray,
              cannon_pressure_Pa: np.ndarray) -> np.ndarray:
    """Per timer, the flow its jet opens at, up to a common factor (seed 000 eqs 14-15:
    Q = k A sqrt(2 P / rho), so d^2 sqrt(P) at the moment it fires): the weight with which
    its time counts in the bled volume a later release shows."""
    p = np.interp(np.asarray(fire_s, float), time_s, cannon_pressure_Pa)
    return np.asarray(jet_diameter_m, float) ** 2 * np.sqrt(np.maximum(p, 0.0))


def best_weights(block: np.ndarray) -> np.ndarray:
    """Weights (summing to 1) of the least-uncertain weighted mean of timers with covariance
    ``block``: C^-1 1 / (1' C^-1 1). Equal jets before a release: about equal weights; in
    general the bleed each jet adds (its area and the cannon pressure when it opens)."""
    n = block.shape[0]
    if n == 1 or not np.all(np.isfinite(block)) or not np.any(block):
        return np.full(n, 1.0 / n)
    a = np.linalg.pinv(block) @ np.ones(n)
    return a / a.sum() if abs(a.sum()) > 0 else np.full(n, 1.0 / n)


def groups(names: list[str], values: np.ndarray, cov: np.ndarray,
           releases: dict[str | None, list[float]],
           flow: np.ndarray | None = None) -> list[TimerGroup]:
    """The fitted timers (``names``/``values``, ``cov`` their covariance in s^2 over all
    parameters) grouped per run by the release events of that run. ``flow`` (per parameter,
    NaN off the timers): the flow each timer's jet opens at (``jet_flows``); the weights of
    a group are then what the log fixes, the flow-weighted mean, rather than the best-known
    mean of ``cov`` (which holds whatever the smooth model sees of the split)."""
    by_run: dict[str | None, list[tuple[int, int]]] = {}
    for i, n in enumerate(names):
        m = TIMER_NAME.match(n)
        if m:
            by_run.setdefault(m["run"], []).append((i, int(m["k"])))
    out = []
    for run, members in by_run.items():
        ev = sorted(releases.get(run, releases.get(None, [])))
        bounds = [None, *ev, None]
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            idx = [(i, k) for i, k in members
                   if (lo is None or values[i] >= lo) and (hi is None or values[i] < hi)]
            if not idx:
                continue
            ii = np.array([i for i, _ in idx])
            block = cov[np.ix_(ii, ii)]
            f = None if flow is None else np.asarray(flow, float)[ii]
            w = (f / f.sum() if f is not None and np.all(np.isfinite(f)) and np.all(f >= 0)
                 and f.sum() > 0 else best_weights(block))
            out.append(TimerGroup(run, tuple(int(i) for i in ii), tuple(k for _, k in idx),
                                  lo, hi, tuple(float(x) for x in w),
                                  float(np.sqrt(max(w @ block @ w, 0.0))),
                                  float(np.sqrt(np.max(np.diag(block))))))
    return out


def _list(numbers: tuple[int, ...]) -> str:
    s = [str(k) for k in numbers]
    return s[0] if len(s) == 1 else ", ".join(s[:-1]) + " and " + s[-1]


def sentences(gs: list[TimerGroup]) -> list[str]:
    """Warnings for the groups a crew chief must not read timer by timer."""
    out = []
    for g in gs:
        tag = f"run {g.run}: " if g.run else ""
        where = ("before the first finger lets go" if g.after_s is None else
                 f"between the finger releases at {g.after_s:.2f} s and "
                 f"{g.before_s:.2f} s" if g.before_s is not None else "")
        if not g.seen:
            first = g.after_s if g.after_s is not None else float("nan")
            out.append(f"{tag}timer{'s' if len(g.numbers) > 1 else ''} {_list(g.numbers)} "
                       f"fire{'' if len(g.numbers) > 1 else 's'} after the last finger "
                       f"release in the window ({first:.2f} s): the run does not see "
                       f"{'them' if len(g.numbers) > 1 else 'it'}, the value is the sheet's "
                       f"(+-{g.each_se_s * 1e3:.0f} ms)")
        elif len(g.numbers) > 1:
            every = "both" if len(g.numbers) == 2 else "all"
            out.append(f"{tag}timers {_list(g.numbers)} {every} fire {where}"
                       f"{f' ({g.before_s:.2f} s)' if g.after_s is None else ''}: the run "
                       f"sees only their combined bleed (a weighted mean time, +-"
                       f"{g.mean_se_s * 1e3:.1f} ms), not each one; the split between them "
                       f"stays near the sheet's (+-{g.each_se_s * 1e3:.0f} ms each)")
    return out


def widen_unseen(cov_z: np.ndarray, gs: list[TimerGroup], prior_sd_z: np.ndarray
                 ) -> np.ndarray:
    """The posterior covariance (z units) with what the log cannot show of the timers set
    back to the prior: for each group of timers fired between the same two releases, every
    split that keeps its weighted mean (``g.weights``); for a group after the last release,
    the group whole. The smooth release spreads each release over a few milliseconds, so a
    timer fired just before one lends the smooth model a view of the split that the switched
    truth (seed 000 eqs 1-17) does not have: on the SYNTHETIC campaign run camp19 (seed 77)
    timer 4 ended 18.3 ms off with a standard error of 3.8 ms, where the warning rightly
    said +-14 ms [measured 2026-12-18]. The data's information along those directions (and
    their cross terms) is removed, the prior's kept; the result is never narrower than
    ``cov_z`` in any direction."""
    from .covariance import psd_max

    n = cov_z.shape[0]
    cols = []
    for g in gs:
        idx = list(g.params)
        if g.seen and len(idx) < 2:
            continue
        if g.seen:  # the splits: an orthonormal basis of the null space of the weights
            _, _, vt = np.linalg.svd(np.asarray(g.weights, float)[None, :])
            basis = vt[1:].T
        else:
            basis = np.eye(len(idx))
        for b in basis.T:
            e = np.zeros(n)
            e[idx] = b
            cols.append(e)
    if not cols or not np.all(np.isfinite(cov_z)):
        return cov_z
    E = np.array(cols).T  # n x m, orthonormal columns
    try:
        info = np.linalg.inv(0.5 * (cov_z + cov_z.T))
    except np.linalg.LinAlgError:
        return cov_z
    Q = np.eye(n) - E @ E.T
    rows = np.flatnonzero(np.any(E != 0.0, axis=1))  # the timers' rows (their priors)
    sd = np.asarray(prior_sd_z, float)[rows]
    if not np.all(np.isfinite(sd)) or np.any(sd <= 0):
        return cov_z
    Er = E[rows]
    kept = Q @ info @ Q + E @ (Er.T @ (Er / sd[:, None] ** 2)) @ E.T
    try:
        wide = np.linalg.inv(0.5 * (kept + kept.T))
    except np.linalg.LinAlgError:
        return cov_z
    wide = 0.5 * (wide + wide.T)
    out = psd_max(0.5 * (cov_z + cov_z.T), wide)
    return cov_z if out is wide else out  # (psd_max could not compare them: keep cov_z)
