"""The compiled model (``simulate(jit=True)``, model/jit_cache.py) across processes: the first
process compiles into ``TOPFUEL_JIT_CACHE``, a later one loads that entry and compiles
nothing; a corrupt entry is rebuilt and runs the same; no compiler means one warning and the
interpreted run; a compile killed midway leaves nothing in the temporary folder. The compiled
run equals the interpreted one."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import model

ROOT = Path(__file__).resolve().parents[2]
CHILD = """
import hashlib, json, sys, time, warnings
import model
from model import jit_cache
calls = []
real = jit_cache._compile
jit_cache._compile = lambda *a: calls.append(1) or real(*a)
ps = model.ParameterSet.load()
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    t0 = time.perf_counter()
    sim = model.simulate(ps, jit=True)
    first = time.perf_counter() - t0
    model.simulate(ps, t_end_s=2.0, jit=True)  # another grid: another integrator
    margin = sim.metrics()["shake_margin"]  # its Jacobian: the other entry
digest = lambda s: hashlib.sha256(s.data.to_numpy().tobytes()).hexdigest()
out = {"compiles": len(calls), "first_s": first, "digest": digest(sim), "margin": margin,
       "warnings": [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]}
if "--interpreted" in sys.argv:
    out["interpreted"] = digest(model.simulate(ps, jit=False))
print(json.dumps(out))
"""


def child_env(cache: Path, home: Path, **extra: str) -> dict:
    """The cache folder set; HOME elsewhere, so the user's own cache is out of reach."""
    return {**os.environ, "TOPFUEL_JIT_CACHE": str(cache), "HOME": str(home), **extra}


def run_child(cache: Path, home: Path, *args: str, **extra: str) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD, *args], cwd=ROOT, capture_output=True,
                          text=True, env=child_env(cache, home, **extra), timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def listing(folder: Path) -> dict:
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.iterdir()}


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("home")


@pytest.fixture(scope="module")
def cold(tmp_path_factory, home) -> tuple[Path, dict]:
    """A first process on an empty cache: it compiles the run, once for both grids, and the
    shake margin's Jacobian."""
    cache = tmp_path_factory.mktemp("jit")
    res = run_child(cache, home)
    assert res["compiles"] == 2 and not res["warnings"]
    assert len(list(cache.glob("*.so"))) == 2 and len(list(cache.glob("*.json"))) == 2
    assert not list(cache.glob(".build-*"))
    return cache, res


def test_compiled_run_equals_interpreted():
    ps = model.ParameterSet.load()
    a = model.simulate(ps, rate_hz=500.0, jit=True).data
    b = model.simulate(ps, rate_hz=500.0, jit=False).data
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), rtol=1e-9, atol=1e-12)


def test_env_var_redirects_the_cache(cold, home):
    cache, _ = cold
    assert not (home / ".cache").exists()  # nothing in the default folder
    assert any(cache.glob("*.so"))


def test_second_process_loads_the_entry(cold, home):
    cache, first = cold
    before = listing(cache)
    res = run_child(cache, home)
    assert res["compiles"] == 0 and not res["warnings"]
    assert res["digest"] == first["digest"] and res["margin"] == first["margin"]
    assert listing(cache) == before  # the same files, untouched
    assert res["first_s"] < first["first_s"] / 3  # loading, not compiling
    cli = subprocess.run([sys.executable, "-m", "tuner.cli", "simulate", "--json"], cwd=ROOT,
                         capture_output=True, text=True, env=child_env(cache, home),
                         timeout=300)
    assert cli.returncode == 0, cli.stderr
    assert json.loads(cli.stdout)["et_1320ft_s"] > 0
    assert listing(cache) == before  # `tuner simulate` runs compiled, from the cache


def test_corrupt_entry_is_rebuilt(cold, home, tmp_path):
    cache = tmp_path / "jit"
    shutil.copytree(cold[0], cache)
    for so in cache.glob("*.so"):
        so.write_bytes(so.read_bytes()[:4096])
    res = run_child(cache, home)
    assert res["compiles"] == 2 and not res["warnings"]
    assert res["digest"] == cold[1]["digest"] and res["margin"] == cold[1]["margin"]
    assert len(list(cache.glob("*.so"))) == 2


def test_no_compiler_warns_once_and_runs_interpreted(tmp_path, home):
    cache = tmp_path / "jit"
    res = run_child(cache, home, "--interpreted", CC=str(tmp_path / "no" / "gcc"))
    assert len(res["warnings"]) == 1 and "running interpreted" in res["warnings"][0]
    assert res["digest"] == res["interpreted"]


def test_killed_compile_leaves_nothing_in_tmp(cold, home, tmp_path):
    cache, systmp = tmp_path / "jit", tmp_path / "systmp"
    systmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", CHILD], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=child_env(cache, home, TMPDIR=str(systmp)))
    deadline = time.monotonic() + 120
    while not list(cache.glob(".build-*/*.c")) and time.monotonic() < deadline:
        assert proc.poll() is None, "the child ended before it compiled"
        time.sleep(0.05)
    time.sleep(0.3)  # the compiler under way
    os.killpg(proc.pid, signal.SIGKILL)  # the child and its compiler
    proc.wait()
    assert list(systmp.iterdir()) == []
    assert list(cache.glob(".build-*"))  # its scratch stays in the cache folder (swept later)
    assert not list(cache.glob("*.so")) and not list(cache.glob("*.json"))
    res = run_child(cache, home)  # the next process compiles and runs as a clean one
    assert res["compiles"] == 2 and res["digest"] == cold[1]["digest"]
