"""The comparison figure (`tuner compare --plot`, and `tuner simulate --plot` for one run):
engine and driveshaft rpm, clutch slip %, tyre slip %, speed (mph), acceleration (g) and
cannon pressure (psi) overlaid on a time or distance axis, timer events and the 60 / 330 /
660 / 1000 / 1320 ft marks, and the delta time against the first item."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from model.metrics import INCREMENTS_FT  # noqa: E402

from .traces import Trace, delta_time  # noqa: E402
from .units import G_M_S2, M_S_PER_MPH, PA_PER_PSI, RAD_S_PER_RPM  # noqa: E402

AXES = ("time", "distance")


def _x(tr: Trace, axis: str) -> np.ndarray:
    return tr.data["time_s"].to_numpy() if axis == "time" else tr.distance_past_start_ft()


def compare_figure(traces: list[Trace], axis: str = "time", title: str = "",
                   detail: bool = False):
    """One figure, a panel per channel (plus delta time with two items or more). ``detail``
    (one simulation): axle rpm, rear-wheel speed, true cannon pressure, rolling radius."""
    panels = ["rpm", "clutch", "tyre", "speed", "accel", "cannon"]
    if detail and any("rolling_radius_m" in tr.data for tr in traces):
        panels.append("radius")
    if len(traces) > 1:
        panels.append("delta")
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.1 * len(panels) + 1.0),
                             sharex=True)
    ax = dict(zip(panels, axes, strict=True))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, tr in enumerate(traces):
        c = colours[i % len(colours)]
        x, d = _x(tr, axis), tr.data
        ax["rpm"].plot(x, d["engine_speed_rad_s"] / RAD_S_PER_RPM, "-", color=c, lw=1.1,
                       label=f"{tr.label} engine" if detail else tr.label)
        ax["rpm"].plot(x, d["driveshaft_speed_rad_s"] / RAD_S_PER_RPM, "--", color=c, lw=1.0,
                       label=f"{tr.label} driveshaft" if detail else None)
        if detail and "axle_speed_rad_s" in d:
            ax["rpm"].plot(x, d["axle_speed_rad_s"] / RAD_S_PER_RPM, ":", color=c, lw=1.0,
                           label=f"{tr.label} axle")
        ax["clutch"].plot(x, d["clutch_slip"] * 100.0, color=c, lw=1.1, label=tr.label)
        ax["tyre"].plot(x, d["tyre_slip"] * 100.0, color=c, lw=1.1, label=tr.label)
        ax["speed"].plot(x, d["vehicle_speed_m_s"] / M_S_PER_MPH, color=c, lw=1.1,
                         label=f"{tr.label} vehicle")
        if detail:
            ax["speed"].plot(x, d["wheel_speed_m_s"] / M_S_PER_MPH, "--", color=c, lw=1.0,
                             label=f"{tr.label} rear wheel")
        ax["accel"].plot(x, d["accel_m_s2"] / G_M_S2, color=c, lw=1.1, label=tr.label)
        ax["cannon"].plot(x, d["cannon_pressure_Pa"] / PA_PER_PSI, color=c, lw=1.1,
                          label=f"{tr.label} sensor" if detail else tr.label)
        if detail and "cannon_pressure_true_Pa" in d:
            ax["cannon"].plot(x, d["cannon_pressure_true_Pa"] / PA_PER_PSI, ":", color=c,
                              label=f"{tr.label} true")
        if "radius" in ax and "rolling_radius_m" in d:
            ax["radius"].plot(x, d["rolling_radius_m"] * 1000.0, color=c, label=tr.label)
        _timer_lines(axes, ax["rpm"], tr, axis, c, i == 0)
        _increment_dots(ax["speed"], tr, axis, c)
    _increment_lines(axes, ax["speed"], traces[0], axis)
    ax["tyre"].set_ylim(*_slip_range(traces))
    if "delta" in ax:
        ref = traces[0]
        for i, tr in enumerate(traces):
            dt = delta_time(ref, tr)
            xd = dt["ref_time_s"] if axis == "time" else dt["distance_ft"]
            ax["delta"].plot(xd, dt["delta_s"], color=colours[i % len(colours)], lw=1.1,
                             label=f"{tr.label} - {ref.label}")
        ax["delta"].axhline(0.0, color="0.5", lw=0.6)
        ax["delta"].set_ylabel("delta time (s)\n+ = behind", fontsize=8)
    labels = {"rpm": "speed (rpm)\n— engine, -- driveshaft", "clutch": "clutch slip (%)",
              "tyre": "tyre slip (%)", "speed": "speed (mph)", "accel": "acceleration (g)",
              "cannon": "cannon (psi)", "radius": "rolling radius (mm)"}
    for name, a in ax.items():
        if name in labels:
            a.set_ylabel(labels[name], fontsize=8)
        a.grid(alpha=0.3)
        a.tick_params(labelsize=8)
        if name in ("rpm", "delta") or (detail and name in ("speed", "cannon")):
            a.legend(loc="best", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time from the hit (s)" if axis == "time"
                        else "distance from the start line (ft)")
    if axis == "distance":
        axes[-1].set_xlim(left=min(-5.0, float(axes[-1].get_xlim()[0])),
                          right=max(tr.finish_ft for tr in traces) + 10.0)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def _slip_range(traces: list[Trace]) -> tuple[float, float]:
    """Tyre-slip limits from the moving car (over 2 m/s, as the peak tyre slip metric): the
    slip ratio at standstill is large and says nothing."""
    vals = [tr.data.loc[tr.data["vehicle_speed_m_s"] > 2.0, "tyre_slip"].dropna() * 100.0
            for tr in traces]
    vals = [v for v in vals if len(v)]
    if not vals:
        return -10.0, 50.0
    lo = min(float(v.min()) for v in vals)
    hi = max(float(v.max()) for v in vals)
    pad = 0.1 * max(hi - lo, 10.0)
    return min(lo - pad, -2.0), max(hi + pad, 10.0)


def _timer_lines(axes, top, tr: Trace, axis: str, colour: str, name_them: bool) -> None:
    """A dotted vertical line per timer event, in the item's colour, in every panel; the
    first item's are named T1, T2, ..."""
    t_end = float(tr.data["time_s"].iloc[-1])
    for k, t in enumerate(tr.timers_s):
        if t > t_end:
            continue
        x = t if axis == "time" else tr.at_time(t)
        for a in axes:
            a.axvline(x, color=colour, ls=":", lw=0.8, alpha=0.7)
        if name_them:
            top.annotate(f"T{k + 1}", (x, 1.0), xycoords=("data", "axes fraction"),
                         fontsize=7, color=colour, ha="center", va="bottom")


