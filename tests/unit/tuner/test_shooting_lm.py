"""The Levenberg-Marquardt loop of the shooting fits (tuner/identify/shooting.py ``lm``) on
small least-squares problems in place of the simulation: its secant (Broyden) Jacobians
save true ones and never decide convergence; a crawl that gains nothing of weight ends it."""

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


def _curved(z):  # a bent valley (Rosenbrock's) and a third, mildly nonlinear row
    return np.array([10.0 * (z[1] - z[0] ** 2), 1.0 - z[0], 0.3 * np.sin(z[0] + z[1])
                     - 0.3 * np.sin(2.0)])


def _curved_jac(z):
    c = 0.3 * np.cos(z[0] + z[1])
    return np.array([[-20.0 * z[0], 10.0], [-1.0, 0.0], [c, c]])


def _fit(toy, secant: int, stall: bool = False):
    m = toy(_curved, _curved_jac)  # (its cost is not in chi-square units: no stall rule)
    out = shooting.lm(_Prob(2), np.array([-1.2, 1.0]), np.zeros(0), np.eye(2), 60, 1e-10,
                      None, None, secant=secant, stall=stall)
    return out, m


def test_secant_jacobians_reach_the_same_minimum_with_fewer_true_ones(toy):
    exact, m0 = _fit(toy, 0)
    sec, m2 = _fit(toy, 2)
    assert exact.converged and sec.converged
    np.testing.assert_allclose(sec.z, [1.0, 1.0], atol=1e-4)
    np.testing.assert_allclose(exact.z, [1.0, 1.0], atol=1e-4)
    # the peer's way: a true Jacobian at every accepted step (and one at the end)
    assert len(m0.jacobians_at) == exact.iterations + 1
    # control of the saving: the secant fit takes fewer true Jacobians than steps
    assert len(m2.jacobians_at) < sec.iterations


def test_a_secant_jacobian_never_declares_the_minimum(toy):
    sec, m2 = _fit(toy, 2)
    assert sec.converged
    # the minimum was seen through a true Jacobian taken at the final point
    np.testing.assert_array_equal(m2.jacobians_at[-1], sec.z)
    np.testing.assert_allclose(sec.J, _curved_jac(sec.z))
    # and when a crawl ends the fit on secant steps, its Jacobian is still a true one there
    stalled, m3 = _fit(toy, 2, stall=True)
    assert "last" in stalled.message
    np.testing.assert_array_equal(m3.jacobians_at[-1], stalled.z)
    np.testing.assert_allclose(stalled.J, _curved_jac(stalled.z))


def test_a_crawl_that_gains_nothing_of_weight_ends_the_fit(toy):
    # R = a sqrt|z - 5|: its Gauss-Newton step overshoots to the mirror point, so the damped
    # steps creep; the whole way down is worth 0.5 a^2 5 = 0.006 (far below a chi-square unit)
    a = 0.05
    m = toy(lambda z: np.array([a * np.sqrt(abs(z[0] - 50.0))]),
            lambda z: np.array([[a * 0.5 * np.sign(z[0] - 50.0)
                                 / np.sqrt(max(abs(z[0] - 50.0), 1e-300))]]))
    out = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 40, 1e-6, None, None)
    assert out.converged and f"last {shooting.STALL_STEPS} steps" in out.message
    assert out.iterations == shooting.STALL_STEPS
    stalled = len(m.jacobians_at)
    # control: without the rule the same fit crawls on for many more Jacobians
    m.jacobians_at.clear()
    long = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 40, 1e-6, None, None,
                       stall=False)
    assert "last" not in long.message
    assert len(m.jacobians_at) > 2 * stalled


def test_a_fit_that_gains_more_than_the_stall_gain_is_not_stopped(toy):
    # the same creeping fit with a hundred times the weight: its steps gain more than
    # STALL_GAIN, so the rule does not fire
    a = 5.0
    toy(lambda z: np.array([a * np.sqrt(abs(z[0] - 50.0))]),
        lambda z: np.array([[a * 0.5 * np.sign(z[0] - 50.0)
                             / np.sqrt(max(abs(z[0] - 50.0), 1e-300))]]))
    out = shooting.lm(_Prob(1), np.zeros(1), np.zeros(0), np.eye(1), 12, 1e-6, None, None)
    assert "last" not in out.message
