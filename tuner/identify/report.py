"""Report of a fit: measured against fitted like the seed's figures 5-9, residuals, the
parameter table with uncertainty, the correlation matrix and a JSON summary."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tuner.output import atomic_write, save_figure, write_json, write_table  # noqa: E402
from tuner.units import Units, air_summary, display_delta  # noqa: E402

from .result import MISFIT_SIGMA, FitResult, RunFit  # noqa: E402

RPM = 30.0 / math.pi
MPH = 1.0 / 0.44704
G = 1.0 / 9.80665
PSI = 1.0 / 6894.757

# (figure title, [(channel, label, factor)], unit)
PANELS = [
    ("Engine and driveshaft (seed fig. 5)", [("engine_speed_rad_s", "engine", RPM),
                                             ("driveshaft_speed_rad_s", "driveshaft", RPM)],
     "rpm"),
    ("Cannon pressure (seed fig. 6)", [("cannon_pressure_Pa", "cannon", PSI)], "psi"),
    ("Wheel and vehicle speed (seed fig. 7)", [("wheel_speed_m_s", "wheel", MPH),
                                               ("vehicle_speed_m_s", "vehicle", MPH)], "mph"),
    ("Rolling radius (seed fig. 8, model only)", [("rolling_radius_m", "rolling radius",
                                                   1000.0)], "mm"),
    ("Acceleration (seed fig. 9)", [("accel_m_s2", "longitudinal", G)], "g"),
]


def run_figure(rf: RunFit, title: str = "") -> plt.Figure:
    fig, axes = plt.subplots(len(PANELS), 1, figsize=(9, 2.4 * len(PANELS)), sharex=True)
    for ax, (name, chans, unit) in zip(axes, PANELS, strict=True):
        for k, (c, label, f) in enumerate(chans):
            col = f"C{k}"
            if c in rf.measured:
                ok = np.isfinite(rf.measured[c])
                ax.plot(rf.measured.time_s[ok], rf.measured[c][ok] * f, ".", ms=2, color=col,
                        alpha=0.5, label=f"{label} measured")
            if c in rf.fitted:
                ax.plot(rf.fitted.time_s, rf.fitted[c] * f, "-", color=col, lw=1.2,
                        label=f"{label} fitted")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(unit)
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time from the hit (s)")
    fig.suptitle(title or f"run {rf.name}: measured and fitted", fontsize=10)
    fig.tight_layout()
    return fig


def residual_figure(rf: RunFit) -> plt.Figure:
    chans = list(rf.rms)
    fig, axes = plt.subplots(len(chans), 1, figsize=(9, 1.6 * len(chans) + 0.5), sharex=True,
                             squeeze=False)
    for ax, c in zip(axes[:, 0], chans, strict=True):
        r = (rf.at_samples[c] - rf.measured[c]) / rf.sigma[c]
        ok = np.isfinite(r)
        ax.plot(rf.at_samples.time_s[ok], r[ok], ".", ms=2)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{c}\n/ sigma", fontsize=7)
        ax.set_title(f"{c}: RMS {rf.rms[c] / rf.sigma[c]:.2f} sigma", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time from the hit (s)")
    fig.tight_layout()
    return fig


def correlation_figure(res: FitResult) -> plt.Figure:
    n = len(res.names)
    fig, ax = plt.subplots(figsize=(max(5, 0.3 * n + 3), max(4, 0.3 * n + 2)))
    im = ax.imshow(res.corr, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    ax.set_xticklabels(res.names, rotation=90, fontsize=6)
    ax.set_yticklabels(res.names, fontsize=6)
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax.set_title("correlation of the fitted parameters", fontsize=9)
    fig.tight_layout()
    return fig


def markdown_table(res: FitResult) -> str:
    df = res.table()
    lines = ["| parameter | unit | prior | fitted | stderr | 95 % interval |",
             "|---|---|---|---|---|---|"]
    for _, r in df.iterrows():
        iv = f"{r.lo95:.5g} .. {r.hi95:.5g}" if "lo95" in df else ""
        lines.append(f"| {r.parameter} | {r.unit} | {r.prior:.5g} | {r.fitted:.5g} | "
                     f"{r.stderr:.3g} | {iv} |")
    return "\n".join(lines)


def _steps(res: FitResult) -> str:
    """The collocation's IPOPT iterations (its last solve) and the Levenberg-Marquardt steps
    of the fit kept on the simulated model (a shooting fit has no IPOPT iteration)."""
    parts = [f"{res.iterations} IPOPT iterations"] if getattr(res, "stages", None) else []
    sol = getattr(res, "solution", None)
    lm = getattr(sol, "polish", None) or getattr(sol, "fallback", None)
    if lm is not None:
        parts.append(f"{lm.iterations} LM steps")
    return " + ".join(parts) or f"{res.iterations} iterations"


def summary_text(res: FitResult, units: Units = "race") -> str:
    """A short plain-text summary: status, cost, each run's air (with its density altitude),
    RMS against noise (in race units or SI), warnings."""
    colloc = getattr(res, "cost_collocation", float("nan"))
    # (an optimum only when the collocation converged: after its fallback, a failed stage's)
    optimum = math.isfinite(colloc) and getattr(getattr(res, "solution", None), "fallback",
                                                None) is None
    cost = f"cost {res.cost:.6g}" + (" simulated" if res.polished else "") + (
        f" (collocation optimum {colloc:.6g})" if res.polished and optimum else "")
    out = [f"status: {res.status} ({'converged' if res.success else 'NOT converged'}), "
           f"{_steps(res)}, {cost}, {res.wall_s:.1f} s"]
    for r in res.runs:
        out.append(f"  {r.name:>12s} air {air_summary(r.params.track['air'], units)}")
        for c, v in r.rms.items():
            shown, unit = display_delta(c, v, units)
            ratio = v / r.sigma[c]
            out.append(f"  {r.name:>12s} {c:<24s} RMS {shown:10.4g} {unit:<5s} = "
                       f"{ratio:5.2f} sigma" + ("  misfit" if ratio > MISFIT_SIGMA else ""))
    out += [f"warning: {w}" for w in res.warnings]
    return "\n".join(out)


def write_report(res: FitResult, folder: str | Path) -> list[Path]:
    """Figures, the parameter table (CSV and Markdown) and fit.json into ``folder``, each file
    through a temporary file and a rename."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for rf in res.runs:
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in rf.name)
        for stem, fig in ((f"fit_{safe}", run_figure(rf)),
                          (f"residuals_{safe}", residual_figure(rf))):
            written.append(save_figure(fig, folder / f"{stem}.png", dpi=110))
    if len(res.names) > 1 and np.isfinite(res.corr).all():
        written.append(save_figure(correlation_figure(res), folder / "correlation.png",
                                   dpi=110))
    md = markdown_table(res) + "\n\n```\n" + summary_text(res) + "\n```\n"
    written += [write_table(res.table(), folder / "parameters.csv"),
                atomic_write(folder / "parameters.md", lambda tmp: Path(tmp).write_text(md)),
                write_json(res.to_json(), folder / "fit.json")]
    return written
