"""Sweep throughput and search quality.

Throughput: trials per second of a 1000-trial study on one process and on two worker
processes sharing one journal file, their ratio, and of those trials the distinct setups
(a setup asked again is a repeat: before issue 13 a repeat on another worker was simulated
again; now it is avoided, or stored as a duplicate and never simulated), so distinct setups
per second. Targets (issue 4): >= 20 trials/s with two workers on a 2-core machine; two
workers >= 1.6x one.

Quality (issue 13): the space, conditions and limits of ``studies/demo.toml``, one process,
several sampler seeds, N distinct setups each: the best feasible value after N distinct
setups of this sweep against the sequential loop as it was (the study's sampler alone, a
repeated setup told its memoised value again), which needs more asks for N setups; and the
fraction of asks that repeated a setup. Both loops see the same numbers: every setup is
simulated once per benchmark (cached by its setup), so many seeds stay cheap. Run on an
older checkout, "this sweep" is the sweep of that checkout (there, the budget counted asks).

Robust (issue 14, ``--part robust``): trials per second of ``studies/robust_ref01.toml`` (each
trial runs its setup on the study's draws of the fitted car and the day, and on the point
estimate: samples + 1 runs), on one process and on two, beside the point study's rate on the
same space (one run a trial).

Floor (``--part floor``): the same study, one process, with the model replaced by a stored
run (its elapsed time nudged by a random microsecond, so that the sampler still has to
rank): what a trial costs in the sampler, the journal, the duplicate check and the
parameter checks alone, for TPE and for random sampling. Two workers cannot exceed twice it.

Usage: .venv/bin/python benchmarks/sweep.py [--part all|throughput|quality|robust|floor]
       [--trials 1000] [--sampler tpe|random] [--quality-trials 200] [--seeds 5]
       [--robust-trials 24]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's code, not whichever is installed
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, (str(ROOT),
                                                         os.environ.get("PYTHONPATH"))))

import optuna  # noqa: E402

from model import ParameterSet, simulate  # noqa: E402
from tuner.search import Options, objective, prepare, run, runner  # noqa: E402
from tuner.search.objective import Objective, aggregate, feasible  # noqa: E402
from tuner.search.report import ranked  # noqa: E402
from tuner.search.runner import open_study  # noqa: E402

DEMO = ROOT / "studies" / "demo.toml"
STUDY = """
[study]
name = "bench"
[conditions]
track = "santa_pod"
grip_factor = 0.95
[limits]
peak_tyre_slip_max = 0.12
peak_clutch_temp_K_max = 1400.0
engine_rpm_min = 6000.0
engine_rpm_max = 9100.0
[space]
primary_added_mass_g = { low = 8.0, high = 22.0, step = 0.5 }
secondary_added_mass_g = { low = 4.0, high = 12.0, step = 0.5 }
timer_first_ms = { low = 250, high = 600, step = 10 }
timer_gap_ms = { low = 200, high = 500, step = 10, timers = [2, 3] }
preload_half_turns = { low = 0, high = 8 }
[sampler]
kind = "%s"
seed = 1
[budget]
trials = 1000
"""


def cpu_s() -> float:
    """CPU seconds of this process and its finished children (the forked workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def runqueue_wait_s() -> float:
    """Seconds this process spent runnable but waiting for a core (Linux schedstat)."""
    try:
        with open(f"/proc/{os.getpid()}/schedstat") as fh:
            return int(fh.read().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return float("nan")


def setup_of(params: dict) -> tuple:
    """A setup, robust to float noise (every step of the studies here is >= 0.5)."""
    return tuple(sorted((k, round(float(v), 6)) for k, v in params.items()))


def repeats(trials: list[optuna.trial.FrozenTrial]) -> tuple[int, int, int]:
    """(asks, distinct setups, setups simulated more than once) of a study's trials. A trial
    that was simulated holds ``run`` (a duplicate never does; before issue 13 a repeat on
    another worker was simulated again, one on the same worker was memoised)."""
    seen = Counter(setup_of(t.params) for t in trials if t.params)
    workers: dict[tuple, set] = {}
    for t in trials:
        if t.params and "run" in t.user_attrs:
            workers.setdefault(setup_of(t.params), set()).add(t.user_attrs.get("worker"))
    again = sum(len(w) > 1 for w in workers.values())
    return len(trials), len(seen), again


def measure(folder: Path, sampler: str, trials: int,
            workers: int) -> tuple[float, list, float, float]:
    """Wall time, trials, CPU seconds and worker 0's wait for a core, of a fresh study run
    with ``workers`` processes."""
    out = folder / f"w{workers}"
    study = folder / f"bench_{workers}.toml"
    study.write_text(STUDY % sampler)
    ctx = prepare(study, Options(trials=trials, workers=workers, output=out, progress=False))
    t0, c0, q0 = time.perf_counter(), cpu_s(), runqueue_wait_s()
    res = run(ctx)
    wall, cpu, queued = time.perf_counter() - t0, cpu_s() - c0, runqueue_wait_s() - q0
    if res.worker_errors:
        sys.exit(f"benchmark: {res.worker_errors}")
    return wall, open_study(ctx).trials, cpu, queued


def throughput(args: argparse.Namespace) -> None:
    print(f"sweep throughput: {args.trials} trials, {args.sampler} sampler, journal file "
          f"storage, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before")
    rates = []
    with tempfile.TemporaryDirectory(prefix="tuner-bench-") as tmp:
        for workers, label in ((1, "one process:     "), (2, "two worker procs:")):
            wall, trials, cpu, queued = measure(Path(tmp), args.sampler, args.trials, workers)
            asks, distinct, again = repeats(trials)
            rates.append(asks / wall)
            wait = "" if workers == 1 else f"{cpu / wall:.2f} cores busy of 2; worker 0 "
            print(f"  {label} {asks} trials in {wall:7.1f} s = {asks / wall:6.1f} trials/s, "
                  f"{distinct} distinct setups = {distinct / wall:6.1f} setups/s; repeats "
                  f"{asks - distinct} ({100 * (asks - distinct) / asks:.1f} % of the asks), "
                  f"{again} setups simulated by two workers ({1e3 * cpu / asks:.0f} CPU ms "
                  f"a trial; {wait}waited for a core {100 * queued / wall:.0f} % of the time)")
    ratio = rates[1] / rates[0]
    print(f"  ratio two/one: {ratio:.2f}x (target >= 1.6x); two workers {rates[1]:.1f} "
          f"trials/s (target >= 20); load average {os.getloadavg()[0]:.2f} after (other "
          "processes compete for the cores when it is above 2)")


class Cache:
    """Each setup simulated once per benchmark: metrics and shake margin by setup."""

    def __init__(self):
        self.runs: dict[str, dict] = {}
        self.simulated = 0

    def _metrics(self, ps) -> dict:
        key = json.dumps(ps.setup, sort_keys=True, default=str)
        if key not in self.runs:
            self.runs[key] = dict(simulate(ps, jit=True).metrics(shake=True))
            self.simulated += 1
        return self.runs[key]

    def evaluate(self, ps) -> dict:
        return {k: v for k, v in self._metrics(ps).items() if k != "shake_margin"}

    def shake(self, ps) -> float:
        return float(self._metrics(ps)["shake_margin"])


def best_so_far(values: list[float | None]) -> list[float]:
    """Running best (inf before the first feasible one)."""
    out, best = [], math.inf
    for v in values:
        best = min(best, v) if v is not None else best
        out.append(best)
    return out


def sequential(ctx, n: int, cache: Cache) -> tuple[list[float | None], list[bool], int]:
    """The loop as it was before issue 13: the study's sampler alone, a repeated setup told
    its memoised value again (COMPLETE; in one process also what reusing a stored result
    does). Runs until ``n`` distinct setups (at most 3n asks); returns each ask's feasible
    value (None if infeasible), whether it was a new setup, and the asks."""
    sampler = getattr(runner, "base_sampler", runner.make_sampler)(ctx)
    st = optuna.create_study(sampler=sampler)
    obj = Objective(ctx.study, ctx.space, ctx.metric, cache.evaluate)
    memo: dict[tuple, dict] = {}
    values: list[float | None] = []
    new: list[bool] = []

    def tell(trial: optuna.Trial) -> float:
        params = ctx.space.suggest(trial)
        key = setup_of(params)
        new.append(key not in memo)
        if new[-1]:
            memo[key] = obj.evaluate_params(params)
        r = memo[key]
        trial.set_user_attr("run", {k: v for k, v in r.items() if k != "values"})
        trial.set_constraint("limits", aggregate(r["constraints"].values()))
        ok = all(v <= 0.0 for v in r["constraints"].values()) and "error" not in r
        values.append(r["values"][0] if ok else None)
        return r["values"][0]

    def stop(study, trial):
        if len(memo) >= n:
            study.stop()

    st.optimize(tell, n_trials=3 * n, callbacks=[stop])
    return values, new, len(st.trials)


def product(ctx, cache: Cache) -> tuple[list[float | None], int, int]:
    """This checkout's sweep (one process): each new setup's feasible value in trial order,
    the asks and the duplicates."""
    run(ctx)
    trials = sorted(open_study(ctx).trials, key=lambda t: t.number)
    seen: set[tuple] = set()
    values: list[float | None] = []
    for t in trials:
        if not t.params or "duplicate_of" in t.user_attrs or setup_of(t.params) in seen:
            continue
        seen.add(setup_of(t.params))
        values.append(t.values[0] if feasible(t) else None)
    dups = sum("duplicate_of" in t.user_attrs for t in trials)
    assert not ranked(open_study(ctx)) or ranked(open_study(ctx))[0].values[0] == min(
        v for v in values if v is not None)
    return values, len(trials), dups


def refail(ctx, n: int, cache: Cache) -> tuple[list[float | None], int] | None:
    """The alternative without ``DistinctSampler``: the study's sampler alone, a repeated
    setup stored FAIL as a duplicate (TPE ignores it) and asked again. None on a checkout
    without duplicates."""
    error = getattr(objective, "DuplicateSetupError", None)
    if error is None:
        return None
    st = optuna.create_study(sampler=runner.base_sampler(ctx))
    obj = Objective(ctx.study, ctx.space, ctx.metric, cache.evaluate)

    def stop(study, trial):
        if obj.n_simulated >= n:
            study.stop()

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # each duplicate is a FAIL warning
    try:
        st.optimize(obj, n_trials=3 * n, callbacks=[stop], catch=(error,))
    finally:
        optuna.logging.set_verbosity(optuna.logging.WARNING)
    trials = sorted(st.trials, key=lambda t: t.number)
    return [t.values[0] if feasible(t) else None for t in trials
            if "duplicate_of" not in t.user_attrs], len(trials)


def quality(args: argparse.Namespace) -> None:
    n, seeds = args.quality_trials, range(args.seeds)
    marks = sorted({max(1, n // 8), max(1, n // 4), max(1, n // 2), n})
    print(f"sweep quality: the space, conditions and limits of {DEMO.name} "
          f"({prepare(DEMO).space.size()} setups), {n} distinct setups a seed, seeds "
          f"{seeds.start}..{seeds.stop - 1}, one process; best feasible value (s) after "
          f"{', '.join(map(str, marks))} distinct setups; load average "
          f"{os.getloadavg()[0]:.2f} before")
    cache = Cache()
    objective.shake_function = lambda: cache.shake  # the cached shake margin in Objective
    names = {"before": "sequential loop as before (repeat told again)",
             "refail": "repeat stored FAIL and asked again (no DistinctSampler)",
             "after": "this sweep"}
    runs: dict[str, list] = {k: [] for k in names}
    with tempfile.TemporaryDirectory(prefix="tuner-bench-q-") as tmp:
        for seed in seeds:
            ctx = prepare(DEMO, Options(trials=n, seed=seed, output=Path(tmp) / f"s{seed}",
                                        progress=False), evaluate=cache.evaluate)
            t0 = time.perf_counter()
            values, new, asks = sequential(ctx, n, cache)
            firsts = [v for v, first in zip(values, new, strict=True) if first]
            runs["before"].append((best_so_far(firsts), asks, asks - len(firsts), values))
            t1 = time.perf_counter()
            alt = refail(ctx, n, cache)
            if alt is not None:
                runs["refail"].append((best_so_far(alt[0]), alt[1], alt[1] - len(alt[0]), None))
            t2 = time.perf_counter()
            values, asks, dups = product(ctx, cache)
            runs["after"].append((best_so_far(values), asks, dups, None))
            print(f"  seed {seed}: " + "; ".join(
                f"{k} {_at(r[-1][0], marks)} ({r[-1][1]} asks)" for k, r in runs.items() if r)
                + f"  [{t1 - t0:.0f} + {t2 - t1:.0f} + {time.perf_counter() - t2:.0f} s]")
    before = runs["before"]
    top = min(r[0][-1] for rs in runs.values() for r in rs)  # the best any run found
    for key, label in names.items():
        rs = runs[key]
        if not rs:
            continue
        mean = [sum(_best_at(r[0], m) for r in rs) / len(rs) for m in marks]
        asks = sum(r[1] for r in rs)
        hits = [next((k + 1 for k, v in enumerate(r[0]) if v <= top + 1e-4), None) for r in rs]
        found = [h for h in hits if h is not None]
        line = (f"  {label}: mean best {' '.join(f'{v:.4f}' for v in mean)}; {top:.4f} found "
                f"by {len(found)} of {len(rs)} seeds, after {_mean(found)} setups on average; "
                f"{100 * sum(r[2] for r in rs) / asks:.1f} % of {asks} asks repeated a setup")
        if key != "before":
            at_n = [(r[0][-1], b[0][-1]) for r, b in zip(rs, before, strict=True)]
            line += (f"; at {n} setups better than before on {sum(a < b for a, b in at_n)}, "
                     f"equal on {sum(a == b for a, b in at_n)}, worse on "
                     f"{sum(a > b for a, b in at_n)} of {len(rs)} seeds")
        print(line)
    at_asks = [best_so_far(r[3][:n])[-1] for r in before]
    print(f"  before, after {n} asks (the old budget, fewer setups): mean best "
          f"{sum(at_asks) / len(at_asks):.4f}; {cache.simulated} setups simulated for the "
          f"whole benchmark; load average {os.getloadavg()[0]:.2f} after")


def _mean(xs: list[int]) -> str:
    return f"{sum(xs) / len(xs):.0f}" if xs else "-"


def _best_at(best: list[float], m: int) -> float:
    """The best after ``m`` setups (after the last one of a shorter run)."""
    return best[min(m, len(best)) - 1]


def _at(best: list[float], marks: list[int]) -> str:
    return " ".join(f"{_best_at(best, m):.4f}" for m in marks)


def robust(args: argparse.Namespace) -> None:
    """Robust trials per second, and the point study's on the same space and setup."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    src = root / "studies" / "robust_ref01.toml"
    samples = tomllib.loads(src.read_text())["robust"]["samples"]
    n = args.robust_trials
    print(f"robust sweep throughput: {src.name}, {n} trials of {samples} draws + the point "
          f"estimate, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before")
    text = src.read_text().replace('"../datasets/', f'"{root}/datasets/')
    drop = ("[robust]", "posterior =", "samples =", "chance =", "objective =", "seed = 2026",
            "[conditions.spread]", "temperature_F_sd", "grip_factor_sd")
    point = "\n".join(ln for ln in text.splitlines() if not ln.startswith(drop))
    point = point.replace("[car]\n", f'[car]\ncar = "{root}/datasets/fitted/ref01_fitted.toml"\n')
    rates = {}
    with tempfile.TemporaryDirectory(prefix="tuner-bench-") as tmp:
        for label, body in (("robust", text), ("point", point)):
            for workers in (1, 2):
                study = Path(tmp) / f"{label}{workers}.toml"
                study.write_text(body)
                ctx = prepare(study, Options(trials=n, workers=workers,
                                             output=Path(tmp) / f"{label}{workers}",
                                             progress=False))
                t0 = time.perf_counter()
                res = run(ctx)
                wall = time.perf_counter() - t0
                if res.worker_errors:
                    sys.exit(f"benchmark: {res.worker_errors}")
                rates[(label, workers)] = res.n_new / wall
                runs = (samples + 1) if label == "robust" else 1
                print(f"  {label:6s} {workers} process{'es' if workers > 1 else '  '}: "
                      f"{res.n_new} trials in {wall:6.1f} s = {res.n_new / wall:6.2f} "
                      f"trials/s ({res.n_new * runs / wall:6.1f} runs/s)")
    print(f"  robust trials/s with two processes: {rates[('robust', 2)]:.2f}; a robust trial "
          f"costs {rates[('point', 2)] / rates[('robust', 2)]:.0f}x a point trial "
          f"({samples + 1} runs against 1)")


def floor(args: argparse.Namespace) -> None:
    import random

    base = dict(simulate(ParameterSet.load(), jit=True, energy=False).metrics(shake=False))
    rng = random.Random(1)

    def stored(ps) -> dict:
        return {**base, "et_1320ft_s": base["et_1320ft_s"] + 1e-6 * rng.random()}

    print(f"sweep floor: {args.trials} trials, one process, the model replaced by a stored run")
    with tempfile.TemporaryDirectory(prefix="tuner-bench-") as tmp:
        for sampler in ("tpe", "random"):
            study = Path(tmp) / f"floor_{sampler}.toml"
            study.write_text(STUDY % sampler)
            ctx = prepare(study, Options(trials=args.trials, workers=1,
                                         output=Path(tmp) / sampler, progress=False),
                          evaluate=stored)
            t0, c0 = time.perf_counter(), cpu_s()
            run(ctx)
            wall, cpu = time.perf_counter() - t0, cpu_s() - c0
            print(f"  {sampler:6s} sampler: {args.trials / wall:6.1f} trials/s "
                  f"({1e3 * cpu / args.trials:.1f} CPU ms a trial without the model; two "
                  f"workers at most {2 * args.trials / wall:.0f} trials/s)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="all",
                    choices=("all", "throughput", "quality", "robust", "floor"))
    ap.add_argument("--robust-trials", type=int, default=24)
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--sampler", default="tpe", choices=("tpe", "random"))
    ap.add_argument("--quality-trials", type=int, default=200)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if args.part in ("all", "throughput"):
        throughput(args)
    if args.part in ("all", "quality"):
        quality(args)
    if args.part in ("all", "robust"):
        robust(args)
    if args.part in ("all", "floor"):
        floor(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
