"""Gauss-Newton covariance of the free parameters at the optimum.

The states are eliminated through the equality constraints (dX/dz = -G_X^-1 G_z), so the
reduced Jacobian of the weighted residuals is J = R_z + R_X dX/dz, and cov(z) = (J^T J)^-1 with
the prior and smoothness rows included (a Laplace posterior). The data-only information
matrix J_d^T J_d tells which directions the data cannot separate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .problem import Problem


@dataclass
class ChannelFit:
    """Goodness of fit of one channel of one run, and what it does to the uncertainty."""

    run: str
    channel: str
    rms_sigma: float  # residual RMS over the fit's sigma
    lag1: float  # lag-1 autocorrelation of the residuals (0 for white noise)
    inflation: float  # variance factor applied to this channel's information

    def line(self) -> str:
        return (f"{self.run} {self.channel}: RMS {self.rms_sigma:.2f} sigma, lag-1 "
                f"correlation {self.lag1:+.2f}, information / {self.inflation:.1f}")


@dataclass
class Covariance:
    cov_z: np.ndarray  # posterior covariance of z
    info_data: np.ndarray  # data-only Fisher information in z
    J_z: np.ndarray  # reduced Jacobian of the data residuals (n_data x n_z)
    channels: list[ChannelFit] = field(default_factory=list)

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


MAX_LAG1 = 0.98


def channel_fits(prob: Problem, R: np.ndarray) -> list[ChannelFit]:
    """Per run and channel: the residual RMS in sigmas, the lag-1 autocorrelation of the
    residuals in time order, and the variance inflation that makes the information honest
    when the residuals are not the white noise the sigma assumes [ours]:
        kappa = max(1, RMS^2) x max(1, (1 + rho) / (1 - rho))
    the first factor for a misfit beyond the sigma, the second for residuals correlated in
    time (model error: for AR(1) residuals the information of n samples is that of
    n (1 - rho) / (1 + rho) independent ones)."""
    out = []
    for d, c, r, _ in prob.channel_residuals(R):
        if len(r) < 3:
            continue
        rms2 = float(np.mean(r**2))
        rc = r - r.mean()
        den = float(rc @ rc)
        rho = float(rc[:-1] @ rc[1:] / den) if den > 0 else 0.0
        rho = min(max(rho, -0.5), MAX_LAG1)
        kappa = max(1.0, rms2) * max(1.0, (1.0 + rho) / (1.0 - rho))
        out.append(ChannelFit(d.name, d.channels[c], float(np.sqrt(rms2)), rho, kappa))
    return out


def _row_weights(prob: Problem, variance: dict[tuple[str, str], float]) -> np.ndarray:
    """1 / sqrt(variance factor) per data row, the factor given per (run, channel) (1 where
    not given)."""
    parts = []
    for rn in prob.runs:
        nch = rn.data.y.shape[0]
        v = np.array([variance.get((rn.data.name, c), 1.0) for c in rn.data.channels])
        parts.append(1.0 / np.sqrt(v[rn.obs_idx % nch]))
    return np.concatenate(parts)


HAC_BANDWIDTH_S = 0.3  # [ours] model errors here last a few tenths of a second (a finger
# release, the lock-up knee): scores this far apart in time are taken as correlated


def score_covariance(prob: Problem, J: np.ndarray, R: np.ndarray,
                     bandwidth_s: float = HAC_BANDWIDTH_S) -> np.ndarray:
    """The long-run covariance of the data scores s_k = sum over the channels of sample k of
    J_row r_row (Newey-West, Bartlett weights over +- ``bandwidth_s``): what the residuals
    actually are, white noise of any level or model error correlated in time."""
    nz = J.shape[1]
    omega = np.zeros((nz, nz))
    for rn in prob.runs:
        nch = rn.data.y.shape[0]
        n_samp = rn.data.y.shape[1]
        rows = slice(rn.r_start, rn.r_start + len(rn.obs_idx))
        contrib = J[rows] * R[rows][:, None]
        S = np.zeros((n_samp, nz))
        np.add.at(S, rn.obs_idx // nch, contrib)
        dt = float(np.median(np.diff(rn.data.t_s))) if n_samp > 1 else 1.0
        L = max(0, int(round(bandwidth_s / dt)))
        omega += S.T @ S
        for lag in range(1, min(L, n_samp - 1) + 1):
            wl = 1.0 - lag / (L + 1.0)
            C = S[lag:].T @ S[:-lag]
            omega += wl * (C + C.T)
    return omega


def covariance(prob: Problem, w: np.ndarray, sharp: np.ndarray,
               J: np.ndarray | None = None, R: np.ndarray | None = None) -> Covariance:
    """The posterior covariance of the free parameters from the reduced Jacobian ``J``
    (computed at ``w`` when not given).

    Without residuals: the Laplace posterior (J^T J)^-1, priors included, which trusts the
    sigmas. With the residuals ``R`` at the optimum: the sandwich H^-1 (Omega + P) H^-1, with
    H = J^T J (data and priors), P the priors' and smoothness' precision and Omega the
    long-run covariance of the data scores (``score_covariance``): it equals the Laplace
    posterior when the residuals are white at the sigmas, shrinks when the logger is quieter
    than the sigmas, and widens where the model misfits in a way correlated over time; never
    narrower than the Laplace posterior with each channel's sigma set to its residual RMS
    (``psd_max``)."""
    if J is None:
        J = reduced_jacobian(prob, w, sharp)
    info = J.T @ J
    try:
        H_inv = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        H_inv = np.linalg.pinv(info)
    Jd = J[: prob.n_data]
    fits: list[ChannelFit] = []
    cov = H_inv
    if R is not None:
        fits = channel_fits(prob, R)
        Jp = J[prob.n_data:]
        omega = score_covariance(prob, J, R)
        sandwich = H_inv @ (omega + Jp.T @ Jp) @ H_inv
        cov = psd_max(_scaled_laplace(prob, J, fits), 0.5 * (sandwich + sandwich.T))
    return Covariance(cov, Jd.T @ Jd, Jd, fits)


def _scaled_laplace(prob: Problem, J: np.ndarray, fits: list[ChannelFit]) -> np.ndarray:
    """The Laplace posterior with each channel's sigma replaced by its residual RMS (the
    noise the fit actually sees, estimated from all of the channel's samples)."""
    Jw = J.copy()
    Jw[: prob.n_data] *= _row_weights(
        prob, {(f.run, f.channel): max(f.rms_sigma**2, 1e-6) for f in fits})[:, None]
    info = Jw.T @ Jw
    try:
        return np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(info)


def psd_max(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A covariance at least as wide as both ``A`` (positive definite) and ``B`` in every
    direction: in the basis where A = I and B is diagonal, the larger variance of the two.
    The sandwich alone estimates the information of a parameter seen at a few samples (a
    timer whose release follows it closely) from those few residuals, and came out 10x
    too narrow on smooth-model runs with white noise (timer 3 of the default setup: 0.07
    ms against 0.7 ms from the sigmas, errors of 0.1-2.1 ms over 12 noise seeds) [ours,
    measured 2026-12-17]."""
    from scipy.linalg import eigh

    try:
        lam, W = eigh(0.5 * (B + B.T), 0.5 * (A + A.T))  # W' A W = I, W' B W = diag(lam)
    except np.linalg.LinAlgError:
        return B
    Wi = np.linalg.inv(W)
    out = Wi.T @ np.diag(np.maximum(lam, 1.0)) @ Wi
    return 0.5 * (out + out.T)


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
