"""Benchmark: a 4.5 s run of the smooth model, CVODES (product, compiled and interpreted)
against scipy's solve_ivp (BDF and LSODA) on the same equations, evaluated as numpy code and
as compiled C with its Jacobian, with the product's common subexpressions and parameter-only
part hoisted (peer baselines); and the whole ``tuner simulate --json``
command in a fresh process on an empty JIT cache (it compiles), on a warm one (it loads) and
with no compiler (interpreted), with what compiling and loading the model cost.

Prints median wall times over repeated runs and the ratios. The JIT cache is a temporary
folder of this benchmark's (``TOPFUEL_JIT_CACHE``), never the user's. Run:
.venv/bin/python benchmarks/simulate.py [--repeats N]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(Path(__file__).resolve().parent), str(ROOT)]  # this checkout's model

import c_rhs  # noqa: E402
import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import numpy_rhs  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import model  # noqa: E402
from model import hoist  # noqa: E402
from model.simulate import STATE_SCALE  # noqa: E402

T_END_S = 4.5
LOAD = """
import json, time
t0 = time.perf_counter()
import importlib, model
sim = importlib.import_module("model.simulate")
ps = model.ParameterSet.load()
lay, p = model.build_layout(ps)
m = model.build_model(lay, "smooth")
t1 = time.perf_counter()
sim._smooth_functions(m, lay.size, True)
print(json.dumps({"jit_s": time.perf_counter() - t1}))
"""


def median_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def fresh_process(args: list[str], cache: Path, **env: str) -> tuple[float, str]:
    """Wall time of a new Python process running ``args``, and its stdout."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "TOPFUEL_JIT_CACHE": str(cache), **env},
                          check=True)
    return time.perf_counter() - t0, done.stdout


