"""Where the run starts (the hit, t = 0) and where it stops being valid (the driver's lift)."""

from __future__ import annotations

import numpy as np

MOTION_RAD_S = 15.0      # driveshaft speed that is surely motion, not noise (143 rpm) [ours]
NOISE_FLOOR_RAD_S = 5.0  # smallest step above the resting speed taken as motion
LOOKBACK_S = 0.3         # how far before sure motion the first motion may be
REST_S = 0.5             # the resting samples before that, for the noise level
LIFT_THROTTLE = 0.5      # throttle below this after the launch is the lift
MIN_WINDOW_S = 0.5


def hit_from_marker(t_s: np.ndarray, marker: np.ndarray) -> float | None:
    on = np.flatnonzero(np.isfinite(marker) & (marker > 0.5))
    return float(t_s[on[0]]) if len(on) else None


def _sure_motion(v: np.ndarray) -> int | None:
    above = v > MOTION_RAD_S
    run3 = above[:-2] & above[1:-1] & above[2:]
    return int(np.argmax(run3)) if run3.any() else None


def sure_motion_s(t_s: np.ndarray, ds_rad_s: np.ndarray) -> float | None:
    """Logger time of sure driveshaft motion (three samples in a row above MOTION_RAD_S):
    the hit is before it."""
    ok = np.isfinite(ds_rad_s)
    k = _sure_motion(ds_rad_s[ok])
    return None if k is None else float(t_s[ok][k])


def hit_from_driveshaft(t_s: np.ndarray, ds_rad_s: np.ndarray) -> tuple[float | None, str]:
    """Logger time of the first driveshaft motion. Sure motion is three samples in a row above
    MOTION_RAD_S; looking back from there (at most LOOKBACK_S), the hit is half a sample before
    the first two samples in a row above the noise (rest + 4 standard deviations, at least
    NOISE_FLOOR_RAD_S), or, where the speed rises steadily from there, the straight line through
    it extrapolated back to rest (no further than the last sample at rest)."""
    ok = np.isfinite(ds_rad_s)
    t, v = t_s[ok], ds_rad_s[ok]
    k = _sure_motion(v)
    if k is None:
        return None, "no driveshaft motion"
    if k == 0:
        return float(t[0]), "the log starts after the hit"
    pre = v[(t < t[k] - LOOKBACK_S) & (t >= t[k] - LOOKBACK_S - REST_S)]
    if len(pre) < 5:
        pre = v[:k]
    lim = float(np.median(pre)) + max(4.0 * float(np.std(pre)), NOISE_FLOOR_RAD_S)
    a = v > lim
    pair = np.flatnonzero(a[:-1] & a[1:])
    pair = pair[(pair <= k) & (t[pair] >= t[k] - LOOKBACK_S)]
    j = int(pair[0]) if len(pair) else k
    if j == 0:
        return float(t[0]), "the log starts after the hit"
    rest = float(np.median(pre))
    hit = t[j] - 0.5 * (t[j] - t[j - 1])
    if j + 2 < len(v):
        slope = (v[j + 2] - v[j]) / (t[j + 2] - t[j])
        if slope > 0 and v[j + 1] > v[j]:  # a steady rise: extrapolate back to rest
            # no earlier than the last sample at rest: a clutch that grabs at once rings the
            # shaft (a fast rise, then an overshoot) and the line would reach too far back
            hit = float(np.clip(t[j] - (v[j] - rest) / slope, t[j - 1], t[j]))
    return float(hit), "first driveshaft motion"


SURGE_SEARCH_S = 0.03    # the engine surge is looked for this far around the driveshaft's hit
SURGE_RAD_S = 30.0       # a rise above the launch rpm that is surely the surge (286 rpm) [ours]


def hit_from_engine_surge(t_s: np.ndarray, engine_rad_s: np.ndarray, coarse_s: float,
                          until_s: float | None = None) -> float | None:
    """Logger time of the hit from the engine's surge off the launch rpm (the throttle opens
    at the hit and the engine gains some 150 rad/s in the first 10 ms, against a logger noise
    of a few rad/s), near the driveshaft's estimate ``coarse_s``: the parabola through the
    first three samples of the surge, followed back to the resting speed (at most one sample
    back). Sub-millisecond where the driveshaft, which rings at the hit and is sampled every
    10 ms, is only good to half a sample. The surge is looked for up to ``until_s`` as well
    (the sure driveshaft motion): two noise samples in a row can fake the driveshaft's first
    motion tens of ms before the hit (a SYNTHETIC campaign run: 77 ms early). None when no
    clear surge is there."""
    ok = np.isfinite(engine_rad_s)
    t, v = t_s[ok], engine_rad_s[ok]
    pre = v[(t < coarse_s - SURGE_SEARCH_S) & (t >= coarse_s - SURGE_SEARCH_S - REST_S)]
    if len(pre) < 5:
        return None
    rest = float(np.median(pre))
    lim = rest + max(4.0 * float(np.std(pre)), SURGE_RAD_S)
    end = max(coarse_s + SURGE_SEARCH_S, until_s if until_s is not None else -np.inf)
    near = np.flatnonzero((t >= coarse_s - SURGE_SEARCH_S) & (t <= end) & (v > lim))
    if not len(near):
        return None
    j = int(near[0])
    if j < 1 or j + 2 >= len(v) or not (v[j + 2] > v[j + 1] > v[j]):
        return None
    # samples at or below the limit before j are the rest; j is the first of the surge
    c = np.polyfit(t[j:j + 3] - t[j], v[j:j + 3], 2)
    roots = np.roots(c - np.array([0.0, 0.0, rest]))
    roots = roots[np.isreal(roots)].real
    back = roots[(roots <= 0.0) & (roots >= t[j - 1] - t[j])]
    if not len(back):
        return float(t[j - 1])  # the surge began right after the last resting sample
    return float(t[j] + back.max())


def lift_from_throttle(t_s: np.ndarray, throttle: np.ndarray) -> float | None:
    """Time (after the hit) of the last wide-open sample before the throttle closes."""
    ok = np.isfinite(throttle) & (t_s > 0.0)
    t, v = t_s[ok], throttle[ok]
    opened = np.flatnonzero(v >= LIFT_THROTTLE)
    if not len(opened):
        return None
    closed = np.flatnonzero((v < LIFT_THROTTLE) & (np.arange(len(v)) > opened[0]))
    if not len(closed):
        return None
    return float(t[closed[0] - 1])
