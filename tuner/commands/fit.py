"""``tuner fit``: identify car parameters from logged runs by direct collocation."""

from __future__ import annotations

import argparse
import json
import math
import sys

from .. import interrupt
from ..errors import SolverError, UserError
from ..runs.load import load_runs
from ..units import units_of


def register(sub) -> None:
    p = sub.add_parser(
        "fit", help="fit car parameters to logged runs (direct collocation, IPOPT)",
        description="Fit the free parameter groups of the car (shared) and of each run's setup "
                    "and track to the logged channels by Radau collocation of the smooth "
                    "model. Writes the fitted car only when IPOPT converged.")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run files (CSV, Parquet, MDF4)")
    p.add_argument("--car", default=None,
                   help="bundled car name or car TOML (default: the run's car, else "
                        "lex_joon_top_fuel)")
    p.add_argument("--setup", default=None,
                   help="setup TOML the runs ran with (default: each run's sidecar; a run "
                        "without one is fitted from the car's setup, and the summary says so)")
    p.add_argument("--track", default=None,
                   help="bundled track name or track TOML (default: each run's sidecar, "
                        "else santa_pod)")
    p.add_argument("--channel-map", default=None, metavar="MAP.toml",
                   help="channel map for logs whose sidecar names none (column, unit, rate)")
    p.add_argument("--free", default=None,
                   help="comma list of groups: finger_weights, finger_weights_each, "
                        "finger_mass, timers, clutch_mu, aero, tyre, engine_multiplier, "
                        "sensor_lag, wear, track, hit (where the true hit lies against "
                        "the one found: each run's hit offset) (default: clutch_mu,aero). "
                        "A timeslip is "
                        "fitted by its own groups instead (default: all of them): "
                        "engine_level, clutch_mu_level, drag_coefficient, grip_factor, "
                        "timer_shift, launch_rpm, finger_weights, engine_shape")
    p.add_argument("--window", metavar="T0,T1", help="fit window in s after the hit "
                                                     "(default: each run's valid window)")
    p.add_argument("--out", metavar="FITTED.toml",
                   help="write the fitted car TOML (a new name, with provenance and every "
                        "fitted value +- its standard error) and, per run, its fitted setup "
                        "as FITTED.<run>.setup.toml")
    p.add_argument("--report", metavar="DIR", help="write figures and tables into DIR")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--hessian", choices=("gn-exact", "gauss-newton", "exact", "lbfgs"),
                   default="gn-exact",
                   help="IPOPT Hessian: Gauss-Newton then exact if needed (default), "
                        "Gauss-Newton only, exact only, or limited-memory")
    p.add_argument("--intervals-per-s", type=float, default=50.0,
                   help="collocation intervals per second (default: %(default)s)")
    p.add_argument("--degree", type=int, default=3, help="Radau degree (default: 3)")
    p.add_argument("--max-rate-hz", type=float, default=None,
                   help="thin each channel's samples to at most this rate (Hz)")
    p.add_argument("--sigma", action="append", default=[], metavar="CHANNEL=VALUE",
                   help="noise sigma of a channel in SI (repeatable)")
    p.add_argument("--skip-start", type=float, default=0.05, metavar="S",
                   help="do not fit the first S seconds after the hit: hit-alignment jitter "
                        "and the clutch take-up transient (default: %(default)s). The rest "
                        "of the launch, to 0.2 s, joins last, and is left out with a warning "
                        "when the model cannot follow it")
    p.add_argument("--max-iter", type=int, default=150, help="IPOPT iterations per stage")
    p.add_argument("--multiplier-step", type=float, default=0.5, metavar="S",
                   help="with engine_multiplier free: multiplier table nodes every S seconds "
                        "(0: keep the car's table; default: %(default)s)")
    p.add_argument("--first", choices=("shooting", "collocation"), default="shooting",
                   help="one run: try single shooting over growing windows first, kept when "
                        "every channel ends within 1.5x the noise the log shows (default), or "
                        "go straight to the collocation")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="a joint fit of several runs simulates them in N processes "
                        "(default: one per core; 1: all in this process)")
    p.set_defaults(func=run)


def _window(text: str | None) -> tuple[float, float] | None:
    if not text:
        return None
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise UserError(f"--window {text!r}: expected T0,T1 in seconds") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a >= b:
        raise UserError(f"--window {text!r}: T0 must be smaller than T1")
    return a, b


def _sigma(items: list[str]) -> dict[str, float]:
    out = {}
    for it in items:
        if "=" not in it:
            raise UserError(f"--sigma {it!r}: expected CHANNEL=VALUE")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise UserError(f"--sigma {it!r}: {v!r} is not a number") from None
        if not out[k.strip()] > 0:
            raise UserError(f"--sigma {it!r}: must be positive")
    return out


