"""The noise a log shows, from the log alone: a difference-based estimate per channel.

For samples y_k = s(t_k) + e_k of a smooth signal s and white noise e, the second differences
y_k+1 - 2 y_k + y_k-1 are the noise's (variance 6 sigma^2) plus the signal's curvature times
h^2, negligible at a logger's rate (Rice 1984; Gasser, Sroka and Jennen-Steinmetz 1986).
The median absolute deviation keeps the kinks (a finger release, the lock-up) and a spike
from inflating it. On the SYNTHETIC campaign it is within 0.85-1.21x the injected noise
(benchmarks/identify_campaign.py runs, 2026-12-17).
"""

from __future__ import annotations

import numpy as np

from .problem import Problem, RunData

MAD_TO_SD = 1.4826  # the MAD of a normal sample times this is its standard deviation


def log_noise(d: RunData) -> np.ndarray:
    """Per channel of ``d``, the noise standard deviation its samples show (SI; NaN with
    fewer than 20 samples)."""
    out = np.full(len(d.channels), np.nan)
    for k in range(len(d.channels)):
        y = d.y[k][np.isfinite(d.y[k])]
        if len(y) < 20:
            continue
        d2 = np.diff(y, 2)
        mad = float(np.median(np.abs(d2 - np.median(d2))))
        if mad == 0.0:  # a held or quantised channel: most differences are zero
            mad = float(np.std(d2)) / MAD_TO_SD
        out[k] = MAD_TO_SD * mad / np.sqrt(6.0)
    return out


def misfit_over_noise(prob: Problem, R: np.ndarray,
                      window_s: tuple[float, float] | None = None) -> tuple[float, str]:
    """The largest residual RMS over the log's own noise, of one channel of one run, from
    the residual rows ``R`` of ``prob`` (those of the samples in ``window_s``, if given),
    and that channel's name."""
    worst, name = 0.0, ""
    noises: dict[int, np.ndarray] = {}  # per run (by identity: names may repeat)
    for d, k, r, t in prob.channel_residuals(R):
        if window_s is not None:
            r = r[(t >= window_s[0]) & (t <= window_s[1])]
        if id(d) not in noises:
            noises[id(d)] = log_noise(d)
        noise = noises[id(d)][k]
        if len(r) < 20 or not np.isfinite(noise):
            continue
        if noise <= 0.0:  # a constant channel: judged against its sigma
            noise = float(d.sigma[k])
        v = float(np.sqrt(np.mean((r * d.sigma[k]) ** 2))) / noise  # SI over SI
        if v > worst:
            worst, name = v, f"{d.name} {d.channels[k]}"
    return worst, name
