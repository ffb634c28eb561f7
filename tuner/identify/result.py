"""What a fit returns: fitted values with standard errors, correlations, residual RMS per
channel, solver statistics, warnings; the fitted car file (written only on convergence)."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

import model
from model.params import write_toml
from tuner.errors import SolverError

from . import timers_seen
from .covariance import Covariance, inseparable
from .problem import TIMER_SCALE_S, Problem
from .solve import Solution
from .transcription import outputs_at

DEPARTS_STATUS = "Simulation_Departs"  # converged, but the simulated fitted car departs
MISFIT_SIGMA = 1.5  # a channel RMS above this many sigmas: "misfit" (issue 15, point 3)
_DOC_UNITS = {"_kg": ("_g", 1e3), "_m": ("_mm", 1e3), "_rad_s": ("_rpm", 30.0 / math.pi)}


def assign(docs: dict, layout_name: str, index: int, value_si: float,
           struct: dict | None = None) -> None:
    """Write one entry of ``p`` (SI, by layout name and index) back into car/setup/track docs."""
    kind, *path = layout_name.split(".")
    doc = docs[kind]
    if kind == "track" and path == ["air_density_kg_m3"]:
        doc["air"] = {"density_kg_m3": float(value_si)}
        return
    node = doc
    for part in path[:-1]:
        node = node[part]
    if isinstance(node, list):  # per-finger tables: [[clutch.finger]] key, one per finger
        node[index][path[-1]] = float(value_si)
        return
    key, factor = path[-1], 1.0
    if key not in node:
        for si, (unit, f) in _DOC_UNITS.items():
            if key.endswith(si) and key[: -len(si)] + unit in node:
                key, factor = key[: -len(si)] + unit, f
                break
    cur = node[key]
    v = float(value_si) * factor
    if isinstance(cur, list) and cur and isinstance(cur[0], list):  # a matrix, row-major
        nv = len(cur[0])
        cur[index // nv][index % nv] = v
    elif isinstance(cur, list):
        cur[index] = v
    else:
        node[key] = v


@dataclass
class RunFit:
    """The fitted trajectory of one run and its residuals."""

    name: str
    params: model.ParameterSet  # the fitted car, setup and track of this run
    p: np.ndarray
    fitted: pd.DataFrame  # time_s + all outputs on a fine grid
    at_samples: pd.DataFrame  # time_s + fitted channels at the sample times
    measured: pd.DataFrame  # time_s + measured channels (NaN where no sample)
    rms: dict[str, float]  # residual RMS per channel (SI)
    sigma: dict[str, float]


@dataclass
class FitResult:
    status: str
    success: bool
    names: list[str]
    values: np.ndarray
    stderr: np.ndarray
    prior: np.ndarray
    prior_sd: np.ndarray  # in the unit of values
    units: list[str]
    corr: np.ndarray
    cost: float
    iterations: int
    wall_s: float
    stages: list
    runs: list[RunFit]
    warnings: list[str] = field(default_factory=list)
    z: np.ndarray | None = None
    sd_z: np.ndarray | None = None
    hessian: str = "gn-exact"
    kinds: list[str] = field(default_factory=list)
    cost_collocation: float = float("nan")  # the collocation optimum's own cost
    polished: bool = False  # cost, values and residuals are of the simulated model
    method: str = "collocation"  # which solver produced the result
    launch_fitted: bool | None = None  # None: no launch in the window, False: left out

    @property
    def params(self) -> dict[str, float]:
        return dict(zip(self.names, map(float, self.values), strict=True))

    @property
    def stderrs(self) -> dict[str, float]:
        return dict(zip(self.names, map(float, self.stderr), strict=True))

    def rms(self) -> dict[str, float]:
        """Residual RMS per channel over all runs (SI)."""
        acc: dict[str, list[float]] = {}
        for r in self.runs:
            for c in r.rms:
                res = (r.at_samples[c] - r.measured[c]).to_numpy()
                acc.setdefault(c, []).extend(res[np.isfinite(res)].tolist())
        return {c: float(np.sqrt(np.mean(np.square(v)))) for c, v in acc.items()}

    def table(self) -> pd.DataFrame:
        """Parameter table: prior, fitted, standard error, 95 % interval."""
        df = pd.DataFrame({"parameter": self.names, "unit": self.units, "prior": self.prior,
                           "fitted": self.values, "stderr": self.stderr})
        if self.z is not None:
            lo, hi = self.interval95()
            df["lo95"], df["hi95"] = lo, hi
        return df

    def interval95(self) -> tuple[np.ndarray, np.ndarray]:
        """95 % intervals, computed in the scaled space (log for positive parameters)."""
        z, s = self.z, self.sd_z
        lo, hi = z - 1.96 * s, z + 1.96 * s
        ratio_lo = np.exp(lo - z)
        ratio_hi = np.exp(hi - z)
        lin = np.array([k == "lin" for k in self.kinds])
        out_lo = np.where(lin, self.values - 1.96 * self.stderr, self.values * ratio_lo)
        out_hi = np.where(lin, self.values + 1.96 * self.stderr, self.values * ratio_hi)
        return out_lo, out_hi

    def to_json(self) -> dict:
        return {"status": self.status, "success": self.success, "params": self.params,
                "stderr": self.stderrs, "rms": self.rms(), "cost": self.cost,
                "cost_collocation": self.cost_collocation, "polished": self.polished,
                "method": self.method, "launch_fitted": self.launch_fitted,
                "iterations": self.iterations, "wall_s": self.wall_s,
                "hessian": self.hessian, "warnings": self.warnings,
                "stages": [s.__dict__ for s in self.stages],
                "runs": {r.name: {"rms": r.rms, "sigma": r.sigma} for r in self.runs}}

    def require_success(self) -> None:
        if self.status == DEPARTS_STATUS:  # fit.py puts the reason first in the warnings
            raise SolverError(self.warnings[0].split(": ", 1)[1] + "; no fitted car written")
        if not self.success:
            why = next((w for w in self.warnings if "smokes" in w), "")
            raise SolverError(f"the fit did not converge ({self.status}; IPOPT "
                              f"{self.iterations} iterations); no fitted car written"
                              + (f"; {why}" if why else ""))

    def provenance(self, groups: str = "") -> str:
        """The header of the files a fit writes: when, from what, how well, and each fitted
        value with its standard error."""
        import datetime

        lines = [f"Fitted by `tuner fit` on {datetime.date.today().isoformat()} from "
                 + ", ".join(r.name for r in self.runs) + ".",
                 f"Method: {self.method}; cost {self.cost:.6g}; free groups: "
                 f"{groups or ', '.join(sorted({f.group for f in self.problem.free}))}.",
                 "Residual RMS / sigma: " + ", ".join(
                     f"{c} {v / self.runs[0].sigma[c]:.2f}" for c, v in self.runs[0].rms.items()),
                 "Fitted values (+- standard error):"]
        for n, v, e, u in zip(self.names, self.values, self.stderr, self.units, strict=True):
            lines.append(f"  {n} = {_sig(v)} +- {_sig(e)}{' ' + u if u else ''}")
        lines += [w if len(w) < 200 else w[:197] + "..." for w in self.warnings]
        return "\n".join(lines)

    def write_car(self, path: str | Path, header: str = "", groups: str = "") -> Path:
        """The fitted car TOML (shared parameters) under a new name, with its provenance,
        atomically; only after convergence."""
        self.require_success()
        car = _rounded(copy.deepcopy(self.runs[0].params.car))
        path = Path(path)
        more = f"_and_{len(self.runs) - 1}_more" if len(self.runs) > 1 else ""
        car["name"] = f"{car.get('name', 'car')}_fit_{self.runs[0].name}{more}"
        write_toml(car, path, header or self.provenance(groups))
        return path

    def write_setups(self, car_path: str | Path, groups: str = "") -> list[Path]:
        """Per run, the fitted setup (timers, counterweights as fitted) as a setup TOML beside
        the car file (``<car>.<run>.setup.toml``); it loads with ``tuner simulate --setup``."""
        self.require_success()
        car_path = Path(car_path)
        out = []
        for r in self.runs:
            setup = _rounded(copy.deepcopy(r.params.setup))
            setup["name"] = f"{r.name}_fitted"
            p = car_path.with_name(f"{car_path.stem}.{r.name}.setup.toml")
            write_toml(setup, p, f"Setup of {r.name} as fitted with the car "
                                 f"{car_path.name}.\n" + self.provenance(groups))
            out.append(p)
        return out


def _sig(v: float, digits: int = 6) -> str:
    return f"{float(v):.{digits}g}"


def _rounded(doc):
    """Every float to 6 significant digits (a fit's precision, not a float's)."""
    if isinstance(doc, dict):
        return {k: _rounded(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_rounded(v) for v in doc]
    if isinstance(doc, float):
        return float(_sig(doc))
    return doc


def _fine_outputs(rn, w: np.ndarray, p: np.ndarray, rate_hz: float = 200.0) -> pd.DataFrame:
    mesh = rn.mesh
    X = w[rn.w_slice].reshape((rn.m.nx, mesh.n_points), order="F")
    t = np.linspace(mesh.t0_s, mesh.t1_s, int(round((mesh.t1_s - mesh.t0_s) * rate_hz)) + 1)
    xs = (X @ mesh.sample_matrix(t).toarray()) * rn.x_scale[:, None]
    ys = outputs_at(rn.m, xs, p, t)
    df = pd.DataFrame(ys.T, columns=list(rn.m.outputs))
    df.insert(0, "time_s", t)
    return df


def _timer_flows(prob: Problem, names: list[str], values: np.ndarray, runs: list
                 ) -> np.ndarray:
    """Per parameter, the flow its timer's jet opens at in the fitted run (NaN off the
    timers): ``timers_seen.jet_flows`` at the fitted time and cannon pressure."""
    flow = np.full(len(names), np.nan)
    by_name = {rn.data.name: (rn, r) for rn, r in zip(prob.runs, runs, strict=True)}
    for i, n in enumerate(names):
        m = timers_seen.TIMER_NAME.match(n)
        if not m or not by_name:
            continue
        rn, r = by_name.get(m["run"]) or next(iter(by_name.values()))
        k = int(m["k"]) - 1
        jets = rn.data.ps.setup["timers"]["jet_diameter_mm"]
        if k < len(jets):
            flow[i] = timers_seen.jet_flows([values[i]], [jets[k] * 1e-3],
                                            r.fitted["time_s"].to_numpy(),
                                            r.fitted["cannon_pressure_true_Pa"].to_numpy())[0]
    return flow


def misfit_warnings(runs: list) -> list[str]:
    """One warning per run and channel whose residual RMS is above ``MISFIT_SIGMA`` times its
    noise sigma (issue 15: the model misses something there, and the values fitted to that
    channel, with their intervals, are to be read with care)."""
    out = []
    for r in runs:
        bad = [(c, v / r.sigma[c]) for c, v in r.rms.items()
               if r.sigma.get(c, 0) > 0 and v / r.sigma[c] > MISFIT_SIGMA]
        if bad:
            out.append(f"misfit on {r.name}: " + ", ".join(
                f"{c} at {x:.2f}x its sigma" for c, x in bad)
                + f" (above {MISFIT_SIGMA:g}x the model misses something the log shows: read "
                  f"the values {'that channel sets' if len(bad) == 1 else 'those channels set'}"
                  f", and their intervals, with care)")
    return out


def make_result(prob: Problem, sol: Solution, cov: Covariance | None, wall_s: float,
                hessian: str) -> FitResult:
    z = sol.w[: prob.n_z]
    prior = prob.prior_values()
    values = np.array([f.value(zz, p0) for f, zz, p0 in zip(prob.free, z, prior, strict=True)])
    prior_vals = np.array([f.value(0.0, p0) for f, p0 in zip(prob.free, prior, strict=True)])
    prior_sd = np.array([f.stderr(0.0, f.prior_sd, p0) for f, p0 in
                         zip(prob.free, prior, strict=True)])
    runs = []
    for r, rn in enumerate(prob.runs):
        p = prob.p_of(z, r, sol.sharp)
        p_docs = prob.p_of(z, r)
        docs = copy.deepcopy(rn.data.ps.to_docs())
        for f in prob.free:
            if f.run is not None and f.run != rn.data.name:
                continue
            for lname, i in f.targets:
                assign(docs, lname, i, p_docs[rn.lay.offsets()[lname].start + i])
        try:
            ps_fit = model.ParameterSet.from_docs(docs["car"], docs["setup"], docs["track"])
        except model.ModelInputError:
            ps_fit = rn.data.ps
        d = rn.data
        if sol.polish is not None:  # the simulated states themselves
            xs = sol.polish.sample_states[r] * rn.x_scale[:, None]
        else:  # the collocation polynomials at the sample times
            X = sol.w[rn.w_slice].reshape((rn.m.nx, rn.mesh.n_points), order="F")
            xs = (X @ rn.mesh.sample_matrix(d.t_s).toarray()) * rn.x_scale[:, None]
        ys = outputs_at(rn.m, xs, p, prob.model_times(z, r))  # (the log's clock: time_s)
        rows = [rn.m.outputs.index(c) for c in d.channels]
        at = pd.DataFrame(ys[rows].T, columns=d.channels)
        at.insert(0, "time_s", d.t_s)
        meas = pd.DataFrame(d.y.T, columns=d.channels)
        meas.insert(0, "time_s", d.t_s)
        rms = {}
        for c in d.channels:
            res = (at[c] - meas[c]).to_numpy()
            rms[c] = float(np.sqrt(np.nanmean(res**2)))
        runs.append(RunFit(d.name, ps_fit, p, _fine_outputs(rn, sol.w, p), at, meas, rms,
                           dict(zip(d.channels, map(float, d.sigma), strict=True))))
    warnings = misfit_warnings(runs)
    names = [f.name for f in prob.free]
    prior_sd_z = np.array([f.prior_sd for f in prob.free])
    if cov is not None:
        rel = {r.name: timers_seen.release_times_s(r.fitted["time_s"],
                                                   r.fitted["fingers_free"]) for r in runs}
        rel[None] = next(iter(rel.values()), [])
        flow = _timer_flows(prob, names, values, runs)
        gs = timers_seen.groups(names, values, cov.cov_z * TIMER_SCALE_S**2, rel, flow)
        wide = timers_seen.widen_unseen(cov.cov_z, gs, prior_sd_z)
        if wide is not cov.cov_z:
            cov = Covariance(wide, cov.info_data, cov.J_z, cov.channels)
    sd_z = cov.sd_z if cov is not None else np.full(prob.n_z, np.nan)
    stderr = np.array([f.stderr(zz, s, p0) for f, zz, s, p0 in
                       zip(prob.free, z, sd_z, prior, strict=True)])
    corr = cov.corr if cov is not None else np.full((prob.n_z, prob.n_z), np.nan)
    if cov is not None:
        weak, sing, pairs = inseparable(cov, names, prior_sd_z)
        if sing:
            warnings.append("the data cannot separate (near-singular directions): "
                            + ", ".join(sing))
        if weak:
            warnings.append("set mostly by the prior, not the data: " + ", ".join(weak))
        if pairs:
            warnings.append("strongly correlated (|r| > 0.95): "
                            + "; ".join(f"{a} ~ {b}" for a, b in pairs[:10]))
        cov_s = cov.cov_z * TIMER_SCALE_S**2  # seconds^2 on the timers' rows (lin, 0.1 s/z)
        warnings += timers_seen.sentences(timers_seen.groups(names, values, cov_s, rel, flow))
    if not sol.success:
        warnings.insert(0, f"NOT CONVERGED: {sol.status}")
    return FitResult(sol.status, sol.success, [f.name for f in prob.free], values, stderr,
                     prior_vals, prior_sd, [f.unit for f in prob.free], corr, sol.cost,
                     sol.iterations, wall_s, sol.stages, runs, warnings, z, sd_z, hessian,
                     [f.kind for f in prob.free], sol.cost_collocation, sol.polish is not None)
