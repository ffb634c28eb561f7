"""Validation on a held-out run: simulate the fitted car with that run's own setup and track
and compare with its log (residual RMS per channel, in SI and in units of sigma)."""

from __future__ import annotations

import numpy as np
import pandas as pd

import model

from .fit import run_params
from .problem import run_data


def validate(car: model.ParameterSet | str, run, window: tuple[float, float] | None = None,
             sigma: dict[str, float] | None = None) -> pd.DataFrame:
    """Per-channel RMS of (simulated - logged) on ``run``; ``car`` is a ParameterSet whose car
    part is used (e.g. ``FitResult.runs[0].params``) or a car name or file."""
    return validate_with_run(car, run, window, sigma)[0]


def validate_with_run(car: model.ParameterSet | str, run, window: tuple[float, float] | None
                      = None, sigma: dict[str, float] | None = None,
                      t_end_s: float | None = None):
    """``validate``'s table and the simulation it scored (run to ``t_end_s`` if later than
    the last fitted sample, e.g. to the end of the log for its distance marks)."""
    ps = run_params(run, car)
    d = run_data(run, ps, window, sigma)
    t_end = max(float(d.t_s[-1]) + 0.01, t_end_s or 0.0)
    sim = model.simulate(ps, "smooth", t_end_s=t_end, rate_hz=1000.0)
    rows = []
    for c, y, s in zip(d.channels, d.y, d.sigma, strict=True):
        ok = np.isfinite(y)
        ym = np.interp(d.t_s[ok], sim.data.time_s, sim.data[c])
        rms = float(np.sqrt(np.mean((ym - y[ok]) ** 2)))
        rows.append({"channel": c, "rms": rms, "sigma": float(s), "rms_sigma": rms / s,
                     "samples": int(ok.sum())})
    return pd.DataFrame(rows), sim


def _hats(x: np.ndarray, grid: list[float]) -> np.ndarray:
    """Linear-interpolation weights (len(x) x len(grid)), end values held."""
    g = np.asarray(grid, float)
    x = np.clip(x, g[0], g[-1])
    out = np.zeros((len(x), len(g)))
    k = np.clip(np.searchsorted(g, x, side="right") - 1, 0, len(g) - 2)
    u = (x - g[k]) / (g[k + 1] - g[k])
    out[np.arange(len(x)), k] = 1.0 - u
    out[np.arange(len(x)), k + 1] += u
    return out


def visited_mu_nodes(fitted: pd.DataFrame, car: dict, min_s: float = 0.05) -> np.ndarray:
    """Which friction-table nodes (temp x slip) the clutch used while it transmitted torque:
    the time-integral of each node's interpolation weight while slipping under load is at
    least ``min_s`` seconds. Slipping means above the lock-up threshold (2 % slip): below it
    the clutch is the locked damper and the friction table does not act."""
    mu = car["clutch"]["mu"]
    t = fitted["time_s"].to_numpy()
    w_e = fitted["engine_speed_rad_s"].to_numpy()
    slip = np.abs(w_e - fitted["driveshaft_speed_rad_s"].to_numpy())
    on = (fitted["clamp_load_N"].to_numpy() > 1.0) & (slip > 0.02 * np.maximum(w_e, 1.0))
    a = _hats(fitted["clutch_temp_K"].to_numpy(), mu["temp_K"])
    b = _hats(slip, mu["slip_rad_s"])
    dt = np.gradient(t)
    w = np.einsum("n,ni,nj->ij", dt * on, a, b)
    return w >= min_s


def lockup_drop_rad_s(t_s: np.ndarray, engine_rad_s: np.ndarray, lockup_s: float,
                      before_s: float = 0.4, after_s: float = 0.4) -> float:
    """How far the engine speed falls at lock-up: the highest speed in the ``before_s``
    before ``lockup_s`` minus the lowest in the ``after_s`` after it."""
    ok = np.isfinite(engine_rad_s)
    t, e = t_s[ok], engine_rad_s[ok]
    pre = e[(t >= lockup_s - before_s) & (t <= lockup_s)]
    post = e[(t >= lockup_s) & (t <= lockup_s + after_s)]
    return float(pre.max() - post.min())
