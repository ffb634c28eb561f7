"""``tuner inspect RUN``: what a run file holds (channels, rates, window, warnings)."""

from __future__ import annotations

import argparse

from model.air import air_to_si
from model.errors import ModelInputError

from ..output import FIGURE_SUFFIXES, check_writable, dumps
from ..units import Units, air_summary, display, units_of


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "inspect", help="show the channels, rates, valid window and warnings of a run file",
        description="Load a logged run (CSV, Parquet, MDF4) or a timeslip, check it and show "
                    "its channels (SI), sample rates, valid window and warnings.")
    p.add_argument("run", metavar="RUN", help="run file (.csv, .parquet, .mf4, .timeslip.csv)")
    p.add_argument("--channel-map", metavar="FILE", help="channel map TOML for the file's columns")
    p.add_argument("--plot", metavar="FILE.png", help="plot every channel into this image")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..runs import load_run

    if args.plot:
        check_writable(args.plot, FIGURE_SUFFIXES, "plots")
    r = load_run(args.run, channel_map=args.channel_map)
    summary = r.summary()
    if args.plot:
        from ..runs.plot import plot_run

        plot_run(r, args.plot, units_of(args))
        summary["plot"] = args.plot
    if args.json:
        print(dumps(summary))
    else:
        print(format_table(summary, units_of(args)))
    return 0


def format_table(s: dict, units: Units = "race") -> str:
    """The human summary; channel ranges in race units (rpm, mph, psi, g, degF ...) or SI."""
    prov = s["provenance"]
    kind = {True: "SYNTHETIC", False: "real"}.get(prov.get("synthetic"), "origin unknown")
    out = [f"run {s['name']}  ({kind}, {prov['format']}: {prov['file']})"]
    if prov.get("notes"):
        out.append(f"notes: {prov['notes']}")
    t0, t1 = s["window_s"]
    if s["timeslip"] is not None:
        out.append("timeslip:")
        for key, v in s["timeslip"].items():
            out.append(f"  {key:<14} {v:9.3f}")
    else:
        out.append(f"hit: logger time {prov['hit_logger_time_s']:.3f} s ({prov['hit_from']})")
        out.append(f"valid window: {t0:.3f} to {t1:.3f} s after the hit ({prov['window_from']})")
        out.append(f"{'channel':<24} {'column':<20} {'file':<6} {'rate_hz':>8} {'samples':>8} "
                   f"{'min':>10} {'max':>10} unit")
        for name, c in s["channels"].items():
            lo, unit = display(name, c["min"], units) if c["min"] is not None else (None, "")
            hi, _ = display(name, c["max"], units) if c["max"] is not None else (None, "")
            lo_s, hi_s = (f"{v:>10.4g}" if v is not None else f"{'':>10}" for v in (lo, hi))
            out.append(f"{name:<24} {str(c['column']):<20} {str(c['file_unit']):<6} "
                       f"{c['rate_hz']:>8.2f} {c['samples']:>8d} {lo_s} {hi_s} {unit}")
    if s["track"]:
        out.append(f"track: {s['track'].get('name', '?')}, {_air_line(s['track'], units)}")
    if s["setup"]:
        out.append(f"setup: {s['setup'].get('name', '(unnamed)')}")
    out.append(f"warnings: {len(s['warnings'])}")
    out.extend(f"  - {w}" for w in s["warnings"])
    if s.get("plot"):
        out.append(f"plot: {s['plot']}")
    return "\n".join(out)



def _air_line(track: dict, units: Units) -> str:
    """The sidecar's weather (SI or race units) as one line with its density altitude."""
    air = track.get("air")
    if not isinstance(air, dict):
        return "air not given"
    try:
        return air_summary(air_to_si(air), units)
    except (ModelInputError, KeyError, TypeError, ValueError):
        return f"air {air}"
