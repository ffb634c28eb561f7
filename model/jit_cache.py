"""Compiled CasADi functions cached on disk: C is generated and compiled once per machine, and
later processes load the library in milliseconds.

An entry is a library ``<key>.<checksum>.so`` and its sidecar ``<key>.json`` holding the key
and the library's SHA-256. The key hashes the serialized functions (the expression graphs),
the CasADi version, the platform, the compiler command and its flags. An entry is loaded only
when its sidecar vouches for it; a missing, truncated or foreign one, or one that fails to
load, is compiled again. Compilation happens in a scratch folder inside the cache folder (the
compiler's own temporary files too) and its results are renamed into place, so two processes
compiling the same key both end with a valid library, and nothing is left in the system's
temporary folder.

The folder is ``$TOPFUEL_JIT_CACHE`` if set, else ``$XDG_CACHE_HOME/topfuel-tuner/jit``, else
``~/.cache/topfuel-tuner/jit``. The compiler is ``$CC`` if set, else ``gcc``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import casadi as ca

try:
    import fcntl
except ImportError:  # not POSIX: no lock, the renames alone keep entries whole
    fcntl = None

ENV_VAR = "TOPFUEL_JIT_CACHE"
FLAGS = ("-O1", "-pipe", "-fPIC", "-shared", "-ffp-contract=off")  # no FMA: as interpreted
FORMAT = 1  # bump when the layout of an entry changes
STALE_S = 3600.0  # a scratch folder this old belongs to a compile that was killed
_SOURCE = "topfuel_jit"  # fixed file names: the same source gives the same library bytes


class JitError(RuntimeError):
    """No library: no C compiler, a compile that failed, or a cache folder not writable."""


def cache_dir() -> Path:
    """Where the compiled libraries live (``TOPFUEL_JIT_CACHE`` overrides)."""
    if os.environ.get(ENV_VAR):
        return Path(os.environ[ENV_VAR]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "topfuel-tuner" / "jit"


def compiler() -> str:
    """The compiler command (``$CC`` may hold arguments, such as ``ccache gcc``)."""
    return os.environ.get("CC") or "gcc"


def key_of(functions: Sequence[ca.Function], tag: str = "") -> str:
    """The cache key of ``functions`` (and ``tag``) with this CasADi, platform and compiler."""
    h = hashlib.sha256()
    for part in (f"format {FORMAT}", tag, ca.CasadiMeta.version(), sys.platform,
                 platform.machine(), compiler(), " ".join(FLAGS)):
        h.update(part.encode() + b"\0")
    for f in functions:
        h.update(f.serialize().encode() + b"\0")
    return h.hexdigest()[:32]


def load(functions: Sequence[ca.Function], build: Callable[[], Sequence[ca.Function]] | None = None,
         *, tag: str = "", check: Callable[[list[ca.Function]], object] | None = None
         ) -> list[ca.Function]:
    """``functions`` compiled: externals of the same names and signatures, from the cached
    library of their key. On a miss the library is compiled from ``build()`` (default
    ``functions``): everything it should hold, such as the derivatives a solver looks up by
    name. ``check`` may raise ``RuntimeError`` when the loaded functions will not do; an entry
    that fails to load or to pass is compiled again, once. Raises ``JitError``."""
    key = key_of(functions, tag)
    path: Path | None = None
    error = ""
    for _attempt in range(2):
        path = library(key, build or (lambda: functions), reject=path)
        try:
            return _loaded(path, functions, check)
        except RuntimeError as exc:
            error = (str(exc).strip() or type(exc).__name__).splitlines()[-1]
    raise JitError(f"the compiled library {path} does not load: {error}")


def library(key: str, build: Callable[[], Sequence[ca.Function]], *,
            reject: Path | None = None) -> Path:
    """The library of ``key``: the cached one if its sidecar vouches for it (and it is not
    ``reject``, one that failed to load), else ``build()``'s functions compiled into place.
    One process compiles a key at a time (a file lock); the others wait, then load its work."""
    folder = cache_dir()
    found = _vouched(folder, key)
    if found is not None and found != reject:
        return found
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with _locked(folder / f"{key}.lock"):
            found = _vouched(folder, key)  # compiled meanwhile by another process?
            if found is not None and found != reject:
                return found
            _sweep(folder)
            return _compile(folder, key, build())
    except OSError as exc:
        raise JitError(f"the JIT cache folder {folder} is not usable: {exc}") from None


def _loaded(path: Path, functions: Sequence[ca.Function],
            check: Callable[[list[ca.Function]], object] | None) -> list[ca.Function]:
    out = [ca.external(f.name(), str(path)) for f in functions]
    bad = [f.name() for f, e in zip(functions, out, strict=True) if not _same_io(f, e)]
    if bad:
        raise RuntimeError(f"{', '.join(bad)}: not the signature asked for")
    if check is not None:
        check(out)
    return out


def _same_io(a: ca.Function, b: ca.Function) -> bool:
    return (a.name_in() == b.name_in() and a.name_out() == b.name_out()
            and all(a.sparsity_in(i) == b.sparsity_in(i) for i in range(a.n_in()))
            and all(a.sparsity_out(i) == b.sparsity_out(i) for i in range(a.n_out())))


def _vouched(folder: Path, key: str) -> Path | None:
    """The library the entry's sidecar names, if the sidecar is of this key and the library's
    bytes have its checksum. Named by its checksum, so that a library rebuilt in a process
    never has the path of one that process loaded before (``dlopen`` would return that)."""
    try:
        meta = json.loads((folder / f"{key}.json").read_text())
        so = folder / _library_name(key, meta["sha256"])
        digest = hashlib.sha256(so.read_bytes()).hexdigest()
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return so if meta.get("key") == key and meta["sha256"] == digest else None


def _library_name(key: str, sha256: str) -> str:
    if not (isinstance(sha256, str) and sha256.isalnum()):
        raise ValueError("not a checksum")
    return f"{key}.{sha256[:16]}.so"


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    with open(path, "a") as fh:  # released when closed, or when the process dies
        if fcntl is not None:
            fcntl.flock(fh, fcntl.LOCK_EX)
        yield


def _sweep(folder: Path) -> None:
    """Remove the scratch folders of compiles killed long ago."""
    for old in folder.glob(".build-*"):
        with contextlib.suppress(OSError):
            if time.time() - old.stat().st_mtime > STALE_S:
                shutil.rmtree(old, ignore_errors=True)


def _compile(folder: Path, key: str, functions: Sequence[ca.Function]) -> Path:
    """Generate C for ``functions``, compile it, rename the library and then its sidecar into
    place (other libraries of the key are removed). Raises ``JitError`` (no compiler, or it
    failed)."""
    scratch = Path(tempfile.mkdtemp(dir=folder, prefix=".build-"))
    try:
        cg = ca.CodeGenerator(f"{_SOURCE}.c", {"with_header": False})
        for f in functions:
            cg.add(f)
        cg.generate(f"{scratch}{os.sep}")
        cmd = [*shlex.split(compiler()), *FLAGS, f"{_SOURCE}.c", "-o", f"{_SOURCE}.so", "-lm"]
        try:
            done = subprocess.run(cmd, cwd=scratch, capture_output=True, text=True,
                                  env={**os.environ, "TMPDIR": str(scratch)})
        except OSError as exc:  # not found, not executable
            raise JitError(f"no C compiler ({compiler()}: {exc.strerror})") from None
        if done.returncode == -signal.SIGINT:  # Ctrl-C reached the compiler: the user's
            raise KeyboardInterrupt              # interrupt, not a compiler that failed
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines()
            raise JitError(f"{compiler()} failed (exit {done.returncode})"
                           + (f": {lines[-1]}" if lines else ""))
        lib = scratch / f"{_SOURCE}.so"
        digest = hashlib.sha256(lib.read_bytes()).hexdigest()
        meta = {"key": key, "sha256": digest, "casadi": ca.CasadiMeta.version(),
                "compiler": compiler(), "flags": FLAGS, "functions": [f.name() for f in functions]}
        (scratch / "meta.json").write_text(json.dumps(meta, indent=1))
        target = folder / _library_name(key, digest)
        os.replace(lib, target)
        os.replace(scratch / "meta.json", folder / f"{key}.json")
        for old in folder.glob(f"{key}.*.so"):
            if old != target:
                with contextlib.suppress(OSError):
                    old.unlink()
        return target
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
