"""What the log cannot show of the timers is given back to the prior
(tuner/identify/timers_seen.py ``widen_unseen``): closed-form checks on a small posterior."""

import numpy as np
import pytest

from tuner.identify.timers_seen import TimerGroup, widen_unseen

PRIOR_SD = np.array([0.5, 0.15, 0.15, 0.15])  # a clutch level, then timers 1-3 (z units)
MEAN = np.array([0.0, 1.0, 1.0, 0.0]) / np.sqrt(2.0)  # timers 1-2's mean
SPLIT = np.array([0.0, 1.0, -1.0, 0.0]) / np.sqrt(2.0)  # their split


def _posterior(split_info: float) -> np.ndarray:
    """Data that fixes the clutch level, timers 1-2's mean and timer 3, and (spuriously, as
    the smooth release does near a release) their split with ``split_info``."""
    data = (400.0 * np.outer([1, 0, 0, 0], [1, 0, 0, 0]) + 2500.0 * np.outer(MEAN, MEAN)
            + split_info * np.outer(SPLIT, SPLIT) + 900.0 * np.outer([0, 0, 0, 1], [0, 0, 0, 1])
            + 50.0 * (np.outer([1, 0, 0, 0], MEAN) + np.outer(MEAN, [1, 0, 0, 0])))
    return np.linalg.inv(data + np.diag(1.0 / PRIOR_SD**2))


def _group(params, seen=True, weights=None):
    w = weights or tuple(1.0 / len(params) for _ in params)
    return TimerGroup(None, tuple(params), tuple(params), None, 1.0 if seen else None, w,
                      0.0, 0.0)


def _var(cov, v):
    return float(v @ cov @ v)


def test_a_split_the_log_cannot_see_gets_the_priors_width_back():
    cov = _posterior(split_info=2000.0)
    prior_var = 0.15**2
    # control: the posterior as it comes claims the split to 0.02 z (2 ms)
    assert _var(cov, SPLIT) < 0.05 * prior_var
    wide = widen_unseen(cov, [_group([1, 2]), _group([3])], PRIOR_SD)
    assert _var(wide, SPLIT) == pytest.approx(prior_var, rel=1e-9)
    # what the log does show is untouched: the mean, timer 3, the clutch level
    for v in (MEAN, np.eye(4)[3], np.eye(4)[0]):
        assert _var(wide, v) == pytest.approx(_var(cov, v), rel=1e-9)


def test_never_narrower_than_the_posterior():
    cov = _posterior(split_info=0.0)  # the data says nothing of the split: prior already
    wide = widen_unseen(cov, [_group([1, 2])], PRIOR_SD)
    rng = np.random.default_rng(1)
    for v in rng.normal(size=(50, 4)):
        assert _var(wide, v) >= _var(cov, v) * (1 - 1e-9)
    assert wide == pytest.approx(cov, rel=1e-9, abs=1e-12)


def test_the_split_follows_the_groups_weights():
    cov = _posterior(split_info=2000.0)
    w = (0.2, 0.8)  # the second jet four times the flow: the log fixes 0.2 t1 + 0.8 t2
    wide = widen_unseen(cov, [_group([1, 2], weights=w)], PRIOR_SD)
    null = np.array([0.0, 0.8, -0.2, 0.0]) / np.hypot(0.8, 0.2)  # keeps 0.2 t1 + 0.8 t2
    assert _var(cov, null) < 0.2 * 0.15**2  # control
    # (at least the prior's: the data's mean is not along the weights, so a little more)
    assert _var(wide, null) == pytest.approx(0.15**2, rel=1e-3)


def test_a_timer_after_the_last_release_is_the_sheets_alone():
    cov = _posterior(split_info=2000.0)
    wide = widen_unseen(cov, [_group([3], seen=False)], PRIOR_SD)
    assert _var(cov, np.eye(4)[3]) < 0.1 * 0.15**2  # control
    assert _var(wide, np.eye(4)[3]) == pytest.approx(0.15**2, rel=1e-9)


def test_a_timer_alone_between_releases_is_left_as_the_data_says():
    cov = _posterior(split_info=2000.0)
    assert widen_unseen(cov, [_group([3])], PRIOR_SD) is cov
