"""``tuner simulate``: run the car down the track and print its timeslip and limits."""

from __future__ import annotations

import argparse
import math

from model import simulate

from ..output import (
    FIGURE_SUFFIXES,
    TABLE_SUFFIXES,
    check_writable,
    dumps,
    save_figure,
    write_table,
)
from ..plausibility import flags
from ..units import (
    G_M_S2,
    M_S_PER_MPH,
    RAD_S_PER_RPM,
    Units,
    air_summary,
    column_units,
    fmt_accel,
    fmt_density_altitude,
    fmt_psi,
    fmt_rpm,
    fmt_slip,
    fmt_temperature,
    fmt_wear,
    units_of,
)
from .common import add_param_options, load_params

SHAKE_KEYS = ("shake_margin", "shake_margin_s", "shake_frequency_hz")
SLIP_ROWS = [("60 ft", "et_60ft_s", None), ("330 ft", "et_330ft_s", "mph_330ft"),
             ("660 ft", "et_660ft_s", "mph_660ft"), ("1000 ft", "et_1000ft_s", "mph_1000ft"),
             ("1320 ft", "et_1320ft_s", "mph_1320ft")]


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a run and print its timeslip and metrics",
                       description="Simulate the car from the hit to the finish line and print "
                                   "the timeslip, clutch and tyre figures and the energy audit.")
    add_param_options(p)
    p.add_argument("--formulation", choices=("smooth", "switched"), default="smooth",
                   help="smooth (differentiable, for fitting) or switched (the seed's logic)")
    p.add_argument("--distance-ft", type=float, choices=(1000.0, 1320.0),
                   help="track length (default: the track file's)")
    p.add_argument("--rate-hz", type=_rate_hz, default=100.0,
                   help="output rate, 1 to 10000 Hz (default 100)")
    p.add_argument("--out", help="write every channel to FILE.csv or FILE.parquet")
    p.add_argument("--plot", help="write the run plot (seed figures 5-9) to FILE.png")
    p.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    p.set_defaults(func=run)


def _rate_hz(text: str) -> float:
    try:
        rate = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(rate) and 1.0 <= rate <= 10000.0):
        raise argparse.ArgumentTypeError(f"{text} Hz is outside 1 to 10000 Hz")
    return rate


def run(args: argparse.Namespace) -> int:
    if args.out:
        check_writable(args.out, TABLE_SUFFIXES, "tables")
    if args.plot:
        check_writable(args.plot, FIGURE_SUFFIXES, "plots")
    ps = load_params(args)
    if args.distance_ft:
        ps = ps.set("track.distance_ft", args.distance_ft)
    sim = simulate(ps, args.formulation, rate_hz=args.rate_hz, jit=True)  # cached: ms to load
    metrics = sim.metrics()
    warnings = flags(sim, ps)  # smoke, bog, over-rev, early lock-up
    if args.out:
        write_table(sim.data, args.out, units=column_units(sim.data.columns))
    if args.plot:
        from ..compare_plot import compare_figure  # the channels and marks of `compare`
        from ..traces import from_simulation

        trace = from_simulation(ps.setup["name"], sim, "setup", ps.sources.get("setup", ""))
        save_figure(compare_figure([trace], "time", f"{ps.car['name']} / {ps.setup['name']} "
                                   f"({args.formulation})", detail=True), args.plot)
    if args.json:
        for key in SHAKE_KEYS:  # the same keys for both formulations
            metrics.setdefault(key, None)
        print(dumps({**metrics, "warnings": warnings}))
    else:
        print(format_metrics(metrics, f"{ps.car['name']}, setup {ps.setup['name']}, "
                                      f"{ps.track['name']}, {args.formulation}",
                             units=units_of(args), air=ps.track["air"]))
        for line in warnings:
            print(f"warning: {line}")
    return 0


def format_metrics(m: dict, title: str, units: Units = "race", air: dict | None = None) -> str:
    """The human summary, in race units (degF, inHg, thou, %, mph, rpm, g, psi) or ``si``."""
    si = units == "si"
    lines = [title, f"{'mark':>8} {'ET (s)':>8} {'m/s' if si else 'mph':>8}"]
    for label, et, mph in SLIP_ROWS:
        if et in m:
            v = m[mph] * M_S_PER_MPH if si and mph in m else m.get(mph)
            speed = f"{v:8.2f}" if mph and mph in m else f"{'':>8}"
            lines.append(f"{label:>8} {m[et]:8.3f} {speed}")
    weather = air_summary(air, units) if air else (
        f"{m['air_density_kg_m3']:.4f} kg/m3, "
        f"{fmt_density_altitude(m['density_altitude_ft'], units)}")
    rpm = (lambda x: fmt_rpm(x * RAD_S_PER_RPM, units))  # noqa: E731
    lines += [
        f"air {weather}; peak boost {fmt_psi(m.get('peak_boost_psi'), units)}",
        f"peak acceleration {fmt_accel(m['peak_accel_g'] * G_M_S2, units)}, clutch lock-up "
        f"{m['lockup_s']:.2f} s",
        f"peak tyre slip {fmt_slip(m['peak_tyre_slip'], units)}, peak clutch temperature "
        f"{fmt_temperature(m['peak_clutch_temp_K'], units)}, pack wear "
        f"{fmt_wear(m['wear_mm'] * 1e-3, units)}",
        f"engine {rpm(m['engine_rpm_min_after_0_3s'])} to {rpm(m['engine_rpm_max_after_0_3s'])}"
        f" after 0.3 s; energy audit residual {m['energy_residual'] * 100:.4f} % of engine work",
    ]
    if "accel_g_at_2_5s" in m:
        lines.append(f"at 2.5 s: {fmt_accel(m['accel_g_at_2_5s'] * G_M_S2, units)}, "
                     f"{rpm(m['engine_rpm_at_2_5s'])}")
    if m.get("shake_margin") is not None:
        lines.append(f"shake margin (least damping of the tyre-shake modes) "
                     f"{m['shake_margin']:.3f} at {m['shake_margin_s']:.2f} s, "
                     f"{m['shake_frequency_hz']:.1f} Hz")
    lines.append(f"simulated in {m['wall_s'] * 1000:.0f} ms")
    return "\n".join(lines)
