"""One figure with every channel of a run (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

from ..output import save_figure
from ..units import Units, display
from .errors import RunFileError
from .run import Run


def plot_run(run: Run, path: str | Path, units: Units = "race") -> None:
    """Every channel against time, in race units (rpm, mph, psi, g ...) or SI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chans = run.channels
    if not chans:
        raise RunFileError(str(path), f"{run.name} has no channels to plot (a timeslip?)")
    fig, axes = plt.subplots(len(chans), 1, sharex=True, figsize=(8, 1.6 * len(chans) + 1))
    axes = [axes] if len(chans) == 1 else list(axes)
    t0, t1 = run.window
    for ax, c in zip(axes, chans, strict=True):
        df = run.data[["time_s", c]].dropna()
        values, unit = display(c, df[c].to_numpy(), units)
        ax.plot(df.time_s, values, lw=0.8)
        ax.axvspan(t0, t1, color="0.9", zorder=0)
        ax.set_ylabel(f"{c}\n({unit})" if unit else c, fontsize=7)
        ax.tick_params(labelsize=7)
    axes[-1].set_xlabel("time after the hit (s); grey: valid window")
    axes[0].set_title(f"{run.name} ({run.provenance.get('file')})", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=80)
