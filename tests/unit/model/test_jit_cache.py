"""The on-disk cache of compiled CasADi functions (model/jit_cache.py), on a small function:
compiled once, then loaded; a corrupt or foreign entry compiled again, never trusted; no
compiler is one ``JitError``; nothing is written outside the cache folder."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from model import jit_cache

ROOT = Path(__file__).resolve().parents[3]
X = np.array([0.3, -1.2, 2.0])


def toy(scale: float = 2.0, name: str = "f", n: int = 3) -> ca.Function:
    x, p = ca.SX.sym("x", n), ca.SX.sym("p")
    return ca.Function(name, [x, p], [ca.sin(x) * p * scale + ca.exp(x[0])], ["x", "p"], ["y"])


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "jit"
    monkeypatch.setenv(jit_cache.ENV_VAR, str(folder))
    return folder


@pytest.fixture
def compiles(monkeypatch) -> list[str]:
    """The keys compiled during the test."""
    calls: list[str] = []
    real = jit_cache._compile

    def counting(folder, key, functions):
        calls.append(key)
        return real(folder, key, functions)

    monkeypatch.setattr(jit_cache, "_compile", counting)
    return calls


def evaluate(f: ca.Function) -> np.ndarray:
    return np.asarray(f(X, 1.5)).ravel()


def entry(folder: Path, f: ca.Function) -> tuple[Path, Path]:
    """The library and the sidecar of ``f``'s entry."""
    key = jit_cache.key_of([f])
    so = jit_cache._vouched(folder, key)
    assert so is not None
    return so, folder / f"{key}.json"


def test_folder_from_env_var_then_xdg_then_home(tmp_path, monkeypatch):
    monkeypatch.setenv(jit_cache.ENV_VAR, str(tmp_path / "mine"))
    assert jit_cache.cache_dir() == tmp_path / "mine"
    monkeypatch.delenv(jit_cache.ENV_VAR)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit_cache.cache_dir() == tmp_path / "xdg" / "topfuel-tuner" / "jit"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert jit_cache.cache_dir() == tmp_path / "home" / ".cache" / "topfuel-tuner" / "jit"


def test_key_follows_graph_compiler_and_tag(monkeypatch):
    base = jit_cache.key_of([toy()])
    assert jit_cache.key_of([toy()]) == base  # the same graph rebuilt
    assert jit_cache.key_of([toy(3.0)]) != base
    assert jit_cache.key_of([toy()], tag="other") != base
    monkeypatch.setenv("CC", "clang")
    assert jit_cache.key_of([toy()]) != base


def test_compiled_once_then_loaded(cache, compiles):
    f = toy()
    (ext,) = jit_cache.load([f])
    assert ext.class_name() != f.class_name()  # an external, not the SX function
    np.testing.assert_array_equal(evaluate(ext), evaluate(f))
    files = sorted(p.name for p in cache.iterdir())
    (again,) = jit_cache.load([toy()])  # the same graph, built again
    np.testing.assert_array_equal(evaluate(again), evaluate(f))
    assert len(compiles) == 1
    key = jit_cache.key_of([f])
    so, _ = entry(cache, f)
    assert files == sorted([f"{key}.json", f"{key}.lock", so.name])  # no scratch left
    meta = json.loads((cache / f"{key}.json").read_text())
    assert meta["key"] == key and meta["functions"] == ["f"]


