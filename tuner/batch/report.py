"""Leave-one-out read-outs: how well a car fitted to the other runs predicts each run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from .work import MARKS_FT


def generalisation(table: pd.DataFrame) -> dict:
    """Median over the left-out runs: prediction RMS per channel in sigmas, and the absolute
    error of each mark's time (s)."""
    ok = table[table["status"] == "ok"]
    out: dict = {"n_predicted": int(len(ok)), "pred_rms_sigma_median": {},
                 "abs_increment_error_s_median": {}}
    for c in sorted(c for c in ok.columns if c.startswith("pred_rms_sigma__")):
        v = ok[c].to_numpy(float)
        if np.isfinite(v).any():
            out["pred_rms_sigma_median"][c.removeprefix("pred_rms_sigma__")] = float(
                np.nanmedian(v))
    for m in MARKS_FT:
        c = f"pred_minus_log_{m}ft_s"
        if c in ok and np.isfinite(ok[c].to_numpy(float)).any():
            out["abs_increment_error_s_median"][f"{m}ft"] = float(
                np.nanmedian(np.abs(ok[c].to_numpy(float))))
    return out


def generalisation_lines(g: dict) -> list[str]:
    lines = [f"leave-one-out over {g['n_predicted']} runs (each predicted by the car fitted "
             f"to the others):"]
    if g["pred_rms_sigma_median"]:
        lines.append("  median prediction RMS / sigma: " + ", ".join(
            f"{c} {v:.1f}" for c, v in g["pred_rms_sigma_median"].items()))
    if g["abs_increment_error_s_median"]:
        lines.append("  median |predicted - logged| time to: " + ", ".join(
            f"{k} {1000 * v:.0f} ms" for k, v in g["abs_increment_error_s_median"].items()
            if math.isfinite(v)))
    return lines


def loo_plot(table: pd.DataFrame, path: str | Path):
    """``loo_figure`` written atomically to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    from ..output import save_figure

    save_figure(loo_figure(table), path)
    return path


def loo_figure(table: pd.DataFrame):
    """Two panels over the left-out runs: prediction RMS / sigma per channel, and predicted
    minus logged time to each mark (ms)."""
    import matplotlib.pyplot as plt

    ok = table[table["status"] == "ok"].sort_values("predicted_run")
    chans = sorted(c for c in ok.columns if c.startswith("pred_rms_sigma__"))
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(len(ok))
    w = 0.8 / max(len(chans), 1)
    for i, c in enumerate(chans):
        a.bar(x + i * w, ok[c].to_numpy(float), w, label=c.removeprefix("pred_rms_sigma__"))
    a.axhline(1.0, color="k", lw=0.8)
    a.set_xticks(x + 0.4 - w / 2, ok["predicted_run"], rotation=30, ha="right", fontsize=7)
    a.set_ylabel("prediction RMS / sigma")
    a.legend(fontsize=6)
    for m in MARKS_FT:
        c = f"pred_minus_log_{m}ft_s"
        if c in ok and np.isfinite(ok[c].to_numpy(float)).any():
            b.plot(x, 1000 * ok[c].to_numpy(float), "o-", label=f"{m} ft")
    b.axhline(0.0, color="k", lw=0.8)
    b.set_xticks(x, ok["predicted_run"], rotation=30, ha="right", fontsize=7)
    b.set_ylabel("predicted - logged time to mark (ms)")
    b.legend(fontsize=7)
    fig.suptitle("leave one out: each run predicted by the car fitted to the others")
    fig.tight_layout()
    return fig
