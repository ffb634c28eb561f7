"""Identification on a campaign of unseen runs: the product against the sensitivity-shooting
peer, on SYNTHETIC runs made by ``datasets/campaign.py`` (switched model, random true cars,
setups and days, the crew's sheet with its errors in the sidecar).

For every run both methods start from the same prior (the car file and the sheet) with the
same residuals, priors and bounds:

- product: ``tuner.identify.fit.fit`` (single shooting over growing windows, kept when it
  ends at the noise the log itself shows; else growing windows of Radau collocation, polish
  on the simulated model, single shooting when the collocation fails);
- peer: what a competent user would write with the same tools: Levenberg-Marquardt on the
  simulated residuals from the prior, the same forward-sensitivity Jacobians, refreshed at
  every step, and the same stopping rules (``tuner.identify.shooting`` without the
  tables-as-levels stage).

Reported per method: convergence rate, noise-floor rate (every channel's RMS at most 1.3x the
injected noise), 95 % interval coverage of the scored parameters (the fuel tune's nodes are
not scored: the truth's tune has nodes between the fit's), median |z|, worst timer error,
worst error of what the log can show of the timers (the flow-weighted mean of each group
of timers fired between the same two true finger release events, fingers within 20 ms one
event as in the fit's own warnings, the true run's flows: ``tuner/identify/timers_seen.py``),
wall time, and the ratio of wall times
where both reach the same cost (within 1 %).

Beside them, per run, the bound: the worst timer error of the least-change split of the
sheet when each group's flow-weighted mean is known exactly and everything else is too
(``campaign.timer_split_bound_s``; every finger's release on its own). A log cannot tell
which of the timers fired between the same two releases the sheet has wrong, so a run whose
bound is above 10 ms cannot have every timer within 10 ms whatever fits it, short of
guessing.

    .venv/bin/python benchmarks/identify_campaign.py [-n 20] [--seed 2026] [--json]
    # on two cores: two parts, then their summary
    ... --part 0/2 --out a.json & ... --part 1/2 --out b.json; ... --merge a.json b.json
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
import time
from pathlib import Path

# one BLAS thread, set before numpy and CasADi load theirs, as `tuner fit` and every batch
# worker have it (tuner/cli.py), unless the environment says otherwise: multithreaded BLAS
# rounds differently, and a fit near a basin boundary can then end elsewhere (camp11
# diverges at cost 126227 with two threads, and converges at 377.5 with one)
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "datasets"))

import campaign  # noqa: E402
import make_reference_runs as ref  # noqa: E402

import model  # noqa: E402
from tuner.identify import covariance as cov_mod  # noqa: E402
from tuner.identify import polish, problem, shooting, timers_seen  # noqa: E402
from tuner.identify.fit import fit, refine_multiplier, run_params  # noqa: E402
from tuner.memory import keep_freed_memory  # noqa: E402
from tuner.runs import load_run  # noqa: E402

RECIPE = "clutch_mu,aero,timers,finger_weights,engine_multiplier,sensor_lag"
SKIP_S = 0.05
MULT_STEP_S = 0.25  # fuel tune nodes (0.5 s left 1.4-2.5x noise in the accel between them)
_TO_SI = {"rpm": np.pi / 30.0, "mph": 0.44704, "g": 9.80665, "psi": 6894.757293168, "%": 0.01}
INJECTED = {c[1]: c[5] * _TO_SI[c[2]] for c in ref.COLUMNS}


def scored(free) -> bool:
    return free.group != "engine_multiplier"


def score(cr, prior_ps, free, values, stderr, lo, hi, rms, corr, hit_found_s: float = 0.0):
    """``hit_found_s``: the logger time of the hit the loader found (the true hit offset is
    the campaign's true hit against it)."""
    tv = np.array([cr.hit_logger_time_s - hit_found_s if f.is_hit
                   else campaign.true_value(cr, prior_ps, f) for f in free])
    keep = np.array([scored(f) for f in free])
    inside = (lo <= tv) & (tv <= hi)
    z = (values - tv) / np.where(stderr > 0, stderr, np.nan)
    tim = [k for k, f in enumerate(free) if f.group == "timers"]
    floor = all(v <= 1.3 * INJECTED[c] for c, v in rms.items() if c in INJECTED)
    # what the log can show of the timers: the flow-weighted mean of each group fired between
    # the same two true finger releases (tuner/identify/timers_seen.py); after the last:
    # nothing
    cov = np.asarray(corr, float) * np.outer(stderr, stderr)
    flow = np.full(len(free), np.nan)
    flow[tim] = campaign.true_jet_flows(cr)[[f.targets[0][1] for f in free
                                             if f.group == "timers"]]
    gs = timers_seen.groups([f.name for f in free], tv, cov,
                            {None: campaign.true_releases_s(cr)}, flow)
    seen = [abs(np.dot(g.weights, values[list(g.params)] - tv[list(g.params)]))
            for g in gs if g.seen]
    return {"coverage": float(inside[keep].mean()), "n_scored": int(keep.sum()),
            "median_abs_z": float(np.nanmedian(np.abs(z[keep]))),
            "worst_timer_ms": float(np.max(np.abs(values[tim] - tv[tim])) * 1e3)
            if tim else float("nan"),
            "worst_seen_timer_ms": float(max(seen) * 1e3) if seen else float("nan"),
            "timer_groups": [list(g.numbers) for g in gs],
            "noise_floor": bool(floor),
            **({"hit_error_ms": float((values[h] - tv[h]) * 1e3), "hit_z": float(z[h])}
               if (h := next((k for k, f in enumerate(free) if f.is_hit), None)) is not None
               else {}),
            "rms_over_noise": {c: v / INJECTED[c] for c, v in rms.items() if c in INJECTED}}


def product(cr, recipe: str = RECIPE, log=None):
    run = load_run(cr.path)
    t0 = time.perf_counter()
    res = fit([run], recipe, multiplier_step_s=MULT_STEP_S, skip_start_s=SKIP_S, log=log)
    wall = time.perf_counter() - t0
    out = {"success": bool(res.success), "cost": float(res.cost), "wall_s": wall,
           "method": res.method, "launch_left_out": res.launch_fitted is False}
    if res.success:
        lo, hi = res.interval95()
        out.update(score(cr, res.problem.runs[0].data.ps, res.problem.free, res.values,
                         res.stderr, lo, hi, res.runs[0].rms, res.corr,
                         run.provenance["hit_logger_time_s"]))
    return out


def peer(cr, recipe: str = RECIPE, max_iter: int = 60):
    run = load_run(cr.path)
    t0 = time.perf_counter()
    ps = refine_multiplier(run_params(run), run.window[1], MULT_STEP_S)
    d = problem.run_data(run, ps, (SKIP_S, run.window[1]))
    prob = problem.build([d], recipe.split(","))
    sharp = problem.sharpness_vector(model.Sharpness())
    sh = shooting.shoot(prob, np.zeros(prob.n_z), sharp, max_iter=max_iter, coarse_first=False)
    out = {"success": bool(sh.converged), "cost": float(sh.cost), "method": "peer LM"}
    if sh.converged and sh.J is not None:
        R = polish.simulate(prob, sh.z, sharp)[0]
        cov = cov_mod.covariance(prob, sh.w, sharp, J=sh.J, R=R)
        prior = prob.prior_values()
        values = np.array([f.value(z, p0) for f, z, p0 in zip(prob.free, sh.z, prior,
                                                              strict=True)])
        stderr = np.array([f.stderr(z, s, p0) for f, z, s, p0 in zip(prob.free, sh.z,
                                                                     cov.sd_z, prior,
                                                                     strict=True)])
        lin = np.array([f.kind == "lin" for f in prob.free])
        lo = np.where(lin, values - 1.96 * stderr, values * np.exp(-1.96 * cov.sd_z))
        hi = np.where(lin, values + 1.96 * stderr, values * np.exp(1.96 * cov.sd_z))
        rn = prob.runs[0]
        nch = len(d.channels)
        r_d = R[: prob.n_data]
        rms = {c: float(np.sqrt(np.mean(r_d[rn.obs_idx % nch == k] ** 2)) * d.sigma[k])
               for k, c in enumerate(d.channels)}
        out.update(score(cr, ps, prob.free, values, stderr, lo, hi, rms, cov.corr,
                         run.provenance["hit_logger_time_s"]))
    out["wall_s"] = time.perf_counter() - t0
    return out


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["success"]]
    cov = [r["coverage"] for r in ok]
    return {"n": len(rows), "converged": len(ok) / len(rows),
            "noise_floor": sum(r.get("noise_floor", False) for r in rows) / len(rows),
            "coverage_median": float(np.median(cov)) if cov else float("nan"),
            "runs_with_coverage_90": sum(c >= 0.9 for c in cov) / len(rows),
            "median_abs_z": float(np.median([r["median_abs_z"] for r in ok])) if ok else None,
            "worst_timer_le_10ms": sum(r.get("worst_timer_ms", 1e9) <= 10.0 for r in rows)
            / len(rows),
            "worst_seen_timer_le_10ms": sum(r.get("worst_seen_timer_ms", 1e9) <= 10.0
                                            for r in rows) / len(rows),
            # the same for the least-change split of the sheet with exact data and every
            # other parameter known (datasets/campaign.py timer_split_bound_s)
            "bound_worst_timer_le_10ms": sum(r.get("bound_worst_timer_ms", 1e9) <= 10.0
                                             for r in rows) / len(rows),
            "median_wall_s": float(np.median([r["wall_s"] for r in rows])),
            # runs whose launch the fit left out (and said so): their floor is of the rest
            "launch_left_out": sum(r.get("launch_left_out", False) for r in rows)}


