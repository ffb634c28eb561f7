"""The shooting fallback after a failed collocation (tuner/identify/fit.py
``_shooting_fallback``) starts from the stage end point whose simulation fits best, not the
last stage's: a stage stopped climbing, or a homotopy stage at wider widths, can end worse
than an earlier one (SYNTHETIC campaign run camp11, seed 2026)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tuner.identify import fit, solve


@dataclass
class _Free:
    lo: float = -10.0
    hi: float = 10.0


class _Prob:
    n_z = 2
    free = [_Free(), _Free()]


@dataclass
class _Shot:
    z: np.ndarray
    converged: bool = True
    cost: float = 1.0

    def line(self) -> str:
        return "shot"


def _fallback_start(monkeypatch, points: list[np.ndarray], last: np.ndarray,
                    order=lambda z: True, stages=(), lines=None) -> np.ndarray:
    # the simulated cost of a start: its distance from (1, 1), squared; ``order``: the timer
    # order holds at z
    monkeypatch.setattr(fit.polish_mod, "simulate",
                        lambda prob, z, sharp: (np.asarray(z, float) - 1.0, None, None, None))
    monkeypatch.setattr(fit.polish_mod, "timers_ok", lambda prob, z: order(z))
    started = []

    def shoot(prob, z, sharp, max_iter):
        started.append(np.asarray(z, float).copy())
        return _Shot(z)

    monkeypatch.setattr(fit.shooting_mod, "shoot", shoot)
    sol = solve.Solution(np.concatenate([last, np.zeros(5)]), np.zeros(0), points=points,
                         stages=list(stages))
    fit._shooting_fallback(_Prob(), sol, 40, None if lines is None else lines.append)
    return started[0]


def test_the_fallback_starts_from_the_stage_end_that_fits_best(monkeypatch):
    gn, climbed, wide = np.array([1.2, 0.9]), np.array([4.0, -3.0]), np.array([2.5, 2.5])
    z = _fallback_start(monkeypatch, [gn, climbed, wide], last=wide)
    np.testing.assert_array_equal(z, gn)
    # (the old rule, the last stage's point, started at wide); with the best point last, it
    # is the start as before
    z = _fallback_start(monkeypatch, [climbed, wide, gn], last=gn)
    np.testing.assert_array_equal(z, gn)
    # and with no stage points, the solution's own point
    z = _fallback_start(monkeypatch, [], last=wide)
    np.testing.assert_array_equal(z, wide)


def test_the_fallback_skips_a_stage_end_outside_the_timer_order(monkeypatch):
    # a failed stage can end with the timers out of order; LM cannot leave such a start
    gn, out_of_order = np.array([1.6, 1.6]), np.array([1.1, 1.0])
    z = _fallback_start(monkeypatch, [gn, out_of_order], last=out_of_order,
                        order=lambda z: z[0] > 1.5)
    np.testing.assert_array_equal(z, gn)
    # control: with the order kept it is the best point, and the start
    z = _fallback_start(monkeypatch, [gn, out_of_order], last=out_of_order)
    np.testing.assert_array_equal(z, out_of_order)


def test_the_fallback_says_which_stage_it_starts_from(monkeypatch):
    gn, climbed = np.array([1.2, 0.9]), np.array([4.0, -3.0])
    stages = [solve.Stage(1.0, "Maximum_Iterations_Exceeded", 8, 900.0, 1.0, "gauss-newton"),
              solve.Stage(1.0, "Stopped_Climbing", 6, 3000.0, 9.0, "exact")]
    lines: list[str] = []
    _fallback_start(monkeypatch, [gn, climbed], last=climbed, stages=stages, lines=lines)
    assert "from the collocation's point (the end of its gauss-newton stage at sharpness " \
           "x1)" in lines[0]
    # control: the other stage's point the better, it names that stage
    lines.clear()
    _fallback_start(monkeypatch, [climbed, gn], last=climbed, stages=stages, lines=lines)
    assert "(the end of its exact stage at sharpness x1)" in lines[0]