def _timeslip(args: argparse.Namespace, runs: list) -> int:
    """A timeslip: fit its levels and shape parameters by forward simulations."""
    from ..identify.fit import run_params
    from ..identify.timeslip import fit_timeslip, parse_groups

    if len(runs) != 1:
        raise UserError("fit one timeslip at a time")
    run = runs[0]
    groups = parse_groups(args.free)
    with interrupt.interruptible():  # Ctrl-C stops the simulations: exit 130, nothing written
        ts = fit_timeslip(run_params(run, args.car), run.timeslip, groups)
    rel = ts.relative_errors()
    out = {"status": ts.status, "success": ts.success,
           "params": dict(zip(ts.names, map(float, ts.factors), strict=True)),
           "stderr_z": dict(zip(ts.names, map(float, ts.stderr_log), strict=True)),
           "residuals": ts.residuals, "relative_errors": rel, "sigmas": ts.sigmas,
           "warnings": ts.warnings, "nfev": ts.nfev, "wall_s": ts.wall_s}
    if args.json:
        print(json.dumps(out))
    else:
        for n, f, s_ in zip(ts.names, ts.factors, ts.stderr_log, strict=True):
            if n == "timer_shift":
                print(f"{n:<20s} {1000 * f:+.0f} ms  (+- {50 * s_:.0f} ms)")
            else:
                print(f"{n:<20s} x{f:.4f}  (+- {100 * s_:.1f} %)")
        print(f"{'increment':<12s} {'slip':>9s} {'model':>9s} {'error':>8s}")
        for k, v in ts.residuals.items():  # track order
            unit = "s" if k.startswith("et_") else "mph"
            meas = run.timeslip[k]
            print(f"  {k:<12s} {meas:9.3f} {meas + v:9.3f} {100 * rel[k]:7.2f} % {unit}")
        for w in ts.warnings:
            print(f"warning: {w}")
    if not ts.success:
        raise SolverError(f"the timeslip fit did not converge ({ts.status})")
    if args.out:
        from model.params import write_toml

        write_toml(ts.params.car, args.out, f"Fitted by `tuner fit` to the timeslip {run.name}.")
    return 0


def run(args: argparse.Namespace) -> int:
    from ..identify.fit import fit, parse_groups
    from ..output import check_folder, check_writable

    if args.out:
        check_writable(args.out, (".toml",), "fitted cars")
    if args.report:
        check_folder(args.report)
    runs = load_runs(args.runs, args.channel_map)
    notes = _apply_files(runs, args)
    slips = [r for r in runs if getattr(r, "timeslip", None) and len(r.data) == 0]
    if slips and len(slips) == len(runs):
        return _timeslip(args, runs)
    if slips:
        raise UserError(f"{slips[0].name} is a timeslip and the other runs are logs: fit logs "
                        f"together, or one timeslip on its own (a joint fit of both is not "
                        f"supported)")
    groups = parse_groups(args.free or "clutch_mu,aero")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: expected 1 or more processes")
    window = _window(args.window)
    sigma = _sigma(args.sigma)
    log = (lambda s: print(s, file=sys.stderr)) if args.json else print
    try:
        with interrupt.interruptible():  # Ctrl-C stops IPOPT and CVODES: exit 130, no files
            res = fit(runs, groups, car=args.car, window=window, sigma=sigma,
                      intervals_per_s=args.intervals_per_s, degree=args.degree,
                      hessian=args.hessian, max_rate_hz=args.max_rate_hz,
                      max_iter=args.max_iter, multiplier_step_s=args.multiplier_step or None,
                      skip_start_s=max(0.0, args.skip_start), workers=args.workers,
                      first=args.first, log=log)
    except RuntimeError as exc:  # CasADi / IPOPT internal failure
        raise SolverError(f"the solver failed: {str(exc).splitlines()[-1]}") from None
    if args.json:
        print(json.dumps(res.to_json(), default=float))
    else:
        from ..identify.report import summary_text

        print(res.table().to_string(index=False, float_format=lambda v: f"{v:.5g}"))
        print(summary_text(res, units_of(args)))
    for n in notes:
        print(f"note: {n}", file=sys.stderr if args.json else sys.stdout)
    res.require_success()  # a failed fit writes nothing: no car, no report
    if args.report:
        from ..identify.report import write_report

        write_report(res, args.report)
    if args.out:
        res.write_car(args.out, groups=",".join(groups))
        setups = res.write_setups(args.out, groups=",".join(groups))
        from ..identify import posterior

        try:  # the car's uncertainty beside it (no car parameter free: none)
            post = str(posterior.write(res, args.out))
        except UserError as exc:  # never leave an earlier fit's posterior beside this car
            posterior.path_for(args.out).unlink(missing_ok=True)
            post = f"none ({exc})"
        if not args.json:
            print(f"fitted car written to {args.out}; its posterior: {post}; fitted setups: "
                  + ", ".join(str(s_) for s_ in setups))
    return 0


def _apply_files(runs: list, args: argparse.Namespace) -> list[str]:
    """--setup and --track for every run; for runs that still have none, one line each
    saying which defaults the fit uses."""
    from model.params.io import read_toml, resolve

    setup = read_toml(resolve("setup", args.setup)) if args.setup else None
    track = read_toml(resolve("track", args.track)) if args.track else None
    car = read_toml(resolve("car", args.car or "lex_joon_top_fuel"))
    notes = []
    for r in runs:
        if setup is not None:
            r.setup = setup
        if track is not None:
            r.track = track
        missing = [k for k in ("setup", "track") if getattr(r, k, None) is None]
        if missing and not getattr(r, "timeslip", None):
            what = {"setup": f"the car's setup ({car.get('name', 'car')} default)",
                    "track": "the santa_pod standard day"}
            notes.append(f"{r.name}: no {' and no '.join(missing)} in its sidecar or on the "
                         f"command line: fitted with " + " and ".join(what[k] for k in missing))
    return notes
