"""The runs of a joint fit simulated in parallel: one forked worker process per core, each
owning some of the runs.

A joint fit's simulations and sensitivity Jacobians are per run and independent (the runs
share only parameters), so worker ``k`` of ``n`` simulates runs ``k, k + n, ...`` and keeps
each run's last trajectory, along which it integrates that run's sensitivities when the
Jacobian at the same point is asked for; only residual rows, mesh states and Jacobian rows
travel back. The workers are forked after the problem is built: they share its functions
and compiled libraries and pickle nothing of CasADi. They ignore Ctrl-C (the fit stops them);
a worker that dies, or whose step raises, leaves the pool, and its runs go on in this
process.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import traceback
from collections.abc import Iterator

import numpy as np

from . import polish
from .problem import Problem


def usable_workers(n_runs: int, requested: int | None = None) -> int:
    """How many worker processes a fit of ``n_runs`` runs would use: one per core (or
    ``requested``), at most one per run; 0 (run in this process) for one run, one core, a
    daemonic process (a Dask worker may not fork children) or a platform without fork."""
    cores = requested if requested is not None else (os.cpu_count() or 1)
    if (n_runs < 2 or cores < 2 or mp.current_process().daemon
            or "fork" not in mp.get_all_start_methods()):
        return 0
    return min(cores, n_runs)


@contextlib.contextmanager
def attached(prob: Problem, workers: int) -> Iterator[RunPool | None]:
    """``prob`` with its runs simulated by ``workers`` processes for the block (none: as
    before); the workers are stopped after, however the block ends."""
    if workers < 2:
        yield None
        return
    pool = RunPool(prob, workers)
    prob.extras["run_pool"] = pool
    done = False
    try:
        yield pool
        done = True
    finally:
        prob.extras.pop("run_pool", None)
        pool.close(wait=done)  # interrupted or failed: the workers are killed at once


def _serve(prob: Problem, conn, runs: list[int]) -> None:
    """A worker's loop: ("sim", z, sharp, keep) -> per run simulate_run without the
    trajectory; ("jac", z, sharp, keep, B) -> per run jacobian_rows along the trajectory kept
    at that point (``keep``: per run its horizon, ``polish.horizon``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    kept: dict[int, tuple[bytes, np.ndarray]] = {}
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg[0] == "stop":
            return
        try:
            op, z, sharp, keep = msg[:4]
            key = z.tobytes() + sharp.tobytes() + repr(keep).encode()
            out = []
            for r in runs:
                if op == "sim" or kept.get(r, (None,))[0] != key:
                    part = polish.simulate_run(prob, r, z, sharp, keep[r])
                    if part is None:
                        kept.pop(r, None)
                        out.append(None)
                        continue
                    kept[r] = (key, part[3])
                    if op == "sim":
                        out.append(part[:3])
                        continue
                out.append(polish.jacobian_rows(prob, r, z, sharp, kept[r][1], msg[4],
                                                keep[r]))
            conn.send(("ok", out))
        except Exception:  # noqa: BLE001 - the parent reports it
            conn.send(("error", traceback.format_exc().strip().splitlines()[-1]))


class RunPool:
    """Worker processes that simulate the runs of ``prob`` (see the module's docstring)."""

    def __init__(self, prob: Problem, workers: int):
        z0 = np.zeros(prob.n_z)
        for r in range(len(prob.runs)):  # the integrators built once, before the fork
            _ = polish._run_sim(prob, r, z0).integ
        ctx = mp.get_context("fork")
        n_runs = len(prob.runs)
        self.prob = prob
        self.owned = [list(range(k, n_runs, workers)) for k in range(workers)]
        self.conns, self.procs = [], []
        for runs in self.owned:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(prob, child, runs), daemon=True)
            proc.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(proc)
        self.alive = [True] * workers
        self.errors: list[str] = []  # what the retired workers said

    def _retire(self, k: int) -> None:
        """Worker ``k`` leaves the pool (killed); this process does its runs from now on."""
        self.alive[k] = False
        with contextlib.suppress(OSError):
            self.conns[k].close()
        if self.procs[k].is_alive():
            self.procs[k].kill()
        self.procs[k].join()

    def _ask(self, msg: tuple) -> list:
        """Per run (in run order) what the workers answer to ``msg``; the runs of a worker
        that died are done here."""
        for k, conn in enumerate(self.conns):
            if self.alive[k]:
                try:
                    conn.send(msg)
                except OSError:
                    self.alive[k] = False
        out: list = [None] * len(self.prob.runs)
        for k, conn in enumerate(self.conns):
            answer = None
            if self.alive[k]:
                try:
                    answer = conn.recv()
                except (EOFError, OSError):
                    self.alive[k] = False
            if answer is not None and answer[0] == "error":  # its state is not to be trusted:
                self.errors.append(answer[1])  # retired, and its runs done here (where a
                self._retire(k)                # failure of the run itself raises in full)
                answer = None
            if answer is None:
                answer = ("ok", [self._here(msg, r) for r in self.owned[k]])
            for r, part in zip(self.owned[k], answer[1], strict=True):
                out[r] = part
        return out

    def _here(self, msg: tuple, r: int):
        part = polish.simulate_run(self.prob, r, msg[1], msg[2], msg[3][r])
        if part is None or msg[0] == "sim":
            return None if part is None else part[:3]
        return polish.jacobian_rows(self.prob, r, msg[1], msg[2], part[3], msg[4], msg[3][r])

    def simulate(self, z: np.ndarray, sharp: np.ndarray, keep: list[int | None]) -> list:
        """Per run (data rows, mesh states, sample states, None), or None where it failed;
        run r over its first ``keep[r]`` samples (None: to its end)."""
        parts = self._ask(("sim", np.asarray(z, float), np.asarray(sharp, float), keep))
        return [None if p is None else (*p, None) for p in parts]

    def jacobian(self, z: np.ndarray, sharp: np.ndarray, B: np.ndarray,
                 keep: list[int | None]) -> list[np.ndarray]:
        """Per run its data rows of dR/dz B at ``z`` (where ``simulate`` was last called
        with the same ``keep``)."""
        rows = self._ask(("jac", np.asarray(z, float), np.asarray(sharp, float), keep, B))
        if any(r is None for r in rows):
            raise RuntimeError("a run's simulation failed at a point it had simulated")
        return rows

    def close(self, wait: bool = True) -> None:
        """Stop the workers: asked to (``wait``), else killed (one may be mid-answer)."""
        for k, conn in enumerate(self.conns):
            with contextlib.suppress(OSError):
                if self.alive[k] and wait:
                    conn.send(("stop",))
                conn.close()
        for proc in self.procs:
            proc.join(timeout=2.0 if wait else 0.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
