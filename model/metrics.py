"""Run metrics: increments and trap speeds, peaks, lock-up, wear and the energy audit. Each
function reads columns by name (a ``Columns`` or a DataFrame)."""

from __future__ import annotations

import numpy as np

from .chassis import G_M_S2
from .topfuel import ENERGY

FT_TO_M = 0.3048
MPH_PER_M_S = 1.0 / 0.44704
INCREMENTS_FT = (60, 330, 660, 1000, 1320)
TRAP_FT = 66.0  # timeslip speeds are averages over the last 66 ft before the mark (NHRA)


def crossing_time(df, distance_m: float) -> float:
    """Time the car reaches ``distance_m``; cubic Hermite between samples (x' = v)."""
    s = np.asarray(df["distance_m"])
    if s[-1] < distance_m:
        return float("nan")
    k = int(np.searchsorted(s, distance_m))
    t = np.asarray(df["time_s"])
    if k == 0:
        return float(t[0])
    v = np.asarray(df["vehicle_speed_m_s"])
    t0, t1, s0, s1, v0, v1 = t[k - 1], t[k], s[k - 1], s[k], v[k - 1], v[k]
    h = t1 - t0
    lo, hi = 0.0, 1.0
    for _ in range(50):  # bisection on the Hermite cubic (monotone: v >= 0)
        u = 0.5 * (lo + hi)
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        su = h00 * s0 + h10 * h * v0 + h01 * s1 + h11 * h * v1
        lo, hi = (u, hi) if su < distance_m else (lo, u)
    return float(t0 + 0.5 * (lo + hi) * h)


LOCKUP_SLIP = 0.02  # clutch slip (fraction of engine speed) below which the clutch is locked


def lockup_time(df, after_s: float = 0.05) -> float:
    """First time after ``after_s`` that the clutch slip falls below ``LOCKUP_SLIP``,
    interpolated between samples (nan if it never locks)."""
    t = np.asarray(df["time_s"])
    slip = np.asarray(df["clutch_slip"])
    below = np.nonzero((slip < LOCKUP_SLIP) & (t > after_s))[0]
    if not len(below):
        return float("nan")
    k = int(below[0])
    if k == 0 or t[k - 1] <= after_s or slip[k - 1] == slip[k]:
        return float(t[k])
    u = (slip[k - 1] - LOCKUP_SLIP) / (slip[k - 1] - slip[k])
    return float(t[k - 1] + u * (t[k] - t[k - 1]))


def energy_audit(df) -> dict:
    """Engine work against stored energy and every loss, at the last sample (J)."""
    def last(name: str) -> float:
        return float(np.asarray(df[name])[-1])

    def gained(name: str) -> float:
        col = np.asarray(df[name])
        return float(col[-1] - col[0])

    terms = {"engine_work_J": last("engine_work_J"), "kinetic_J": gained("kinetic_J"),
             "spring_J": gained("spring_J"), "clutch_heat_J": last("clutch_heat_J")}
    for name in ENERGY[1:]:
        terms[name] = last(name)
    accounted = sum(v for k, v in terms.items() if k != "engine_work_J")
    terms["residual_J"] = terms["engine_work_J"] - accounted
    terms["residual_fraction"] = terms["residual_J"] / terms["engine_work_J"]
    return terms


def run_metrics(sim, shake: bool = True) -> dict:
    """The metrics of ``tuner simulate --json`` (times from the start beam, after rollout).

    ``shake_margin`` is the least damping ratio of the slipping-phase linearisation along the
    run (model/shake.py); a smooth run only, since it needs the differentiable model."""
    df = sim.columns
    rollout = sim.params.track["rollout_m"]
    t_start = crossing_time(df, rollout)
    out: dict = {}
    finish_ft = sim.params.track["distance_ft"]
    for ft in INCREMENTS_FT:
        if ft > finish_ft + 1e-9:
            continue
        t_mark = crossing_time(df, rollout + ft * FT_TO_M)
        out[f"et_{ft}ft_s"] = t_mark - t_start
        if ft >= 330:
            t_trap = crossing_time(df, rollout + (ft - TRAP_FT) * FT_TO_M)
            out[f"mph_{ft}ft"] = TRAP_FT * FT_TO_M / (t_mark - t_trap) * MPH_PER_M_S
    t_fin = crossing_time(df, rollout + finish_ft * FT_TO_M)
    run = df.rows(df["time_s"] <= t_fin) if np.isfinite(t_fin) else df
    out["peak_accel_g"] = float(run["accel_m_s2"].max() / G_M_S2)
    out["lockup_s"] = lockup_time(run)
    moving = run["vehicle_speed_m_s"] > 2.0
    out["peak_tyre_slip"] = (float(run["tyre_slip"][moving].max()) if moving.any()
                             else float("nan"))
    out["peak_clutch_temp_K"] = float(run["clutch_temp_K"].max())
    out["wear_mm"] = float(run["wear_m"][-1] * 1000.0)
    rpm = run["engine_speed_rad_s"] * 30.0 / np.pi
    after = rpm[run["time_s"] >= 0.3]
    out["engine_rpm_min_after_0_3s"] = float(after.min()) if after.size else float("nan")
    out["engine_rpm_max_after_0_3s"] = float(after.max()) if after.size else float("nan")
    if "engine_work_J" in run:  # (a run simulated with energy=False has no audit)
        out["energy_residual"] = energy_audit(run)["residual_fraction"]
    t_all = df["time_s"]
    if t_all[-1] >= 2.5:  # the Racepak reading point the press quotes (facts.md)
        out["accel_g_at_2_5s"] = float(np.interp(2.5, t_all, df["accel_m_s2"])) / G_M_S2
        out["engine_rpm_at_2_5s"] = float(np.interp(2.5, t_all, df["engine_speed_rad_s"])
                                          ) * 30.0 / np.pi
    if "boost_Pa" in run:
        out["peak_boost_psi"] = float(run["boost_Pa"].max()) / 6894.757
    out["air_density_kg_m3"] = sim.params.air_density_kg_m3()
    out["density_altitude_ft"] = sim.params.density_altitude_ft()
    if shake and sim.formulation == "smooth":
        from .shake import shake_margin_of  # shake imports simulate, which imports this

        shake_at = shake_margin_of(sim)
        out["shake_margin"] = shake_at.margin
        out["shake_margin_s"] = shake_at.time_s
        out["shake_frequency_hz"] = shake_at.frequency_hz
    out["wall_s"] = sim.wall_s
    return out
