"""``tuner compare A B ...``: logged runs, simulations of setups and fitted runs side by side:
the increments table, the delta time against the first item, an overlay plot."""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError
from ..output import FIGURE_SUFFIXES, check_writable, dumps
from ..units import M_S_PER_MPH, units_of

LOG_SUFFIXES = (".csv", ".txt", ".parquet", ".pq", ".mf4", ".mdf")
CAR_KEYS = {"vehicle", "tyre", "aero", "cannon"}
SETUP_KEYS = {"fingers", "timers", "driver"}
MARKS = ((60, "et_60ft_s", None), (330, "et_330ft_s", "mph_330ft"),
         (660, "et_660ft_s", "mph_660ft"), (1000, "et_1000ft_s", "mph_1000ft"),
         (1320, "et_1320ft_s", "mph_1320ft"))


def register(sub) -> None:
    p = sub.add_parser(
        "compare", help="compare logged runs and simulated setups: increments, delta time, plot",
        description="Compare logged runs, simulations of setups and fitted runs. Each ITEM is "
                    "a run file (.csv, .parquet, .mf4), a setup TOML (simulated with --car on "
                    "--track), or a fitted car TOML from `tuner fit --out` (simulated with its "
                    "FITTED.<run>.setup.toml; naming that setup file works too). Prefix "
                    "LABEL= to name an item. Prints the increments side by side and the delta "
                    "time at each mark against the first item; --plot overlays engine and "
                    "driveshaft rpm, clutch and tyre slip, speed, g, cannon pressure and the "
                    "delta time, with timer events and the increment marks.")
    p.add_argument("items", nargs="+", metavar="ITEM", help="[LABEL=]run, setup or fitted car")
    p.add_argument("--car", default="lex_joon_top_fuel",
                   help="car for setup items: bundled name or car TOML (default: %(default)s)")
    p.add_argument("--track", help="track for simulated items: bundled name or track TOML "
                                   "(default: santa_pod; a fitted run takes its log's track "
                                   "when that log is compared too)")
    p.add_argument("--axis", choices=("time", "distance"), default="time",
                   help="plot against time from the hit or distance from the start line")
    p.add_argument("--plot", metavar="FILE.png", help="write the overlay plot")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(func=run)


@dataclass
class Item:
    label: str | None
    path: Path                   # the file named
    kind: str                    # "log", "setup" or "fitted"
    car: Path | None = None      # a fitted item's car TOML
    setup: Path | None = None    # a setup item's or a fitted item's setup TOML
    run_name: str | None = None  # the run a fitted setup belongs to


def classify(arg: str) -> Item:
    """What an argument names, from the file itself; one line if it is none of the kinds."""
    label = None
    if not Path(arg).exists() and "=" in arg:
        label, arg = arg.split("=", 1)
        if not label.strip():
            raise UserError(f"{label}={arg}: empty label")
    p = Path(arg)
    if not p.is_file():
        raise UserError(f"{arg}: no such file")
    name = p.name.lower()
    if name.endswith(LOG_SUFFIXES):
        return Item(label, p, "log")
    if not name.endswith(".toml"):
        raise UserError(f"{arg}: not a run (.csv, .parquet, .mf4), setup or car file (.toml)")
    from model.params.io import read_toml

    doc = read_toml(p)
    if CAR_KEYS & set(doc):
        setup = _fitted_setup(p)
        return Item(label, p, "fitted", p, setup, setup.name[len(p.stem) + 1: -11])
    if SETUP_KEYS & set(doc):
        m = re.fullmatch(r"(.+)\.([^.]+)\.setup\.toml", p.name)
        car = p.with_name(f"{m.group(1)}.toml") if m else None
        if car is not None and car.is_file() and CAR_KEYS & set(read_toml(car)):
            return Item(label, p, "fitted", car, p, m.group(2))
        return Item(label, p, "setup", setup=p)
    what = "a track file, " if "distance_ft" in doc or "air" in doc else \
        "a run's sidecar, " if {"setup", "track"} & set(doc) else ""
    raise UserError(f"{arg}: {what}neither a setup TOML ([fingers], [timers]) nor a car TOML "
                    "([vehicle], [tyre])")


def _fitted_setup(car: Path) -> Path:
    """The ``<car>.<run>.setup.toml`` that `tuner fit --out` wrote beside a fitted car."""
    found = sorted(car.parent.glob(f"{car.stem}.*.setup.toml"))
    if not found:
        raise UserError(f"{car}: a car with no {car.stem}.<run>.setup.toml beside it: name "
                        "a setup TOML to simulate it with")
    if len(found) > 1:
        raise UserError(f"{car}: {len(found)} fitted setups beside it "
                        f"({', '.join(f.name for f in found)}): name the one to compare")
    return found[0]


