"""The fit never discards a converged shooting fit that fits better than the collocation's
result it was set aside for (``fit._better_of``): compared on the result's own samples."""

from __future__ import annotations

import types

import numpy as np
import pytest

from tuner.identify import fit as fit_mod


def _result(cost: float, success: bool = True):
    return types.SimpleNamespace(cost=cost, success=success, status="Solve_Succeeded"
                                 if success else "Maximum_Iterations_Exceeded",
                                 problem=object(), warnings=[], method="collocation")


@pytest.fixture
def runner_up(monkeypatch):
    """A shooting fit whose residuals on the collocation result's samples give cost 50."""
    sh = types.SimpleNamespace(z=np.zeros(2), cost=60.0)
    monkeypatch.setattr(fit_mod.polish_mod, "simulate",
                        lambda prob, z, sharp: (np.full(4, 5.0), None))  # cost 0.5*4*25 = 50
    monkeypatch.setattr(fit_mod, "_from_shooting",
                        lambda *a: types.SimpleNamespace(warnings=[], method="", cost=60.0,
                                                         launch_fitted=None))
    return fit_mod._RunnerUp(object(), sh, np.zeros(3), np.zeros(4),
                             "accel_m_s2 at 2.2x the noise", True, 0.0, 0.0)


def test_a_better_collocation_result_is_kept(runner_up):
    res = _result(40.0)
    assert fit_mod._better_of(res, runner_up, True, "gn-exact", 0.0, None) is res


def test_as_good_a_fit_stays_the_collocations(runner_up):
    res = _result(50.4)  # the shooting fit's cost is 50: less than a chi-square unit lower
    assert fit_mod._better_of(res, runner_up, True, "gn-exact", 0.0, None) is res


def test_a_worse_collocation_result_gives_way_to_the_shooting_fit(runner_up):
    res = _result(825.0)
    best = fit_mod._better_of(res, runner_up, True, "gn-exact", 0.0, None)
    assert best is not res and best.launch_fitted is True
    assert "the collocation ended worse" in best.method
    assert best.warnings[0].startswith("the fit ends off the noise floor: accel_m_s2 at 2.2x")


def test_a_failed_collocation_gives_way_to_the_shooting_fit(runner_up):
    best = fit_mod._better_of(_result(10.0, success=False), runner_up, True, "gn-exact", 0.0,
                              None)
    assert "the collocation ended worse" in best.method
