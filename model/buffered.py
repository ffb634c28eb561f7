"""A CasADi function evaluated into preallocated numpy arrays (``Function.buffer``).

Calling a CasADi function from Python converts every input to a DM and every output back
through Python lists of floats: for a run's integrator and its outputs that is 2-3 ms of a
20 ms run, and for the fit's mapped sensitivity functions more than the evaluation itself.
``Buffered`` evaluates in place: inputs are copied into numpy arrays the function reads,
outputs are the nonzeros it writes (dense outputs: the matrix in column-major order).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class Buffered:
    """``f`` with numpy buffers for all its inputs and outputs."""

    def __init__(self, f: ca.Function):
        self.f = f
        self.buf, self.ev = f.buffer()
        self.ins = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.outs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.ins):
            self.buf.set_arg(i, a)
        for i, a in enumerate(self.outs):
            self.buf.set_res(i, a)
        self._where: dict[int, np.ndarray] = {}

    def evaluate(self, *args, **named) -> None:
        """Evaluate at the inputs (in order, or by name; inputs not given keep their last
        values, zero at first); the outputs are then in ``outs`` (``out``)."""
        if len(args) > len(self.ins):
            raise TypeError(f"{self.f.name()}: {len(args)} inputs for {len(self.ins)}")
        pairs = [*enumerate(args), *((self.f.index_in(k), v) for k, v in named.items())]
        for i, v in pairs:
            flat = np.ravel(np.asarray(v, float), order="F")
            if flat.size != self.ins[i].size:
                raise ValueError(f"{self.f.name()} input {self.f.name_in(i)}: {flat.size} "
                                 f"values for {self.ins[i].size}")
            self.ins[i][:] = flat
        self.ev()
        if self.buf.ret() != 0:
            raise RuntimeError(f"{self.f.name()}: the evaluation failed "
                               f"(return code {self.buf.ret()})")

    def out(self, name: str | int) -> np.ndarray:
        """An output as a dense (rows x cols) array (a copy; a sparse one's structural zeros
        are zeros)."""
        i = name if isinstance(name, int) else self.f.index_out(name)
        shape = self.f.size_out(i)
        if self.f.nnz_out(i) == shape[0] * shape[1]:
            return self.outs[i].reshape(shape, order="F").copy()
        if i not in self._where:  # the nonzeros' column-major positions, found once
            rows, cols = (np.asarray(v, dtype=np.int64)
                          for v in self.f.sparsity_out(i).get_triplet())
            self._where[i] = rows + cols * shape[0]
        dense = np.zeros(shape[0] * shape[1])
        dense[self._where[i]] = self.outs[i]
        return dense.reshape(shape, order="F")
