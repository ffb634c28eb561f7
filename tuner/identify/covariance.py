"""Gauss-Newton covariance of the free parameters at the optimum.

The states are eliminated through the equality constraints (dX/dz = -G_X^-1 G_z), so the
reduced Jacobian of the weighted residuals is J = R_z + R_X dX/dz, and cov(z) = (J^T J)^-1 with
the prior and smoothness rows included (a Laplace posterior). The data-only information
matrix J_d^T J_d tells which directions the data cannot separate.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .problem import Problem


@dataclass
class Covariance:
    cov_z: np.ndarray  # posterior covariance of z
    info_data: np.ndarray  # data-only Fisher information in z
    J_z: np.ndarray  # reduced Jacobian of the data residuals (n_data x n_z)

    @property
    def sd_z(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.cov_z), 0.0, None))

    @property
    def corr(self) -> np.ndarray:
        sd = self.sd_z
        with np.errstate(invalid="ignore", divide="ignore"):
            c = self.cov_z / np.outer(sd, sd)
        return np.nan_to_num(c)


def _to_scipy(M: ca.DM) -> sp.csc_matrix:
    M = ca.sparsify(M) if not isinstance(M, ca.DM) else M
    rows, cols = M.sparsity().get_triplet()
    return sp.csc_matrix((np.asarray(M.nonzeros()), (rows, cols)), shape=M.shape)


def reduced_jacobian(prob: Problem, w: np.ndarray, sharp: np.ndarray) -> np.ndarray:
    """dR/dz (all residual rows: data, prior, smoothness) with the states eliminated through
    the collocation equations at ``w``: J = R_z - R_X G_X^-1 G_z."""
    from .solve import constraint_jacobian, residual_jacobian

    ex = prob.extras
    eq_rows = np.flatnonzero(prob.g_eq)
    if "jac_g" not in ex:
        ex["jac_g"] = constraint_jacobian(prob)
    if "jac_R" not in ex:
        ex["jac_R"] = ca.Function("jac_R", [ex["w"], ex["sharp"]], [residual_jacobian(prob)])
    JG = _to_scipy(ex["jac_g"](w, sharp)[1]).tocsr()[eq_rows]
    JR = _to_scipy(ex["jac_R"](w, sharp))
    nz = prob.n_z
    GX, Gz = JG[:, nz:].tocsc(), JG[:, :nz].toarray()
    RX, Rz = JR[:, nz:].tocsr(), JR[:, :nz].toarray()
    dXdz = -spla.splu(GX).solve(Gz)
    return Rz + RX @ dXdz


def covariance(prob: Problem, w: np.ndarray, sharp: np.ndarray,
               J: np.ndarray | None = None) -> Covariance:
    """The Laplace posterior covariance (J^T J)^-1 from the reduced Jacobian ``J`` (computed
    at ``w`` when not given)."""
    if J is None:
        J = reduced_jacobian(prob, w, sharp)
    info = J.T @ J
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(info)
    Jd = J[: prob.n_data]
    return Covariance(cov, Jd.T @ Jd, Jd)


def inseparable(cov: Covariance, names: list[str], prior_sd: np.ndarray,
                shrink: float = 0.5, corr_limit: float = 0.95,
                cond_limit: float = 1e8) -> tuple[list[str], list[str], list[tuple[str, str]]]:
    """(not informed by the data, near-singular directions, highly correlated pairs).

    Not informed: the posterior sd is more than ``shrink`` of the prior sd (the prior, not the
    data, sets the value). Near-singular: the largest members of the eigenvectors of the
    data-only information whose eigenvalue is below max / ``cond_limit`` (after scaling each
    parameter to its prior sd)."""
    sd = cov.sd_z
    weak = [n for n, s, s0 in zip(names, sd, prior_sd, strict=True) if s > shrink * s0]
    D = np.diag(prior_sd)
    F = D @ cov.info_data @ D
    ev, V = np.linalg.eigh(F)
    top = max(ev.max(), 1e-300)
    sing = []
    for k in np.flatnonzero(ev < top / cond_limit):
        v = np.abs(V[:, k])
        for i in np.argsort(-v)[:3]:
            if v[i] > 0.3 and names[i] not in sing:
                sing.append(names[i])
    c = cov.corr
    pairs = [(names[i], names[j]) for i in range(len(names)) for j in range(i + 1, len(names))
             if abs(c[i, j]) > corr_limit]
    return weak, sing, pairs