def _load(items: list[Item], args: argparse.Namespace) -> tuple[list, list[str]]:
    """Traces in the order given (logs first loaded, so a fitted run can take its log's
    track), and notes for the human output."""
    from model import ParameterSet, simulate
    from model.params.io import read_toml

    from ..runs.load import load_runs
    from ..traces import from_run, from_simulation

    logs = {}
    for it in items:
        if it.kind == "log":
            logs[it.path] = load_runs([str(it.path)])[0]
    by_name = {r.name: r for r in logs.values()}
    traces, notes = [], []
    for it in items:
        if it.kind == "log":
            r = logs[it.path]
            traces.append(from_run(it.label or r.name, r))
            continue
        if it.kind == "setup":
            ps = ParameterSet.load(args.car, it.setup, args.track)
            label, source = it.label or ps.setup.get("name", it.path.stem), str(it.path)
        else:
            log = by_name.get(it.run_name)
            if log is not None and log.track and not args.track:
                ps = ParameterSet.from_docs(
                    read_toml(it.car), read_toml(it.setup), log.track,
                    {"car": str(it.car), "setup": str(it.setup),
                     "track": f"{log.provenance.get('file')} [track]"})
                notes.append(f"{it.car.name}: simulated on the track of the log {log.name}")
            else:
                ps = ParameterSet.load(it.car, it.setup, args.track)
                notes.append(f"{it.car.name}: simulated on the track "
                             f"{ps.track.get('name', ps.sources['track'])}")
            label = it.label or f"{it.run_name} fitted"
            source = f"{it.car} + {it.setup}"
        sim = simulate(ps, "smooth", rate_hz=100.0, jit=True)  # compiled once per machine
        traces.append(from_simulation(label, sim, it.kind, source))
    seen: dict[str, int] = {}
    for tr in traces:  # labels unique, in the order given
        seen[tr.label] = seen.get(tr.label, 0) + 1
        if seen[tr.label] > 1:
            tr.label = f"{tr.label} #{seen[tr.label]}"
    return traces, notes


def run(args: argparse.Namespace) -> int:
    if args.plot:
        check_writable(args.plot, FIGURE_SUFFIXES, "plots")
    items = [classify(a) for a in args.items]
    traces, notes = _load(items, args)
    rows = [comparison_row(tr, traces[0]) for tr in traces]
    flags = {tr.label: _flags(tr) for tr in traces}
    if args.plot:
        from ..compare_plot import compare_figure
        from ..output import save_figure

        save_figure(compare_figure(traces, args.axis, "  vs  ".join(t.label for t in traces)),
                    args.plot)
    if args.json:
        print(dumps({"axis": args.axis, "reference": traces[0].label,
                     "items": [{**row, "warnings": flags[row["label"]]} for row in rows],
                     "notes": notes, "plot": args.plot}))
    else:
        print(format_table(rows, units_of(args)))
        for tr in traces:
            for line in flags[tr.label]:
                print(f"warning: {tr.label}: {line}")
        for n in notes:
            print(f"note: {n}")
        if args.plot:
            print(f"plot: {args.plot}")
    return 0


def comparison_row(tr, ref) -> dict:
    """The increments of one item and its delta time at each mark against ``ref`` (SI)."""
    inc, base = tr.increments(), ref.increments()
    row = {"label": tr.label, "kind": tr.kind, "source": tr.source,
           "finish_ft": tr.finish_ft, "timers_s": tr.timers_s, **inc}
    for ft, et, _ in MARKS:
        row[f"delta_{ft}ft_s"] = inc[et] - base[et]
    return row


def _flags(tr) -> list[str]:
    """Plausibility warnings for a simulated item (tuner/plausibility.py, when present)."""
    if tr.sim is None:
        return []
    try:
        from ..plausibility import flags
    except ImportError:
        return []
    return list(flags(tr.sim, tr.params))


def format_table(rows: list[dict], units: str = "race") -> str:
    """The increments side by side, one row per item, and the delta against the first."""
    speed, unit = (M_S_PER_MPH, "m/s") if units == "si" else (1.0, "mph")
    w = max(12, *(len(r["label"]) for r in rows))
    head = f"{'':<{w}}" + "".join(f" {f'{ft} ft':>8}" + ("" if mph is None else f" {unit:>7}")
                                 for ft, _, mph in MARKS)
    lines = [f"{'ET (s), speed':<{w}}" + head[w:]]
    for r in rows:
        cells = []
        for _, et, mph in MARKS:
            cells.append(f" {_num(r[et], '8.3f')}")
            if mph is not None:
                cells.append(f" {_num(r[mph] * speed, '7.2f')}")
        lines.append(f"{r['label']:<{w}}" + "".join(cells))
    if len(rows) > 1:
        lines.append(f"delta time against {rows[0]['label']} (s, + = behind):")
    for r in rows[1:]:
        lines.append(f"{r['label']:<{w}}" + "".join(
            f" {_num(r[f'delta_{ft}ft_s'], '+8.3f')}" + ("" if mph is None else f" {'':>7}")
            for ft, _, mph in MARKS))
    return "\n".join(line.rstrip() for line in lines)


def _num(x: float, fmt: str) -> str:
    width = int(re.match(r"\+?(\d+)", fmt).group(1))
    return format(x, fmt) if x == x else f"{'-':>{width}}"

