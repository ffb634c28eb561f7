"""The priors as residual rows (tuner/identify/problem.prior_rows): each node keeps its sd, and
the friction table's nodes share a common level."""

from __future__ import annotations

import numpy as np

import model
from tuner.identify import problem


def _free(groups):
    ps = model.ParameterSet.load()
    lay, _ = model.build_layout(ps)
    return problem.make_free(groups, ps, lay)


def test_marginal_sds_unchanged_and_the_table_shares_its_level():
    free = _free(["clutch_mu", "aero"])
    W = problem.prior_rows(free)
    cov = np.linalg.inv(W.T @ W)
    sd = np.array([f.prior_sd for f in free])
    assert np.allclose(np.sqrt(np.diag(cov)), sd)
    mu = [k for k, f in enumerate(free) if f.group == "clutch_mu"]
    other = [k for k, f in enumerate(free) if f.group != "clutch_mu"]
    corr = cov / np.outer(sd, sd)
    block = corr[np.ix_(mu, mu)][~np.eye(len(mu), dtype=bool)]
    assert np.allclose(block, problem.MU_LEVEL_SHARE**2)
    assert np.allclose(corr[np.ix_(mu, other)], 0.0)
    # the level: the table's mean is known to about the node's sd, not sd / sqrt(n)
    v = np.zeros(len(free))
    v[mu] = 1.0 / len(mu)
    level_sd = float(np.sqrt(v @ cov @ v))
    assert level_sd > 0.8 * sd[mu[0]]
    # control: independent nodes (the former prior) pin the level five times tighter
    indep = np.diag(sd**2)
    assert float(np.sqrt(v @ indep @ v)) < 0.25 * level_sd


def test_without_the_table_the_priors_are_diagonal():
    free = _free(["aero", "timers"])
    W = problem.prior_rows(free)
    assert np.allclose(W, np.diag([1.0 / f.prior_sd for f in free]))
