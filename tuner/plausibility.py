"""Plausibility flags of a run: the things a crew chief sees on a timeslip or a log at once.

``flags(run, params)`` gives one warning line per problem found (an empty list for a clean
run): tyre smoke, engine bog, over-rev and early clutch lock-up. ``run`` is what
``model.simulate`` returns (a ``Simulation``) or any frame with ``time_s`` and model channel
names in SI (a logged run's ``Run.data``, a fitted simulation's ``data``); a check whose
channels are missing is skipped. Channels a log lacks are derived where they can be: tyre slip
from rear-wheel and vehicle speed, clutch slip from engine and driveshaft speed.
"""

from __future__ import annotations

import math

import numpy as np

from model import ParameterSet
from model.columns import Columns
from model.metrics import FT_TO_M, lockup_time

RPM_PER_RAD_S = 30.0 / math.pi

# ours, because a slick past its grip peak for a sample or two is a tyre working at the limit,
# while a tenth of a second past it is visible smoke (and ten samples of a 100 Hz logger)
SMOKE_MIN_S = 0.1
# "after launch": the engine rpm metrics already start here (model/metrics.py,
# engine_rpm_min_after_0_3s); facts.md: the engine is at ~8400 rpm within ~0.1 s of the hit
LAUNCH_S = 0.3
# ours, because a good run's low point is ~7000 rpm near half-track (facts.md: 7075 rpm at
# 2.5 s on a Racepak trace, ~7000 rpm near half-track on motoiq's); 1000 rpm under that the
# engine is pulled down out of its power band: the clutch is ahead of the engine
BOG_RPM = 6000.0
# facts.md: "6 primary levers carry the first second; the 12 secondaries then come in one by
# one; full lock-up a little over 2.5 s". A pack locked within the first second ties the
# engine to the tyre while only the primaries should carry it (the smoked demo baseline
# locks at 0.34 s)
EARLY_LOCKUP_S = 1.0


def pacejka_peak_slip(B: float, C: float, E: float) -> float:
    """Slip at the peak of eq 22, D sin(C atan(Bx - E(Bx - atan Bx))): where the inner
    argument reaches tan(pi / 2C). ``inf`` when the curve has no peak (C <= 1)."""
    if C <= 1.0:
        return math.inf
    target = math.tan(math.pi / (2.0 * C))

    def inner(x: float) -> float:
        bx = B * x
        return bx - E * (bx - math.atan(bx)) - target

    hi = 1.0
    while inner(hi) < 0.0:
        hi *= 2.0
        if hi > 1e3:
            return math.inf
    lo = 0.0  # bisection to 1e-12 (60 halvings, microseconds): brentq would pull in
    while hi - lo > 1e-12:  # scipy.optimize, 0.3 s of a 0.5 s `tuner simulate`
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inner(mid) < 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


def rev_limit_rpm(params: ParameterSet) -> float:
    """The car's rev limit from its torque map: the first speed node where wide-open torque
    is down to the closed-throttle torque (the limiter cuts the fuel), else the map's end."""
    tm = params.car["engine"]["torque_map"]
    speeds = np.asarray(tm["speed_rpm"], dtype=float)
    rows = np.asarray(tm["torque_Nm"], dtype=float)
    cut = np.nonzero(rows[-1] <= rows[0] + 1e-9)[0]
    return float(speeds[cut[0]] if len(cut) else speeds[-1])


def flags(run, params: ParameterSet, *, window_s: tuple[float, float] | None = None
          ) -> list[str]:
    """One warning line per implausible feature of ``run`` (a ``Simulation`` or a frame with
    ``time_s``); ``params`` gives the tyre, the rev limit and the finish line. Only the part
    from the hit to the finish line (and inside ``window_s``, s after the hit) is judged."""
    table = (run.columns if isinstance(getattr(run, "columns", None), Columns)
             else getattr(run, "data", run))  # a Simulation, a logged run, or a frame
    df = _judged_part(Columns.of(table), params, window_s)
    if len(df) < 2:
        return []
    out = []
    for check in (_smoke, _bog, _over_rev, _early_lockup):
        line = check(df, params)
        if line:
            out.append(line)
    return out