def report(rows: dict[str, list[dict]]) -> dict:
    """The summary per method and the time ratio where both reach the same cost."""
    out = {k: summary(v) for k, v in rows.items() if v}
    peer_of = {q["run"]: q for q in rows["peer"]}
    pairs = [(p, peer_of[p["run"]]) for p in rows["product"] if p["run"] in peer_of]
    same = [(p["wall_s"], q["wall_s"]) for p, q in pairs
            if p["success"] and q["success"]
            and abs(p["cost"] - q["cost"]) <= 0.01 * max(p["cost"], q["cost"])]
    if same:
        out["same_cost_runs"] = len(same)
        out["median_time_ratio_peer_over_product"] = float(np.median([b / a for a, b in same]))
    for k, v in out.items():
        print(f"{k}: {v}")
    return out


def _parts_gap(parts: list[dict], paths: list[Path]) -> str:
    """What keeps ``parts`` (``--out`` files) from being one campaign: a run in two of them;
    of the files that say which part of which campaign they hold, other campaigns (-n,
    --seed, N, --recipe, the peer or not), a part missing or short of its runs (a stopped
    part); "" if none."""
    for method in ("product", "peer"):
        seen: dict[str, Path] = {}
        for part, path in zip(parts, paths, strict=True):
            for r in part["rows"].get(method, []):
                if r["run"] in seen:
                    return f"run {r['run']} is in {seen[r['run']]} and in {path}"
                seen[r["run"]] = path
    known = [(p["campaign"], p, path) for p, path in zip(parts, paths, strict=True)
             if "campaign" in p]  # (files written before they said which part they are)
    if not known:
        return ""
    keys = ("n", "seed", "recipe", "peer")
    if len({(*(c.get(k) for k in keys), c["part"][1]) for c, _, _ in known}) > 1:
        return ("the files are parts of different campaigns (-n, --seed, N of --part, "
                "--recipe or --no-peer)")
    n_runs, n_part = known[0][0]["n"], known[0][0]["part"][1]
    for c, p, path in known:
        k = c["part"][0]
        want, have = len(range(k, n_runs, n_part)), len(p["rows"].get("product", []))
        if have < want:
            return f"{path} (part {k}/{n_part}) holds {have} of its {want} runs: a stopped part"
    if len(known) == len(parts):
        missing = sorted(set(range(n_part)) - {c["part"][0] for c, _, _ in known})
        if missing:
            return (f"part{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(f'{k}/{n_part}' for k in missing)} missing")
    return ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=20, help="campaign runs (default 20)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--recipe", default=RECIPE,
                    help=f"free groups of both methods (default {RECIPE}; add hit to fit "
                         f"each run's hit offset)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--log", action="store_true", help="print the product's fit log")
    ap.add_argument("--part", default="0/1", metavar="K/N",
                    help="fit only the runs whose index modulo N is K (one process per core)")
    ap.add_argument("--out", type=Path, help="write the rows as JSON to this file")
    ap.add_argument("--merge", type=Path, nargs="+", metavar="ROWS.json",
                    help="summarise the rows of several --out files (no fitting)")
    a = ap.parse_args()
    keep_freed_memory()  # as `tuner fit` and the batch workers do (tuner/memory.py)
    if a.merge:
        rows = {"product": [], "peer": []}
        parts = []
        for f in a.merge:
            try:
                part = json.loads(f.read_text())
            except (OSError, ValueError) as exc:
                sys.exit(f"identify_campaign: --merge: {f}: {exc}")
            if not isinstance(part, dict) or not isinstance(part.get("rows"), dict):
                sys.exit(f"identify_campaign: --merge: {f}: not a --out file (no 'rows')")
            parts.append(part)
        gap = _parts_gap(parts, a.merge)
        if gap:
            sys.exit(f"identify_campaign: --merge: {gap}")
        for part in parts:
            for k in rows:
                rows[k] += part["rows"].get(k, [])
        rows = {k: sorted(v, key=lambda r: r["run"]) for k, v in rows.items()}  # paired
        out = report(rows)
        if a.json:
            print(json.dumps({"summary": out, "rows": rows}, default=float))
        return 0
    try:
        k_part, n_part = (int(x) for x in a.part.split("/"))
    except ValueError:
        ap.error(f"--part {a.part!r}: not K/N (two whole numbers, e.g. 0/2)")
    if not 0 <= k_part < n_part:
        ap.error(f"--part {a.part}: K counts from 0 and is below N (the parts of two: 0/2 "
                 f"and 1/2)")
    if k_part >= a.n:
        ap.error(f"--part {a.part}: part {k_part} has no runs of a campaign of {a.n} (-n)")
    about = {"n": a.n, "seed": a.seed, "part": [k_part, n_part], "recipe": a.recipe,
             "peer": not a.no_peer}
    with tempfile.TemporaryDirectory(prefix="campaign_") as tmp:
        runs = campaign.make_campaign(a.n, Path(tmp), a.seed)
        rows = {"product": [], "peer": []}
        print(f"{'run':7s} {'what':22s} | {'method':8s} {'ok':3s} {'cost':>8s} {'s':>6s} "
              f"{'cover':>5s} {'|z|':>5s} {'timer ms':>8s} {'seen ms':>7s} {'bound':>5s} floor  "
              f"timer groups")
        for cr in runs[k_part::n_part]:
            bound_ms = float(np.max(campaign.timer_split_bound_s(cr)) * 1e3)
            methods = [("product", functools.partial(product, log=print if a.log else None))]
            methods += [] if a.no_peer else [("peer", peer)]
            for label, fn in methods:
                r = fn(cr, a.recipe)
                r["run"] = cr.name
                r["bound_worst_timer_ms"] = bound_ms
                rows[label].append(r)
                ok = "yes" if r["success"] else "NO"
                print(f"{cr.name:7s} {cr.notes:22s} | {label:8s} {ok:3s} {r['cost']:8.1f}"
                      f" {r['wall_s']:6.1f} {r.get('coverage', np.nan):5.2f}"
                      f" {r.get('median_abs_z', np.nan):5.2f}"
                      f" {r.get('worst_timer_ms', np.nan):8.1f}"
                      f" {r.get('worst_seen_timer_ms', np.nan):7.1f} {bound_ms:5.1f}"
                      f" {r.get('noise_floor', False)!s:5s}  {r.get('timer_groups', '')}",
                      flush=True)
                if a.out:  # after every fit: a stopped campaign keeps what it has
                    tmp_out = a.out.with_suffix(".tmp")
                    tmp_out.write_text(json.dumps({"rows": rows, "campaign": about},
                                                  default=float))
                    tmp_out.replace(a.out)
    out = report(rows)
    if a.json:
        print(json.dumps({"summary": out, "rows": rows}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
