"""An infeasible study names the limit that binds most often."""

from __future__ import annotations

from optuna.trial import TrialState, create_trial

from tuner.commands.sweep import binding_text
from tuner.search.objective import binding_limit


def _trial(margins: dict[str, float], state=TrialState.COMPLETE, error: bool = False):
    run = {"margins": margins, **({"error": "did not finish"} if error else {})}
    return create_trial(state=state, value=4.0 if state == TrialState.COMPLETE else None,
                        user_attrs={"run": run}, distributions={}, params={})


def test_the_limit_most_trials_miss_is_named_with_the_nearest_miss():
    trials = [_trial({"peak_tyre_slip_max": -0.05, "engine_rpm_min": 100.0}),
              _trial({"peak_tyre_slip_max": -0.02, "engine_rpm_min": -50.0}),
              _trial({"peak_tyre_slip_max": -0.30, "engine_rpm_min": 20.0}),
              _trial({}, error=True),  # did not finish: not counted
              _trial({"peak_tyre_slip_max": -9.0}, state=TrialState.FAIL)]
    b = binding_limit(trials)
    assert b == {"limit": "peak_tyre_slip_max", "n_missed": 3, "n_trials": 3,
                 "nearest_margin": -0.02}
    assert binding_text(b) == ("limit missed most often: peak_tyre_slip_max (3 of 3 finished "
                               "trials; the nearest missed it by slip % 2)")
    assert binding_text(b, "si").endswith("the nearest missed it by slip 0.02)")


def test_nothing_missed_or_nothing_finished_names_no_limit():
    assert binding_limit([_trial({"engine_rpm_min": 5.0})]) is None
    assert binding_limit([_trial({}, error=True)]) is None
