"""A fit explained to the engineer who reads the report: the misfit per channel as a table,
and the parameters the data cannot tell apart as sentences."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..units import Units, display_delta
from .result import MISFIT_SIGMA, FitResult

# the prefixes of FitResult.warnings (tuner/identify/result.py) that list parameters
SINGULAR = "the data cannot separate (near-singular directions): "
PRIOR = "set mostly by the prior, not the data: "
CORR_LIMIT = 0.95


def misfit_table(res: FitResult, units: Units = "race") -> pd.DataFrame:
    """One row per run and channel: RMS of the residual (display units), the noise sigma
    and their ratio (1 is the noise floor; above ``MISFIT_SIGMA`` the model misses something)."""
    rows = []
    for r in res.runs:
        for c, v in r.rms.items():
            rms, unit = display_delta(c, v, units)
            sigma, _ = display_delta(c, r.sigma[c], units)
            ratio = v / r.sigma[c] if r.sigma[c] > 0 else float("nan")
            verdict = ("at the noise floor" if ratio <= 1.2 else
                       "close" if ratio <= MISFIT_SIGMA else "misfit: the model misses something")
            rows.append({"run": r.name, "channel": c, "unit": unit, "rms": float(rms),
                         "sigma": float(sigma), "rms_over_sigma": float(ratio),
                         "verdict": verdict})
    return pd.DataFrame(rows)


def _listed(res: FitResult, prefix: str) -> list[str]:
    for w in res.warnings:
        if w.startswith(prefix):
            return [n.strip() for n in w[len(prefix):].split(",") if n.strip()]
    return []


def correlated_pairs(res: FitResult, limit: float = CORR_LIMIT) -> list[tuple[str, str, float]]:
    """Pairs of fitted parameters with |correlation| above ``limit``, strongest first."""
    c = np.asarray(res.corr, float)
    n = len(res.names)
    if c.shape != (n, n) or not np.isfinite(c).all():
        return []
    pairs = [(res.names[i], res.names[j], float(c[i, j])) for i in range(n)
             for j in range(i + 1, n) if abs(c[i, j]) > limit]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def confounded_sentences(res: FitResult, max_pairs: int = 6) -> list[str]:
    """The fit's identifiability warnings as sentences a person can act on."""
    out = []
    for a, b, r in correlated_pairs(res)[:max_pairs]:
        how = ("rise together: more of one reads as more of the other"
               if r > 0 else "trade against each other: more of one reads as less of the "
                             "other")
        out.append(f"{a} and {b} {how} (correlation {r:+.2f}); the runs fix a combination "
                   f"of the two, not each one, so read either value only with the other.")
    more = len(correlated_pairs(res)) - max_pairs
    if more > 0:
        out.append(f"{more} more pairs are correlated beyond |r| = {CORR_LIMIT:g} "
                   f"(see the correlation figure).")
    sing = _listed(res, SINGULAR)
    if sing:
        out.append("Together, " + ", ".join(sing) + " move in a direction the data do not "
                   "see at all (a near-singular direction of the information): fix one of "
                   "them from the bench or the sheet, or add a run that moves it on its own.")
    weak = _listed(res, PRIOR)
    if weak:
        out.append(", ".join(weak) + (" is" if len(weak) == 1 else " are") + " set mostly by "
                   "the prior, not by the data: the fitted value is close to what the files "
                   "said, whatever the run.")
    # the timers grouped by the finger releases that show them (timers_seen.py)
    out += [w[0].upper() + w[1:] + "." for w in res.warnings
            if "combined bleed" in w or "the run does not see" in w]
    if not out:
        out.append("The data separate every fitted parameter: no pair is correlated beyond "
                   f"|r| = {CORR_LIMIT:g} and no direction is left to the prior.")
    return out
