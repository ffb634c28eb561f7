"""A better starting car when the prior is on the wrong side of the tyre-smoke cliff.

The collocation starts from a forward simulation of the prior car. Where that simulation smokes
the tyres (peak slip far above the peak of the tyre curve) while the log shows them hooked up,
the guess is too far from the data for the solver. Before the fit, the clutch friction level
(the whole table scaled) is then fitted by least squares over forward simulations of the
smooth model to the logged speeds (a bounded Brent search, scipy ``minimize_scalar``: about
10 simulations, where ``least_squares`` with its finite differences took about 30 for the
same level), and the fit starts, and centres its clutch-table prior, at that level.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

import model
from tuner import interrupt

from .timeslip import apply_levels

SMOKE_SLIP = 0.5  # peak slip ratio of a car in smoke (the tyre curve peaks near 0.15)
HOOKED_SLIP = 0.3
SPEED_CHANNELS = {"engine_speed_rad_s": 13.0, "driveshaft_speed_rad_s": 8.4,
                  "vehicle_speed_m_s": 0.67}  # sigma: facts.md residual scales in SI


def logged_peak_slip(run, window: tuple[float, float]) -> float:
    d = run.data
    if not {"wheel_speed_m_s", "vehicle_speed_m_s"} <= set(d.columns):
        return math.nan
    m = d[(d.time_s >= window[0]) & (d.time_s <= window[1])]
    ok = m.vehicle_speed_m_s > 5.0
    if not ok.any():
        return math.nan
    return float(((m.wheel_speed_m_s - m.vehicle_speed_m_s) / m.vehicle_speed_m_s)[ok].max())


def _residuals(ps: model.ParameterSet, run, window) -> np.ndarray:
    try:
        sim = model.simulate(ps, t_end_s=window[1], rate_hz=100.0)
    except model.SimulationError as exc:
        interrupt.reraise_if_interrupted(exc)  # CVODES stopped by Ctrl-C
        return np.full(1, 1e3)
    d = run.data
    rows = []
    for ch, sigma in SPEED_CHANNELS.items():
        if ch not in d.columns:
            continue
        m = d[["time_s", ch]].dropna()
        m = m[(m.time_s >= window[0]) & (m.time_s <= window[1])]
        y = np.interp(m.time_s, sim.data.time_s, sim.data[ch])
        rows.append((y - m[ch].to_numpy()) / sigma / math.sqrt(len(m)))
    return np.concatenate(rows)


def level_start(run, ps: model.ParameterSet, window: tuple[float, float],
                log=None) -> model.ParameterSet:
    """``ps`` unchanged when its forward simulation is not in smoke where the log is hooked
    up; else ``ps`` with the clutch friction table scaled to fit the logged speeds."""
    log_slip = logged_peak_slip(run, window)
    try:
        prior = model.simulate(ps, t_end_s=window[1]).metrics(shake=False)
    except model.SimulationError as exc:
        interrupt.reraise_if_interrupted(exc)
        prior = {"peak_tyre_slip": math.inf}
    if not (prior["peak_tyre_slip"] > SMOKE_SLIP and log_slip < HOOKED_SLIP):
        return ps
    def cost(level: float) -> float:
        r = _residuals(apply_levels(ps, {"clutch_mu_level": float(level)}), run, window)
        return float(r @ r)

    sol = minimize_scalar(cost, bounds=(-0.7, 0.3), method="bounded",
                          options={"xatol": 2e-3, "maxiter": 40})
    factor = math.exp(float(sol.x))
    if log:
        log(f"fit: run {run.name}: the prior car smokes the tyres (peak slip "
            f"{prior['peak_tyre_slip']:.1f}, log {log_slip:.2f}); starting from the clutch "
            f"friction table x {factor:.3f} ({sol.nfev} simulations)")
    return apply_levels(ps, {"clutch_mu_level": float(sol.x)})
