"""Identification: the product's fit against the peer a competent engineer would write with the
same tools, single shooting.

Peer: Levenberg-Marquardt on the simulated residuals of the same smooth model (CVODES,
tolerance 1e-8), with the same forward-sensitivity Jacobians the product uses (compiled,
refreshed at every step: ``tuner.identify.shooting`` without its tables-as-levels stage), the
same residuals (weighted data, priors, smoothness), bounds and scaled parameters z, and the
same start z = 0 on a problem built afresh from the product's own prior (the car file, or
where its simulation smokes the tyres the car with its friction table levelled first, which
is the product's time, not the peer's). Costs are on one yardstick: the simulated residuals.

By default the run is a bundled reference run (SYNTHETIC: the switched model plus effects the
smooth model lacks, datasets/README.md), fitted as the reference fits are: clutch friction
table, aero, timers, engine multiplier (nodes every 0.5 s) and sensor lag, the first 0.05 s
after the hit skipped. ``--synthetic SEED`` fits instead a run simulated by the smooth model
itself from a perturbed car (no model error). ``--joint`` fits the six bundled runs at once
(the car shared, each run its own timers): the product (the runs simulated in one worker
process per core), the product in one process, and the peer (one process).

    python benchmarks/identify.py                 # ref01
    python benchmarks/identify.py --run all       # every bundled reference run
    python benchmarks/identify.py --joint         # the six bundled runs jointly
    python benchmarks/identify.py --joint --groups clutch_mu,aero
    python benchmarks/identify.py --synthetic 2   # a smooth-model run, noise seed 2
    python benchmarks/identify.py --coverage 5    # also: 95 % interval coverage over 5 seeds
    python benchmarks/identify.py --hessians      # also: Gauss-Newton against exact Hessian
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# one BLAS thread, set before numpy and CasADi load theirs, as `tuner fit` and every batch
# worker have it (tuner/cli.py), unless the environment says otherwise: multithreaded BLAS
# rounds differently, and a fit near a basin boundary can then end elsewhere (campaign run
# camp11, benchmarks/identify_campaign.py)
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import model  # noqa: E402
from tuner.identify import fit as fit_mod  # noqa: E402
from tuner.identify import problem as pb  # noqa: E402
from tuner.identify import shooting  # noqa: E402
from tuner.identify.fit import fit  # noqa: E402
from tuner.identify.synthetic import perturbed_truth, synthetic_run, true_values  # noqa: E402
from tuner.memory import keep_freed_memory  # noqa: E402
from tuner.runs import load_run  # noqa: E402

GROUPS = "clutch_mu,aero,timers,finger_weights,engine_multiplier"  # the synthetic case
REF_GROUPS = "clutch_mu,aero,timers,engine_multiplier,sensor_lag"  # the reference fits
REF_FIT = {"multiplier_step_s": 0.5, "skip_start_s": 0.05}
RUNS = Path(__file__).resolve().parents[1] / "datasets" / "runs"


def peer(res, groups: str) -> dict:
    """The peer from the product's prior: a fresh problem over the same data and priors,
    LM with sensitivity Jacobians from z = 0, every run in this process."""
    t0 = time.perf_counter()
    old = res.problem
    prob = pb.build([rn.data for rn in old.runs], fit_mod.parse_groups(groups))
    sharp = pb.sharpness_vector(model.Sharpness())
    sh = shooting.shoot(prob, np.zeros(prob.n_z), sharp, max_iter=60, coarse_first=False)
    return {"s": time.perf_counter() - t0, "cost": float(sh.cost), "converged": sh.converged,
            "steps": sh.iterations, "message": sh.message}


def synthetic_case(seed: int):
    """(run, groups, fit options, truth) of the smooth-model case."""
    truth = perturbed_truth()
    run = synthetic_run(truth, noise_seed=seed, name=f"bench_seed{seed}")
    run.setup = model.ParameterSet.load().setup  # the fit starts from the default tune-up
    return run, GROUPS, {}, truth


def benchmark(runs, groups: str, fit_opts: dict, truth=None, one_process: bool = False
              ) -> dict:
    """Fit ``runs`` (one, or several jointly) by the product and by the peer; print and return
    the figures."""
    name = runs[0].name if len(runs) == 1 else f"{len(runs)} runs jointly"
    print(f"--- {name}")
    t0 = time.perf_counter()
    res = fit(runs, groups, log=print, **fit_opts)
    ours_s = time.perf_counter() - t0
    if not res.success:
        raise SystemExit(f"{name}: our fit did not converge ({res.status})")
    out = {"run": name, "n_free": res.problem.n_z, "ours_s": ours_s, "ours_cost": res.cost,
           "method": res.method}
    if one_process:
        t0 = time.perf_counter()
        one = fit(runs, groups, log=None, workers=1, **fit_opts)
        out.update(one_s=time.perf_counter() - t0, one_cost=one.cost)
    pr = peer(res, groups)
    same = pr["converged"] and abs(pr["cost"] - res.cost) <= 0.01 * max(pr["cost"], res.cost)
    out.update(peer_s=pr["s"], peer_cost=pr["cost"], peer_converged=pr["converged"],
               same_cost=same, ratio=pr["s"] / ours_s)
    if truth is not None:
        tv = true_values(res, truth, model.ParameterSet.load())
        lo, hi = res.interval95()
        out["coverage"] = float(np.mean((lo <= tv) & (tv <= hi)))
    print(f"product: {ours_s:7.2f} s  cost {res.cost:10.4f}  ({res.method}; "
          + ", ".join(f"{k} {v:.2f}" for k, v in res.timing.items()) + ")")
    if one_process:
        print(f"product, one process: {out['one_s']:7.2f} s  cost {out['one_cost']:10.4f}")
    print(f"peer (sensitivity LM): {pr['s']:7.2f} s  cost {pr['cost']:10.4f}  "
          f"({pr['steps']} steps, {pr['message']})")
    print(f"ratio (peer / product): {pr['s'] / ours_s:.2f}x"
          + ("" if same else "  (not the same cost: the ratio is not a like-for-like time)"))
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
    ap.add_argument("--joint", action="store_true", help="the six bundled runs jointly")
    ap.add_argument("--groups", default=REF_GROUPS, help=f"free groups (default {REF_GROUPS})")
    ap.add_argument("--synthetic", type=int, metavar="SEED",
                    help="fit a smooth-model run with this noise seed instead")
    ap.add_argument("--coverage", type=int, default=0, metavar="N")
    ap.add_argument("--hessians", action="store_true", help="also compare the IPOPT Hessians")
    a = ap.parse_args()
    keep_freed_memory()  # as `tuner fit` and the batch workers do (tuner/memory.py)
    rows = []
    files = sorted(p for p in RUNS.iterdir() if p.suffix in (".csv", ".parquet")
                   and (a.joint or a.run == "all" or p.name.startswith(a.run)))
    if a.synthetic is not None:
        run, groups, opts, truth = synthetic_case(a.synthetic)
        rows.append(benchmark([run], groups, opts, truth))
    elif a.joint:
        rows.append(benchmark([load_run(p) for p in files], a.groups, REF_FIT,
                              one_process=True))
    else:
        if not files:
            raise SystemExit(f"no bundled run matches {a.run!r}")
        for path in files:
            rows.append(benchmark([load_run(path)], a.groups, REF_FIT))
    df = pd.DataFrame(rows)
    print()
    fmt = {"ours_s": "{:.2f}", "peer_s": "{:.2f}", "ratio": "{:.2f}", "ours_cost": "{:.3f}",
           "peer_cost": "{:.3f}"}
    print(df[["run", "n_free", *fmt, "same_cost"]].to_string(
        index=False, formatters={k: v.format for k, v in fmt.items()}))
    same = df[df.same_cost]
    if len(same):
        print(f"median ratio where both reach the same cost: {same.ratio.median():.2f}x "
              f"({len(same)} of {len(df)})")
    print(f"peer converged on {int(df.peer_converged.sum())} of {len(df)}")
    if a.hessians:
        compare_hessians(a.synthetic or 1)
    if a.coverage:
        coverage(a.coverage)


if __name__ == "__main__":
    main()
