"""Timers grouped by the finger releases that show their bleed (tuner/identify/timers_seen)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import expit

from tuner.identify import timers_seen as ts


def _steps(t, at, counts):
    """A released-finger count stepping up by ``counts`` at the times ``at`` (smoothed)."""
    f = np.zeros_like(t)
    for a, c in zip(at, counts, strict=True):
        f += c * expit((t - a) / 0.002)
    return f


def test_release_times_merge_fingers_that_let_go_together():
    t = np.linspace(0.0, 3.0, 3001)
    f = _steps(t, [0.93, 1.75, 2.16], [9, 1, 1])
    ev = ts.release_times_s(t, f)
    assert len(ev) == 3
    assert np.allclose(ev, [0.93, 1.75, 2.16], atol=0.01)
    assert ts.release_times_s(t, np.zeros_like(t)) == []


NAMES = [f"setup.timers.fire_s[{k}]" for k in range(1, 7)] + ["car.aero.drag_coefficient"]


def test_groups_follow_the_releases_and_the_mean_is_what_is_known():
    values = np.array([0.50, 0.88, 1.25, 1.59, 1.93, 2.22, 0.6])
    cov = np.diag([0.0105**2] * 6 + [1e-4])
    cov[0, 1] = cov[1, 0] = -0.0105**2 * 0.99  # only the sum of 1 and 2 is seen
    gs = ts.groups(NAMES, values, cov, {None: [0.93, 1.75, 2.16]})
    assert [g.numbers for g in gs] == [(1, 2), (3, 4), (5,), (6,)]
    first = gs[0]
    assert first.after_s is None and first.before_s == 0.93 and first.seen
    assert first.mean_se_s < 0.1 * first.each_se_s  # anti-correlated: the mean is pinned
    assert np.allclose(first.weights, [0.5, 0.5])
    assert not gs[-1].seen  # fires after the last release
    text = ts.sentences(gs)
    assert len(text) == 3  # the two pairs and the unseen one; a lone seen timer says nothing
    assert "timers 1 and 2 both fire before the first finger lets go (0.93 s)" in text[0]
    assert "combined bleed" in text[0]
    assert "timer 6 fires after the last finger release" in text[2]


def test_every_timer_seen_alone_gives_no_warning():
    values = np.array([0.5, 0.9, 1.3, 1.7, 2.1, 2.5, 0.6])
    gs = ts.groups(NAMES, values, np.eye(7) * 1e-6, {None: [0.7, 1.1, 1.5, 1.9, 2.3, 2.7]})
    assert all(len(g.numbers) == 1 and g.seen for g in gs)
    assert ts.sentences(gs) == []


def test_runs_of_a_joint_fit_are_grouped_by_their_own_releases():
    names = ["a:setup.timers.fire_s[1]", "a:setup.timers.fire_s[2]",
             "b:setup.timers.fire_s[1]", "b:setup.timers.fire_s[2]"]
    values = np.array([0.5, 0.8, 0.5, 0.8])
    gs = ts.groups(names, values, np.eye(4) * 1e-4, {"a": [0.9], "b": [0.6, 0.9]})
    assert [(g.run, g.numbers) for g in gs] == [("a", (1, 2)), ("b", (1,)), ("b", (2,))]
    text = ts.sentences(gs)
    assert len(text) == 1 and text[0].startswith("run a: timers 1 and 2")


def test_best_weights_lean_on_the_better_known_timer():
    w = ts.best_weights(np.diag([1.0, 4.0]))
    assert np.allclose(w, [0.8, 0.2])
    assert np.allclose(ts.best_weights(np.zeros((2, 2))), [0.5, 0.5])


def test_the_report_explains_the_timer_groups_in_sentences():
    from types import SimpleNamespace

    from tuner.identify.explain import confounded_sentences

    gs = ts.groups(NAMES[:2], np.array([0.5, 0.8]), np.eye(2) * 1e-4, {None: [0.9]})
    res = SimpleNamespace(names=NAMES[:2], corr=np.eye(2), warnings=ts.sentences(gs))
    text = confounded_sentences(res)
    assert len(text) == 1 and text[0].startswith("Timers 1 and 2 both fire before")


def test_jet_flows_go_with_the_area_and_the_root_of_the_pressure():
    t = np.array([0.0, 2.0])
    p = np.array([1.0e6, 1.0e6])
    f = ts.jet_flows([0.5, 1.0], [0.2e-3, 0.4e-3], t, p)
    assert f[1] / f[0] == pytest.approx(4.0)  # twice the diameter
    f = ts.jet_flows([0.0, 2.0], [0.2e-3, 0.2e-3], t, np.array([1.0e6, 4.0e6]))
    assert f[1] / f[0] == pytest.approx(2.0)  # four times the pressure


def test_a_group_weighs_its_timers_by_their_jets_flows_when_given():
    names = ["setup.timers.fire_s[1]", "setup.timers.fire_s[2]"]
    values = np.array([0.50, 0.80])
    cov = np.diag([1e-4, 4e-4])  # the covariance alone would weigh 0.8 / 0.2
    rel = {None: [0.9]}
    g, = ts.groups(names, values, cov, rel, flow=np.array([1.0, 4.0]))
    assert g.weights == pytest.approx((0.2, 0.8))
    g0, = ts.groups(names, values, cov, rel)  # control: without flows, the covariance's
    assert g0.weights == pytest.approx((0.8, 0.2))
