"""The Levenberg-Marquardt loop of the shooting fits (tuner/identify/shooting.py ``lm``) on
a small least-squares problem in place of the simulation: a crawl whose last steps gain
nothing of weight ends it, converged; one whose steps weigh goes on."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from tuner.identify import shooting


@dataclass
class _Free:
    lo: float = -100.0
    hi: float = 100.0
    prior_sd: float = 1.0


class _Prob:
    def __init__(self, n_z: int):
        self.n_z = n_z
        self.free = [_Free() for _ in range(n_z)]


class _Model:
    """R(z) and its Jacobian, counted, in place of ``simulate`` and ``simulated_jacobian``."""

    def __init__(self, resid, jac):
        self.resid, self.jac, self.jacobians_at = resid, jac, []

    def simulate(self, prob, z, sharp, keep=None):
        return self.resid(z), z.copy(), [], []

    def jacobian(self, prob, z, sharp, trajs, basis=None, keep=None):
        self.jacobians_at.append(z.copy())
        return self.jac(z)


@pytest.fixture
def toy(monkeypatch):
    def use(resid, jac):
        m = _Model(resid, jac)
        monkeypatch.setattr(shooting, "simulate", m.simulate)
        monkeypatch.setattr(shooting, "simulated_jacobian", m.jacobian)
        monkeypatch.setattr(shooting, "horizon", lambda prob, mask: None)
        monkeypatch.setattr(shooting, "timers_ok", lambda prob, z: True)
        return m
    return use


def _creep(a: float):
    """R = a sqrt|z - 50|: its Gauss-Newton step overshoots to the mirror point, so the
    steps creep at the trust box's pace, each gaining 0.5 a^2."""
    return (lambda z: np.array([a * np.sqrt(abs(z[0] - 50.0))]),
            lambda z: np.array([[a * 0.5 * np.sign(z[0] - 50.0)
                                 / np.sqrt(max(abs(z[0] - 50.0), 1e-300))]]))


def test_a_crawl_that_gains_nothing_of_weight_ends_the_fit(toy):
    # a step gains 0.5 a^2 = 0.00125: five of them far below a chi-square unit
    m = toy(*_creep(0.05))
    out = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 40, 1e-6, None, None)
    assert out.converged and f"last {shooting.STALL_STEPS} steps" in out.message
    assert out.iterations == shooting.STALL_STEPS
    # its Jacobian (for the covariance) is a true one, taken at the final point
    np.testing.assert_array_equal(m.jacobians_at[-1], out.z)
    np.testing.assert_allclose(out.J, m.jac(out.z))
    stalled = len(m.jacobians_at)
    # control: without the rule the same fit crawls on for many more Jacobians
    m.jacobians_at.clear()
    long = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 40, 1e-6, None, None,
                       stall=False)
    assert "last" not in long.message
    assert len(m.jacobians_at) > 2 * stalled


def test_a_fit_that_gains_more_than_the_stall_gain_is_not_stopped(toy):
    # the same creep with a hundred times the weight: each step gains 12.5
    toy(*_creep(5.0))
    out = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 12, 1e-6, None, None)
    assert "last" not in out.message


def test_a_fit_pressed_against_the_timer_order_is_not_called_converged(toy, monkeypatch):
    # R = z - 50 with a wall at z = 1.2345678 (the timer order, ``timers_ok``): the steps
    # creep up to the wall gaining ever less, but the cost there is far from a minimum
    m = toy(lambda z: np.array([z[0] - 50.0]), lambda z: np.array([[1.0]]))
    monkeypatch.setattr(shooting, "timers_ok", lambda prob, z: z[0] <= 1.2345678)
    out = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 60, 1e-6, None, None)
    assert not out.converged and "last" not in out.message
    assert out.z[0] == pytest.approx(1.2345678, abs=1e-3) and out.cost > 1000.0
    # control: with no wall the same fit reaches its minimum
    monkeypatch.setattr(shooting, "timers_ok", lambda prob, z: True)
    free = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 60, 1e-6, None, None)
    assert free.converged and free.z[0] == pytest.approx(50.0) and len(m.jacobians_at) > 0
