"""Runs on one footing for comparison: a logged run or a simulation as a ``Trace``, the same
channels (SI) on a uniform time base from the hit to the finish line, with the distance
travelled, the clutch and tyre slip, the timer events, the increments and the delta time."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from model.metrics import INCREMENTS_FT, TRAP_FT, crossing_time

from .errors import UserError
from .units import M_PER_FT, M_S_PER_MPH

# the channels every trace carries (NaN where a log lacks one); SI, names as the model's
CHANNELS = ("engine_speed_rad_s", "driveshaft_speed_rad_s", "vehicle_speed_m_s",
            "wheel_speed_m_s", "accel_m_s2", "cannon_pressure_Pa")
# a simulation's extra detail, kept for the single-run plot (`tuner simulate --plot`)
DETAIL = ("axle_speed_rad_s", "rolling_radius_m", "cannon_pressure_true_Pa")
LOG_RATE_HZ = 100.0
SLIP_FLOOR_M_S = 1.0  # the bundled car's tyre.slip_speed_floor_m_s: slip at standstill
DEFAULT_ROLLOUT_M = 0.3
DEFAULT_FINISH_FT = 1320.0


@dataclass
class Trace:
    """One item of a comparison. ``data``: time_s (from the hit), distance_m (from the
    start position), CHANNELS, clutch_slip and tyre_slip (fractions), up to the finish."""

    label: str
    kind: str                  # "log", "setup" or "fitted"
    source: str                # the file(s) it came from
    data: pd.DataFrame
    rollout_m: float
    finish_ft: float
    timers_s: list[float] = field(default_factory=list)
    params: object | None = None  # the ParameterSet of a simulated item
    sim: object | None = None     # its model.Simulation

    @property
    def t_start_s(self) -> float:
        """Time from the hit to the start beam (the clock starts there)."""
        return crossing_time(self.data, self.rollout_m)

    def distance_past_start_ft(self) -> np.ndarray:
        return (self.data["distance_m"].to_numpy() - self.rollout_m) / M_PER_FT

    def at_time(self, t_s: float) -> float:
        """Distance past the start beam (ft) at ``t_s`` after the hit."""
        return float(np.interp(t_s, self.data["time_s"], self.distance_past_start_ft()))

    def increments(self) -> dict[str, float]:
        """ET (s) at 60, 330, 660, 1000 and 1320 ft and the speed over the last 66 ft before
        each mark from 330 ft on, as ``tuner simulate`` reports them; NaN if not reached
        (or past the finish line)."""
        t0 = self.t_start_s
        out: dict[str, float] = {}
        for ft in INCREMENTS_FT:
            reach = ft <= self.finish_ft + 1e-9
            t_mark = crossing_time(self.data, self.rollout_m + ft * M_PER_FT) if reach \
                else float("nan")
            out[f"et_{ft}ft_s"] = t_mark - t0
            if ft >= 330:
                t_trap = crossing_time(self.data, self.rollout_m + (ft - TRAP_FT) * M_PER_FT) \
                    if reach else float("nan")
                out[f"mph_{ft}ft"] = TRAP_FT * M_PER_FT / (t_mark - t_trap) / M_S_PER_MPH
        return out

    def et_at(self, distance_ft: np.ndarray) -> np.ndarray:
        """Elapsed time (from the start beam) at each distance past it; NaN beyond reach."""
        d = self.distance_past_start_ft()
        t = self.data["time_s"].to_numpy()
        moving = d > -1e-9  # past the beam the distance grows strictly
        if moving.sum() < 2:
            return np.full(np.shape(distance_ft), np.nan)
        d, t = d[moving], t[moving]
        et = np.interp(distance_ft, d, t, right=np.nan) - self.t_start_s
        return np.where(np.asarray(distance_ft) <= min(d[-1], self.finish_ft) + 1e-9, et,
                        np.nan)


def delta_time(ref: Trace, other: Trace, step_ft: float = 1.0) -> pd.DataFrame:
    """``other``'s elapsed time minus ``ref``'s at equal distance past the start beam (s):
    positive where ``other`` is behind. Columns distance_ft, delta_s, ref_time_s (time from
    the hit at which ``ref`` is at that distance, for a time axis)."""
    end = min(ref.finish_ft, other.finish_ft)
    d = np.arange(0.0, end + 1e-9, step_ft)
    et_ref = ref.et_at(d)
    delta = other.et_at(d) - et_ref
    return pd.DataFrame({"distance_ft": d, "delta_s": delta,
                         "ref_time_s": et_ref + ref.t_start_s})


def _finish_cut(df: pd.DataFrame, rollout_m: float, finish_ft: float) -> pd.DataFrame:
    """Up to the first sample past the finish line (the line itself stays interpolable)."""
    past = np.nonzero(df["distance_m"].to_numpy() >= rollout_m + finish_ft * M_PER_FT)[0]
    if len(past):
        df = df.iloc[: past[0] + 1]
    return df.reset_index(drop=True)


def _slips(df: pd.DataFrame) -> pd.DataFrame:
    """Clutch slip (engine - driveshaft) / engine and tyre slip (wheel - vehicle) / vehicle,
    the same formula for a log and a simulation (model/topfuel.py's, floors included)."""
    e, d = df["engine_speed_rad_s"], df["driveshaft_speed_rad_s"]
    df["clutch_slip"] = (e - d) / np.maximum(e, 1.0)
    w, v = df["wheel_speed_m_s"], df["vehicle_speed_m_s"]
    df["tyre_slip"] = (w - v) / np.maximum(v, SLIP_FLOOR_M_S)
    return df


def from_simulation(label: str, sim, kind: str, source: str) -> Trace:
    """A ``model.Simulation`` (its track's rollout and finish, its setup's timers)."""
    ps = sim.params
    cols = ["time_s", "distance_m", *CHANNELS, *(c for c in DETAIL if c in sim.data)]
    df = _slips(sim.data[cols].copy())
    rollout, finish = ps.track["rollout_m"], ps.track["distance_ft"]
    return Trace(label, kind, source, _finish_cut(df, rollout, finish), rollout, finish,
                 list(ps.setup["timers"]["fire_s"]), ps, sim)


def from_run(label: str, run) -> Trace:
    """A logged ``Run``: every channel interpolated from its own samples onto one 100 Hz
    grid over the valid window from the hit; distance by integrating the vehicle speed."""
    src = run.provenance.get("file", run.name)
    if run.timeslip is not None:
        raise UserError(f"{src}: a timeslip has no channels to overlay (give a logged run)")
    if "vehicle_speed_m_s" not in run.data or run.data["vehicle_speed_m_s"].notna().sum() < 2:
        raise UserError(f"{src}: no vehicle speed channel: cannot place the run on the track "
                        "(distance, increments)")
    t0, t1 = max(run.window[0], 0.0), run.window[1]
    n = int(np.floor((t1 - t0) * LOG_RATE_HZ + 1e-9))
    t = t0 + np.arange(n + 1) / LOG_RATE_HZ
    cols = {"time_s": t}
    for c in CHANNELS:
        if c in run.data and run.data[c].notna().sum() >= 2:
            s = run.data[["time_s", c]].dropna()
            cols[c] = np.interp(t, s["time_s"], s[c], left=np.nan, right=np.nan)
        else:
            cols[c] = np.full(len(t), np.nan)
    df = pd.DataFrame(cols)
    v = np.nan_to_num(np.clip(df["vehicle_speed_m_s"].to_numpy(), 0.0, None))
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    df.insert(1, "distance_m", dist)
    df["vehicle_speed_m_s"] = v  # crossing_time's Hermite needs a speed everywhere
    track = run.track or {}
    rollout = float(track.get("rollout_m", DEFAULT_ROLLOUT_M))
    finish = float(track.get("distance_ft", DEFAULT_FINISH_FT))
    timers = list(((run.setup or {}).get("timers") or {}).get("fire_s") or [])
    return Trace(label, "log", src, _finish_cut(_slips(df), rollout, finish), rollout, finish,
                 [float(x) for x in timers])