def _truncate(so: Path, meta: Path) -> None:
    so.write_bytes(so.read_bytes()[: so.stat().st_size // 2])


def _garbage(so: Path, meta: Path) -> None:
    so.write_bytes(os.urandom(so.stat().st_size))


def _empty(so: Path, meta: Path) -> None:
    so.write_bytes(b"")


def _garbage_vouched(so: Path, meta: Path) -> None:
    """Garbage bytes with a sidecar that matches them: loading fails, the entry is rebuilt."""
    data = os.urandom(4096)
    digest = hashlib.sha256(data).hexdigest()
    m = json.loads(meta.read_text())
    (so.parent / jit_cache._library_name(m["key"], digest)).write_bytes(data)
    meta.write_text(json.dumps({**m, "sha256": digest}))


def _sidecar_path_escape(so: Path, meta: Path) -> None:
    m = json.loads(meta.read_text())
    meta.write_text(json.dumps({**m, "sha256": "../../../etc/passwd"}))


def _sidecar_garbage(so: Path, meta: Path) -> None:
    meta.write_bytes(b"\x00\xff{not json")


def _sidecar_missing(so: Path, meta: Path) -> None:
    meta.unlink()


def _sidecar_other_key(so: Path, meta: Path) -> None:
    m = json.loads(meta.read_text())
    meta.write_text(json.dumps({**m, "key": "0" * 32}))


@pytest.mark.parametrize("corrupt", [_truncate, _garbage, _empty, _garbage_vouched,
                                     _sidecar_garbage, _sidecar_missing, _sidecar_other_key,
                                     _sidecar_path_escape],
                         ids=lambda c: c.__name__.strip("_"))
def test_corrupt_entry_is_compiled_again(cache, compiles, corrupt):
    f = toy()
    jit_cache.load([f])
    so, meta = entry(cache, f)
    corrupt(so, meta)
    (ext,) = jit_cache.load([f])
    np.testing.assert_array_equal(evaluate(ext), evaluate(f))
    assert len(compiles) == 2
    assert jit_cache._vouched(cache, jit_cache.key_of([f])) is not None
    assert len(list(cache.glob("*.so"))) == 1  # the bad one removed


@pytest.mark.parametrize("other", [toy(name="g"), toy(n=4)], ids=["wrong symbols",
                                                                  "wrong signature"])
def test_foreign_library_is_compiled_again(cache, compiles, other):
    """A library of other functions under this key, its sidecar consistent: never used."""
    f = toy()
    key = jit_cache.key_of([f])
    jit_cache.library(key, lambda: [other])
    assert jit_cache._vouched(cache, key) is not None
    (ext,) = jit_cache.load([f])
    np.testing.assert_array_equal(evaluate(ext), evaluate(f))
    assert len(compiles) == 2


def test_failed_check_compiles_again_once(cache, compiles):
    seen = []

    def check(funcs):
        seen.append(funcs)
        raise RuntimeError("not what the solver needs")

    with pytest.raises(jit_cache.JitError, match="not what the solver needs"):
        jit_cache.load([toy()], check=check)
    assert len(seen) == 2 and len(compiles) == 2


@pytest.mark.parametrize("setting", ["CC missing", "no gcc on PATH", "compiler fails"])
def test_no_compiler_is_one_error(cache, tmp_path, monkeypatch, setting):
    if setting == "CC missing":
        monkeypatch.setenv("CC", str(tmp_path / "no" / "cc"))
    elif setting == "no gcc on PATH":
        monkeypatch.delenv("CC", raising=False)
        monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    else:
        monkeypatch.setenv("CC", "false")
        monkeypatch.setenv("PATH", os.defpath)
    with pytest.raises(jit_cache.JitError, match="compiler|failed"):
        jit_cache.load([toy()])
    assert not [p for p in cache.iterdir() if p.suffix in (".so", ".json")]
    assert not list(cache.glob(".build-*"))


def test_compiler_stopped_by_ctrl_c_is_the_interrupt(cache, monkeypatch):
    monkeypatch.setenv("CC", "sh -c 'kill -INT $$'")
    # a handler here, so the compiler does not inherit an ignored SIGINT (an ignored
    # disposition survives exec: seen in a full suite run, the compiler then exits 0)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            jit_cache.load([toy()])
    finally:
        signal.signal(signal.SIGINT, old)
    assert not list(cache.glob(".build-*"))


def test_folder_not_usable_is_one_error(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("")
    monkeypatch.setenv(jit_cache.ENV_VAR, str(tmp_path / "file" / "jit"))
    with pytest.raises(jit_cache.JitError, match="not usable"):
        jit_cache.load([toy()])


def test_nothing_written_to_the_temporary_folder(cache, tmp_path, monkeypatch):
    systmp = tmp_path / "systmp"
    systmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(systmp))
    monkeypatch.setattr("tempfile.tempdir", None)  # re-read TMPDIR
    jit_cache.load([toy()])
    assert list(systmp.iterdir()) == []


def test_stale_scratch_folders_are_swept(cache):
    cache.mkdir()
    old, new = cache / ".build-old", cache / ".build-new"
    for d in (old, new):
        d.mkdir()
        (d / "topfuel_jit.c").write_text("")
    past = time.time() - 2 * jit_cache.STALE_S
    os.utime(old, (past, past))
    jit_cache.load([toy()])
    assert not old.exists() and new.exists()  # a compile under way is left alone


def test_two_compiles_of_one_key_at_once_leave_a_valid_entry(cache):
    """Without the lock (two machines on a shared folder): both renames land whole."""
    cache.mkdir()
    f = toy()
    key = jit_cache.key_of([f])
    errors: list[BaseException] = []

    def build():
        try:
            jit_cache._compile(cache, key, [f])
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=build) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert jit_cache._vouched(cache, key) is not None
    np.testing.assert_array_equal(evaluate(jit_cache.load([f])[0]), evaluate(f))


CHILD = """
import json
import casadi as ca
from model import jit_cache
calls = []
real = jit_cache._compile
jit_cache._compile = lambda *a: calls.append(1) or real(*a)
x, p = ca.SX.sym("x", 3), ca.SX.sym("p")
f = ca.Function("f", [x, p], [ca.sin(x) * p * 2.0 + ca.exp(x[0])], ["x", "p"], ["y"])
(ext,) = jit_cache.load([f])
print(json.dumps({"compiles": len(calls), "y": ext([0.3, -1.2, 2.0], 1.5).full().ravel().tolist()}))
"""


def test_processes_at_once_on_an_empty_cache(cache):
    """One compiles, the other waits for it and loads its library."""
    env = {**os.environ, jit_cache.ENV_VAR: str(cache)}
    procs = [subprocess.Popen([sys.executable, "-c", CHILD], cwd=ROOT, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    res = [json.loads(o[0]) for o in outs]
    assert sorted(r["compiles"] for r in res) == [0, 1]
    for r in res:
        np.testing.assert_array_equal(r["y"], evaluate(toy()))