def _judged_part(df: Columns, params: ParameterSet,
                 window_s: tuple[float, float] | None) -> Columns:
    df = df.rows(np.argsort(df["time_s"], kind="stable"))
    keep = np.ones(len(df), dtype=bool)
    t = df["time_s"]
    if window_s is not None:
        keep &= (t >= window_s[0] - 1e-9) & (t <= window_s[1] + 1e-9)
    if "distance_m" in df:
        finish_m = params.track["distance_ft"] * FT_TO_M + params.track["rollout_m"]
        past = np.nonzero(df["distance_m"] >= finish_m)[0]
        if len(past):
            keep &= t <= t[past[0]] + 1e-9
    lift_s = params.setup.get("driver", {}).get("lift_s")
    if lift_s is not None:
        keep &= t <= lift_s + 1e-9
    return df.rows(keep)


def _series(df: Columns, name: str, floor_m_s: float = 1.0) -> np.ndarray | None:
    """A channel of ``df``, or derived from others (a log's slips, as model/topfuel.py
    defines them; the tyre's with the car's slip-speed floor)."""
    if name in df and not np.isnan(df[name]).all():
        return np.asarray(df[name], dtype=float)
    if name == "tyre_slip" and {"wheel_speed_m_s", "vehicle_speed_m_s"} <= set(df):
        w, v = df["wheel_speed_m_s"], df["vehicle_speed_m_s"]
        return (w - v) / np.maximum(v, floor_m_s)
    if name == "clutch_slip" and {"engine_speed_rad_s", "driveshaft_speed_rad_s"} <= set(df):
        e = df["engine_speed_rad_s"]
        d = df["driveshaft_speed_rad_s"]
        return (e - d) / np.maximum(e, 1.0)
    return None


def _smoke(df: Columns, params: ParameterSet) -> str | None:
    tyre = params.car["tyre"]
    slip = _series(df, "tyre_slip", tyre["slip_speed_floor_m_s"])
    peak = pacejka_peak_slip(tyre["pacejka_B"], tyre["pacejka_C"], tyre["pacejka_E"])
    if slip is None or not math.isfinite(peak):
        return None
    t = df["time_s"]
    ok = np.isfinite(slip)
    t, slip = t[ok], slip[ok]
    over = slip > peak
    if not over.any():
        return None
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    # the longest stretch of consecutive samples past the peak
    edges = np.diff(np.concatenate([[0], over.astype(int), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    spans = t[ends] - t[starts] + dt
    k = int(np.argmax(spans))
    if spans[k] <= SMOKE_MIN_S:
        return None
    return (f"tyre smoke: tyre slip {slip.max() * 100:.0f} % (grip peak {peak * 100:.0f} %), "
            f"past the peak for {spans[k]:.2f} s from {t[starts[k]]:.2f} s")


def _engine_rpm(df: Columns) -> tuple[np.ndarray, np.ndarray] | None:
    w = _series(df, "engine_speed_rad_s")
    if w is None:
        return None
    t = df["time_s"]
    ok = np.isfinite(w)
    return t[ok], w[ok] * RPM_PER_RAD_S


def _bog(df: Columns, params: ParameterSet) -> str | None:
    rpm = _engine_rpm(df)
    if rpm is None:
        return None
    t, r = rpm
    after = t >= LAUNCH_S
    if not after.any() or r[after].min() >= BOG_RPM:
        return None
    k = int(np.argmin(np.where(after, r, np.inf)))
    return (f"engine bog: {r[k]:.0f} rpm at {t[k]:.2f} s, below the {BOG_RPM:.0f} rpm floor "
            f"after launch ({LAUNCH_S:g} s)")


def _over_rev(df: Columns, params: ParameterSet) -> str | None:
    rpm = _engine_rpm(df)
    if rpm is None:
        return None
    t, r = rpm
    limit = rev_limit_rpm(params)
    if r.max() <= limit:
        return None
    k = int(np.argmax(r))
    return f"over-rev: {r[k]:.0f} rpm at {t[k]:.2f} s, above the {limit:.0f} rpm rev limit"


def _early_lockup(df: Columns, params: ParameterSet) -> str | None:
    slip = _series(df, "clutch_slip")
    if slip is None:
        return None
    ok = np.isfinite(slip)
    t_lock = lockup_time(Columns({"time_s": df["time_s"][ok], "clutch_slip": slip[ok]}))
    if not (math.isfinite(t_lock) and t_lock < EARLY_LOCKUP_S):
        return None
    return (f"early lock-up: clutch locked at {t_lock:.2f} s, before {EARLY_LOCKUP_S:.2f} s "
            f"(the primaries carry the first second)")
