"""Identification: direct collocation (ours) against the peer baseline, single shooting.

Baseline: scipy ``least_squares`` (trust region) around a CVODES simulation of the same smooth
model, with a finite-difference Jacobian, on the same residuals (weighted data, priors,
smoothness) and the same scaled parameters z. Both start from z = 0: the car file, or where
its simulation smokes the tyres on the run's setup (ref03, ref05) the car with its friction
table levelled first (tuner.identify.start, part of our time, not the peer's). Costs are
compared on one yardstick: the baseline's residuals (CVODES, tolerance 1e-8) at each method's
fitted z.

By default the run is a bundled reference run (SYNTHETIC: the switched model plus effects the
smooth model lacks, datasets/README.md), fitted as the reference fits are: clutch friction
table, aero, timers, engine multiplier (nodes every 0.5 s) and sensor lag, 49 free
parameters, the first 0.05 s after the hit skipped. ``--synthetic SEED`` fits instead a
run simulated by the smooth model itself from a perturbed car (no model error), 41 free
parameters.

    python benchmarks/identify.py                 # ref01
    python benchmarks/identify.py --run all       # every bundled reference run
    python benchmarks/identify.py --synthetic 2   # a smooth-model run, noise seed 2
    python benchmarks/identify.py --coverage 5    # also: 95 % interval coverage over 5 seeds
    python benchmarks/identify.py --hessians      # also: Gauss-Newton against exact Hessian
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import model  # noqa: E402
from tuner.identify import problem as pb  # noqa: E402
from tuner.identify.fit import fit  # noqa: E402
from tuner.identify.synthetic import perturbed_truth, synthetic_run, true_values  # noqa: E402
from tuner.runs import load_run  # noqa: E402

GROUPS = "clutch_mu,aero,timers,finger_weights,engine_multiplier"  # the synthetic case
REF_GROUPS = "clutch_mu,aero,timers,engine_multiplier,sensor_lag"  # the reference fits
REF_FIT = {"multiplier_step_s": 0.5, "skip_start_s": 0.05}
RUNS = Path(__file__).resolve().parents[1] / "datasets" / "runs"


def scaled_integrator(rn, grid: np.ndarray) -> ca.Function:
    """CVODES on the states divided by the collocation's state scales (so that one absolute
    tolerance suits the cannon volume, 1e-5 m3, and the clutch work, 1e7 J alike)."""
    m, S = rn.m, ca.DM(rn.x_scale)
    xs = ca.SX.sym("xs", m.nx)
    p = ca.SX.sym("p", len(rn.p_base))
    t = ca.SX.sym("t")
    dae = {"x": xs, "p": p, "t": t, "ode": m.f(xs * S, p, t) / S}
    return ca.integrator("shoot", "cvodes", dae, 0.0, list(grid),
                         {"reltol": 1e-8, "abstol": 1e-9, "max_num_steps": 200000})


def shooting_residuals(prob: pb.Problem):
    """r(z) of the single-shooting baseline for a one-run problem (same rows as ours)."""
    rn = prob.runs[0]
    d = rn.data
    integ = scaled_integrator(rn, d.t_s)
    sharp = pb.sharpness_vector(model.Sharpness())
    rows = [rn.m.outputs.index(c) for c in d.channels]
    ymap = rn.m.y.map(len(d.t_s))
    sd = np.array([f.prior_sd for f in prob.free])
    S = prob.smooth_rows.toarray()

    def r(z: np.ndarray) -> np.ndarray:
        p = prob.p_of(z, 0, sharp)
        try:
            x0 = np.asarray(rn.m.x0(p)).ravel() / rn.x_scale
            xs = np.asarray(integ(x0=x0, p=p)["xf"]) * rn.x_scale[:, None]
        except RuntimeError:
            return np.full(prob.n_data + len(z) + S.shape[0], 1e3)
        y = np.asarray(ymap(xs, ca.repmat(ca.DM(p), 1, len(d.t_s)), ca.DM(d.t_s).T))[rows]
        data = (y.ravel(order="F")[rn.obs_idx] - rn.ymeas) / rn.sig_vec
        return np.concatenate([data, z / sd, S @ z])

    return r


def synthetic_case(seed: int):
    """(run, groups, fit options, truth) of the smooth-model case."""
    truth = perturbed_truth()
    run = synthetic_run(truth, noise_seed=seed, name=f"bench_seed{seed}")
    run.setup = model.ParameterSet.load().setup  # the fit starts from the default tune-up
    return run, GROUPS, {}, truth


def benchmark(run, groups: str, fit_opts: dict, truth=None) -> dict:
    """Fit ``run`` both ways; print and return the figures."""
    print(f"--- {run.name}")
    t0 = time.perf_counter()
    res = fit([run], groups, log=print, **fit_opts)
    ours_s = time.perf_counter() - t0
    if not res.success:
        raise SystemExit(f"{run.name}: our fit did not converge ({res.status})")
    prob = res.problem
    r = shooting_residuals(prob)
    lb = np.array([f.lo for f in prob.free])
    ub = np.array([f.hi for f in prob.free])
    t0 = time.perf_counter()
    ss = least_squares(r, np.zeros(prob.n_z), jac="2-point", method="trf", bounds=(lb, ub),
                       x_scale=np.array([f.prior_sd for f in prob.free]), diff_step=1e-3,
                       max_nfev=100, verbose=0)
    base_s = time.perf_counter() - t0
    cost_ours = 0.5 * float(np.sum(r(res.z) ** 2))
    cost_base = 0.5 * float(np.sum(r(ss.x) ** 2))
    out = {"run": run.name, "n_free": prob.n_z, "ours_s": ours_s, "ours_cost": cost_ours,
           "ours_cost_collocation": res.cost_collocation, "ours_iterations": res.iterations,
           "base_s": base_s, "base_cost": cost_base, "base_nfev": int(ss.nfev),
           "base_status": ss.message, "speedup": base_s / ours_s,
           "cost_ratio": cost_ours / cost_base}
    if truth is not None:
        tv = true_values(res, truth, model.ParameterSet.load())
        lo, hi = res.interval95()
        out["coverage"] = float(np.mean((lo <= tv) & (tv <= hi)))
    print(f"direct collocation (ours): {ours_s:7.2f} s  cost {cost_ours:10.4f} "
          f"(collocation optimum {res.cost_collocation:.4f}), {res.iterations} IPOPT "
          f"iterations, {prob.n_z} free parameters; "
          + ", ".join(f"{k} {v:.2f}" for k, v in res.timing.items()))
    print(f"single shooting (peer):    {base_s:7.2f} s  cost {cost_base:10.4f}, "
          f"{ss.nfev} residual evaluations + FD Jacobians ({ss.message})")
    print(f"ratio (peer / ours): {base_s / ours_s:.1f}x faster end to end (ours includes the "
          f"polish and the covariance); cost ours/peer {cost_ours / cost_base:.5f}")
    return out


def coverage(seeds: int) -> None:
    truth = perturbed_truth()
    prior = model.ParameterSet.load()
    hits, total, errs = 0, 0, []
    for s in range(1, seeds + 1):
        run = synthetic_run(truth, noise_seed=100 + s, name=f"cov{s}")
        run.setup = prior.setup
        res = fit([run], GROUPS, log=None)
        tv = true_values(res, truth, prior)
        lo, hi = res.interval95()
        inside = (lo <= tv) & (tv <= hi)
        hits += int(inside.sum())
        total += len(tv)
        errs.append(np.abs(res.values / tv - 1.0))
        print(f"seed {100 + s}: {res.status}, {inside.sum()}/{len(tv)} inside the 95 % "
              f"interval, {res.wall_s:.1f} s")
    print(f"coverage over {seeds} seeds: {hits}/{total} = {hits / total:.1%}")


def compare_hessians(seed: int = 1) -> None:
    """Gauss-Newton, exact, and Gauss-Newton then exact on the same noisy and noise-free run."""
    truth = perturbed_truth()
    prior = model.ParameterSet.load()
    for noise in (None, seed):
        run = synthetic_run(truth, noise_seed=noise, name="hess")
        run.setup = prior.setup
        for hess in ("gauss-newton", "exact", "gn-exact"):
            res = fit([run], GROUPS, hessian=hess, max_iter=150, log=None,
                      with_covariance=False)
            print(f"{'noisy' if noise else 'noise-free':>10s} {hess:<12s} {res.status:<28s} "
                  f"{res.iterations:4d} it  cost {res.cost:10.4f}  "
                  f"solve {res.timing['solve_s']:6.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="ref01",
                    help="a bundled reference run (name prefix, e.g. ref04) or 'all'")
    ap.add_argument("--synthetic", type=int, metavar="SEED",
                    help="fit a smooth-model run with this noise seed instead")
    ap.add_argument("--coverage", type=int, default=0, metavar="N")
    ap.add_argument("--hessians", action="store_true", help="also compare the IPOPT Hessians")
    a = ap.parse_args()
    rows = []
    if a.synthetic is not None:
        rows.append(benchmark(*synthetic_case(a.synthetic)))
    else:
        files = sorted(p for p in RUNS.iterdir() if p.suffix in (".csv", ".parquet")
                       and (a.run == "all" or p.name.startswith(a.run)))
        if not files:
            raise SystemExit(f"no bundled run matches {a.run!r}")
        for path in files:
            rows.append(benchmark(load_run(path), REF_GROUPS, REF_FIT))
    df = pd.DataFrame(rows)
    print()
    fmt = {"ours_s": "{:.2f}", "base_s": "{:.2f}", "speedup": "{:.1f}", "ours_cost": "{:.3f}",
           "base_cost": "{:.3f}", "cost_ratio": "{:.5f}"}
    print(df[["run", "n_free", *fmt]].to_string(
        index=False, formatters={k: v.format for k, v in fmt.items()}))
    ok = (df.ours_s <= 60.0) & (df.speedup >= 10.0) & (df.cost_ratio <= 1.0)
    print(f"target (ours <= 60 s, >= 10x faster, cost <= peer's): met on {int(ok.sum())} of "
          f"{len(df)}")
    if a.hessians:
        compare_hessians(a.synthetic or 1)
    if a.coverage:
        coverage(a.coverage)


if __name__ == "__main__":
    main()
