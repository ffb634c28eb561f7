"""A CasADi SX Function as compiled C called through ctypes: the compiled peer of
benchmarks/simulate.py (the right-hand side and its Jacobian as C that CasADi generates,
called from scipy's integrators the way a competent engineer would, with no CasADi call in
the loop).
"""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

_INT = ctypes.c_longlong  # CasADi's generated casadi_int
_PTR = ctypes.POINTER(ctypes.c_double)


def compile_library(functions: list[ca.Function], folder: Path) -> Path:
    """Generate C for ``functions`` into ``folder`` and compile it with gcc -O1."""
    cg = ca.CodeGenerator("peer.c", {"with_header": False})
    for f in functions:
        cg.add(f)
    cg.generate(f"{folder}/")
    so = folder / "peer.so"
    subprocess.run(["gcc", "-O1", "-fPIC", "-shared", "peer.c", "-o", so.name, "-lm"],
                   cwd=folder, check=True, env={"PATH": "/usr/bin:/bin", "TMPDIR": str(folder)})
    return so


class CFunction:
    """``name`` of a compiled library, called with 1-D float64 arrays, one dense output."""

    def __init__(self, lib: ctypes.CDLL, f: ca.Function):
        self._fn = getattr(lib, f.name())
        self._fn.restype = ctypes.c_int
        sz = [_INT() for _ in range(4)]
        getattr(lib, f"{f.name()}_work")(*[ctypes.byref(s) for s in sz])
        n_arg, n_res, n_iw, n_w = (s.value for s in sz)
        self._iw = (_INT * max(n_iw, 1))()
        self._w = (ctypes.c_double * max(n_w, 1))()
        self.inputs = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.output = np.zeros(f.nnz_out(0))
        self._arg = (_PTR * max(n_arg, f.n_in()))(*[a.ctypes.data_as(_PTR) for a in self.inputs])
        self._res = (_PTR * max(n_res, 1))(self.output.ctypes.data_as(_PTR))
        self._shape = f.size_out(0)

    def __call__(self, *args: np.ndarray) -> np.ndarray:
        for buf, a in zip(self.inputs, args, strict=True):
            buf[:] = a
        if self._fn(self._arg, self._res, self._iw, self._w, 0):
            raise RuntimeError("the compiled function failed")
        return self.output.reshape(self._shape, order="F").copy()
