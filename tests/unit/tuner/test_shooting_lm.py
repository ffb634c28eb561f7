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


def _linear(A: np.ndarray, b: np.ndarray):
    return (lambda z: A @ z - b), (lambda z: A)


def _at_distance(A: np.ndarray, b: np.ndarray, d: float, rng) -> np.ndarray:
    """A point whose Gauss-Newton step to the optimum of |A z - b|^2 / 2 is ``d`` long in
    the metric of H = A'A (its predicted gain: d^2 / 2)."""
    H = A.T @ A
    z_opt = np.linalg.solve(H, A.T @ b)
    u = rng.normal(size=len(z_opt))
    return z_opt + d * u / np.sqrt(u @ H @ u)


def test_a_fit_a_tenth_of_a_standard_error_from_its_minimum_has_arrived(toy):
    # the predicted gain there is 0.005, below CONVERGED_GAIN: no step is taken
    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(8, 3)) * 5.0, rng.normal(size=8) * 40.0
    m = toy(*_linear(A, b))
    z0 = _at_distance(A, b, 0.1, rng)
    out = shooting.lm(_Prob(3), z0, np.zeros(0), np.eye(3), 20, 1e-6, None, None)
    assert out.converged and out.iterations == 0 and len(m.jacobians_at) == 1
    # control: the relative test alone (1e-6 of a cost of about 3000) steps on
    again = shooting.lm(_Prob(3), z0, np.zeros(0), np.eye(3), 20, 1e-6, None, None,
                        gain_tol=0.0)
    assert again.converged and again.iterations >= 1
    # and half a standard error away (a gain of 0.125) is not at the minimum either
    far = shooting.lm(_Prob(3), _at_distance(A, b, 0.5, rng), np.zeros(0), np.eye(3), 20,
                      1e-6, None, None)
    assert far.converged and far.iterations >= 1


def test_the_gain_tolerance_bounds_the_move_of_every_parameter_in_standard_errors():
    # at_minimum's promise: a step it calls arrived moves no parameter by more than
    # sqrt(2 gain_tol) of its standard error (sd_i = sqrt((H^-1)_ii)), whatever H is
    from tuner.identify.polish import CONVERGED_GAIN, _decrease, at_minimum

    rng = np.random.default_rng(11)
    lo, hi = np.full(6, -np.inf), np.full(6, np.inf)
    called = 0
    for _ in range(300):
        J = rng.normal(size=(10, 6)) @ np.diag(np.exp(rng.normal(0, 2, 6)))
        H = J.T @ J
        g = rng.normal(size=6) * np.exp(rng.normal(0, 2))
        if not at_minimum(np.zeros(6), g, H, lo, hi, 1.0, 0.0):
            continue
        called += 1
        s = _decrease(np.zeros(6), g, H, 0.0, lo, hi)[0]
        sd = np.sqrt(np.diag(np.linalg.inv(H)))
        assert np.max(np.abs(s) / sd) <= np.sqrt(2.0 * CONVERGED_GAIN) * (1 + 1e-6)
    assert 20 < called < 280  # both sides of the test were drawn
