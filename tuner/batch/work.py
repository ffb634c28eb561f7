"""One batch fit, as a worker process runs it: load the runs from their files, fit, write
the fitted car and setups into a private folder, and return everything as plain data (the
client writes the results). Tasks carry only file paths and options: every CasADi function
and IPOPT solver is built inside the worker process that uses it and is never pickled."""

from __future__ import annotations

import os
import socket
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from ..memory import keep_freed_memory

FT_M = 0.3048
MARKS_FT = (60, 330, 660, 1000, 1320)


def _fit_kwargs(opts: dict) -> dict:
    kw: dict = {}
    for k in ("hessian", "intervals_per_s", "degree", "max_rate_hz", "max_iter"):
        if k in opts:
            kw[k] = opts[k]
    if "window" in opts:
        kw["window"] = tuple(float(x) for x in opts["window"])
    if "sigma" in opts:
        kw["sigma"] = {k: float(v) for k, v in opts["sigma"].items()}
    kw["skip_start_s"] = float(opts.get("skip_start", 0.05))
    step = float(opts.get("multiplier_step", 0.5))
    kw["multiplier_step_s"] = step or None
    kw["with_covariance"] = bool(opts.get("covariance", True))
    return kw


def load(paths, opts: dict) -> list:
    """The runs with the job's setup and track files applied."""
    from model.params.io import read_toml, resolve

    from ..errors import UserError
    from ..runs.load import load_runs

    for p in paths:
        if not Path(p).is_file():
            raise UserError(f"{p}: no such run file on the worker's machine "
                            f"{socket.gethostname()} (workers read the runs at the same paths "
                            f"as the client: a shared folder)")
    runs = load_runs(list(paths), opts.get("channel_map"))
    setup = read_toml(resolve("setup", opts["setup"])) if "setup" in opts else None
    track = read_toml(resolve("track", opts["track"])) if "track" in opts else None
    for r in runs:
        r.setup = setup if setup is not None else r.setup
        r.track = track if track is not None else r.track
    return runs


def log_increments_s(run) -> dict[str, float]:
    """Times from the hit to each distance mark, from the logged vehicle (front wheel) speed
    integrated over time; NaN beyond the log."""
    d = run.data[["time_s", "vehicle_speed_m_s"]].dropna()
    t, v = d["time_s"].to_numpy(), d["vehicle_speed_m_s"].to_numpy()
    t, v = np.concatenate([[0.0], t[t > 0]]), np.concatenate([[0.0], v[t > 0]])
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return {f"{m}ft": float(np.interp(m * FT_M, s, t)) if s[-1] >= m * FT_M else float("nan")
            for m in MARKS_FT}


def predict(car_ps, run, opts: dict) -> dict:
    """The left-out run predicted by the fitted car with that run's own setup and track (one
    simulation to the end of the log): per-channel RMS (SI and in sigmas) and each distance
    mark's time, predicted minus log."""
    from model.metrics import crossing_time

    from ..identify.validation import validate_with_run

    sigma = {k: float(v) for k, v in opts.get("sigma", {}).items()} or None
    window = tuple(opts["window"]) if "window" in opts else None
    table, sim = validate_with_run(car_ps, run, window, sigma,
                                   t_end_s=float(run.data["time_s"].iloc[-1]))
    out: dict = {}
    for row in table.itertuples():
        out[f"pred_rms__{row.channel}"] = row.rms
        out[f"pred_rms_sigma__{row.channel}"] = row.rms_sigma
    for k, v in log_increments_s(run).items():
        p = crossing_time(sim.data, int(k.removesuffix("ft")) * FT_M)
        out[f"log_{k}_s"] = v
        out[f"pred_{k}_s"] = p
        out[f"pred_minus_log_{k}_s"] = p - v
    return out


def run_task(task: dict, free: list[str], opts: dict) -> dict:
    """Fit one task; never raises for a fit that fails (status "failed" and the reason)."""
    keep_freed_memory()  # in the worker process (tuner/memory.py)
    t0 = time.perf_counter()
    out = {"id": task["id"], "mode": task["mode"], "status": "failed", "reason": "",
           "worker": f"{socket.gethostname()}:{os.getpid()}", "files": {}, "row": {},
           "result": {}}
    try:
        out.update(_fit_task(task, free, opts))
    except Exception as exc:  # a fit's failure is a result of the batch, not its end
        from ..errors import UserError

        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if not isinstance(exc, UserError | RuntimeError):
            msg = f"{type(exc).__name__}: {msg} ({traceback.extract_tb(exc.__traceback__)[-1]})"
        out["reason"] = msg
    out["wall_s"] = time.perf_counter() - t0
    return out


def _fit_task(task: dict, free: list[str], opts: dict) -> dict:
    from ..identify.fit import fit

    runs = load(task["fit_runs"], opts)
    res = fit(runs, free, car=opts.get("car"), log=None, **_fit_kwargs(opts))
    row: dict = {"cost": float(res.cost), "method": res.method, "iterations": res.iterations,
                 "fit_status": res.status}
    for c, v in res.rms().items():
        row[f"rms__{c}"] = v
        sig = res.runs[0].sigma.get(c)
        row[f"rms_sigma__{c}"] = v / sig if sig else float("nan")
    for n, v, e in zip(res.names, res.values, res.stderr, strict=True):
        row[f"param__{n}"] = float(v)
        row[f"stderr__{n}"] = float(e)
    result = res.to_json()
    if not res.success:
        reason = res.status
        try:
            res.require_success()
        except Exception as exc:
            reason = str(exc)
        return {"status": "failed", "reason": reason, "row": row, "result": result}
    files: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="tuner-batch-") as tmp:
        car_path = Path(tmp) / "car.toml"
        res.write_car(car_path, groups=",".join(free))
        for p in [car_path, *res.write_setups(car_path, groups=",".join(free))]:
            files[p.name] = p.read_text(encoding="utf-8")
    if task.get("predict"):
        (left,) = load([task["predict"]], opts)
        row.update(predict(res.runs[0].params, left, opts))
        result["prediction"] = {k: v for k, v in row.items() if k.startswith(("pred", "log_"))}
    return {"status": "ok", "reason": "", "row": row, "result": result, "files": files}