def command_rows(repeats: int, scratch: Path) -> dict:
    """The whole command and the model's compile and load, in fresh processes."""
    cmd = ["-m", "tuner.cli", "simulate", "--json"]
    rows, cold, warm, compile_s, load_s, dist = {}, [], [], [], [], {}
    for k in range(max(2, repeats // 2)):  # each on an empty cache
        cache = scratch / f"cold{k}"
        t, out = fresh_process(cmd, cache)
        cold.append(t)
        compile_s.append(json.loads(fresh_process(["-c", LOAD], scratch / f"c{k}")[1])["jit_s"])
    dist["cold"] = json.loads(out)["et_1320ft_s"]
    for _ in range(repeats):
        t, out = fresh_process(cmd, scratch / "cold0")
        warm.append(t)
        load_s.append(json.loads(fresh_process(["-c", LOAD], scratch / "c0")[1])["jit_s"])
    dist["warm"] = json.loads(out)["et_1320ft_s"]
    interp = []
    for _ in range(max(2, repeats // 2)):
        t, out = fresh_process(cmd, scratch / "nocc", CC=str(scratch / "no-compiler"))
        interp.append(t)
    dist["interp"] = json.loads(out)["et_1320ft_s"]
    med = statistics.median
    rows["tuner simulate, cold cache"] = (med(cold), dist["cold"])
    rows["tuner simulate, warm cache"] = (med(warm), dist["warm"])
    rows["tuner simulate, interpreted"] = (med(interp), dist["interp"])
    return rows, med(compile_s), med(load_s)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline-repeats", type=int, default=2)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="topfuel-bench-") as tmp:
        scratch = Path(tmp)
        os.environ["TOPFUEL_JIT_CACHE"] = str(scratch / "inproc")
        ps = model.ParameterSet.load()
        lay, p = model.build_layout(ps)
        m = model.build_model(lay, "smooth")
        x0 = np.asarray(m.x0(p)).ravel()

        # product: CVODES on the CasADi graph (compiled and interpreted), 100 Hz outputs
        results = {}
        for jit in (True, False):
            model.simulate(ps, t_end_s=T_END_S, jit=jit)  # build (compile) and warm up
            t, sim = median_time(lambda jit=jit: model.simulate(ps, t_end_s=T_END_S, jit=jit),
                                 args.repeats)
            results["cvodes" + (" jit" if jit else "")] = (t, sim.data["distance_m"].iloc[-1])

        # peers: the same scaled right-hand side, scipy solve_ivp, same scaled tolerances;
        # as numpy code, and as CasADi-generated C (with its dense Jacobian) via ctypes
        rhs = numpy_rhs.to_numpy(m.f)

        def f_np(t, xs):
            return rhs(xs * STATE_SCALE, p, np.array([t])) / STATE_SCALE

        # the compiled peer gets the product's own expression work: common subexpressions
        # merged and the parameter-only part computed once (model/hoist.py)
        xs, ps_, ts = ca.SX.sym("xs", m.nx), ca.SX.sym("p", lay.size), ca.SX.sym("t")
        ode = m.f(xs * STATE_SCALE, ps_, ts) / STATE_SCALE
        (ode_l, jac_l), pe, pe_of_p = hoist.lift(ca.cse([ode, ca.jacobian(ode, xs)]), ps_)
        f_c = ca.Function("rhs", [ts, xs, pe], [ca.densify(ode_l)])
        j_c = ca.Function("rhs_jac", [ts, xs, pe], [ca.densify(jac_l)])
        (scratch / "peer").mkdir()
        lib = ctypes.CDLL(str(c_rhs.compile_library([f_c, j_c], scratch / "peer")))
        rhs_c, jac_c = c_rhs.CFunction(lib, f_c), c_rhs.CFunction(lib, j_c)
        p_lifted = np.asarray(ca.Function("lift", [ps_], [pe_of_p])(p)).ravel()

        def f_cc(t, x):
            return rhs_c(t, x, p_lifted).ravel()

        def jac_cc(t, x):
            return jac_c(t, x, p_lifted)

        peers = {"numpy": (f_np, None), "C + jac": (f_cc, jac_cc)}
        for label, (fun, jac) in peers.items():
            for method in ("BDF", "LSODA"):
                def run(method=method, fun=fun, jac=jac):
                    return solve_ivp(fun, (0.0, T_END_S), x0 / STATE_SCALE, method=method,
                                     rtol=1e-6, atol=1e-6, jac=jac,
                                     t_eval=np.linspace(0, T_END_S, 451))
                reps = args.baseline_repeats if label == "numpy" else args.repeats
                t, sol = median_time(run, reps)
                results[f"scipy {method}, {label}"] = (
                    t, sol.y[7, -1] * STATE_SCALE[7] if sol.success else float("nan"))

        commands, compile_s, load_s = command_rows(args.repeats, scratch)

    ours = results["cvodes jit"][0]
    print(f"4.5 s run of the smooth Top Fuel model ({m.nx} states), median wall time "
          "in this process")
    print(f"{'integrator':<24} {'time (ms)':>10} {'vs cvodes jit':>14} {'distance (m)':>13}")
    for name, (t, dist) in results.items():
        print(f"{name:<24} {t * 1000:10.1f} {t / ours:13.1f}x {dist:13.3f}")
    warm = commands["tuner simulate, warm cache"][0]
    print("\nthe whole `python -m tuner.cli simulate --json` in a fresh process, median")
    print(f"{'command':<28} {'time (ms)':>10} {'vs warm':>8} {'ET (s)':>8}")
    for name, (t, et) in commands.items():
        print(f"{name:<28} {t * 1000:10.0f} {t / warm:7.2f}x {et:8.3f}")
    print(f"\nthe compiled model in a fresh process: compiled (empty cache) "
          f"{compile_s:.2f} s, loaded (warm cache) {load_s * 1000:.1f} ms")
    def best(kind: str) -> float:  # of the solves that reached the end
        return min((t for name, (t, d) in results.items() if name.endswith(kind)
                    and np.isfinite(d)), default=float("nan"))

    best_np, best_c = best("numpy"), best("C + jac")
    print(f"goals: at most 8 ms per run (cvodes jit {ours * 1000:.1f} ms); at least 50x the "
          f"best scipy method on the numpy equations ({best_np / ours:.1f}x; the compiled "
          f"peer {best_c / ours:.1f}x); the warm command under 0.5 s ({warm:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