def _increment_lines(axes, named, ref: Trace, axis: str) -> None:
    """Grey dashed lines at the marks (on a time axis, where the first item crosses them)."""
    inc = ref.increments()
    for ft in INCREMENTS_FT:
        if ft > ref.finish_ft + 1e-9:
            continue
        x = ft if axis == "distance" else inc[f"et_{ft}ft_s"] + ref.t_start_s
        if not np.isfinite(x):
            continue
        for a in axes:
            a.axvline(x, color="0.55", ls="--", lw=0.7)
        last = ft == max(m for m in INCREMENTS_FT if m <= ref.finish_ft + 1e-9)
        # the last label left of its line and a line lower (clear of the one before)
        named.annotate(f" {ft} ft " if last else f" {ft} ft", (x, 0.88 if last else 0.97),
                       xycoords=("data", "axes fraction"), fontsize=7, color="0.35",
                       ha="right" if last else "left", va="top")


def _increment_dots(a, tr: Trace, axis: str, colour: str) -> None:
    """A dot on the item's speed trace where it crosses each mark."""
    inc = tr.increments()
    t = tr.data["time_s"].to_numpy()
    v = tr.data["vehicle_speed_m_s"].to_numpy() / M_S_PER_MPH
    for ft in INCREMENTS_FT:
        et = inc.get(f"et_{ft}ft_s", np.nan)
        if not np.isfinite(et):
            continue
        tx = et + tr.t_start_s
        x = tx if axis == "time" else ft
        a.plot([x], [np.interp(tx, t, v)], "o", color=colour, ms=3.5)
