"""A timer fitted on the wrong side of a finger release (tuner/identify/timer_flips.py), on
an unseen SYNTHETIC run: camp05 of the seed-2026 campaign (datasets/campaign.py, switched
model, the sidecar holding the crew's sheet). Its true timer 6 fires 9.5 ms after a release;
the shooting ends with it before the release and timer 5 35 ms late, at the log's noise
floor. Control: the same fit without the check keeps that basin."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from tuner.identify import timer_flips
from tuner.identify.fit import fit
from tuner.runs import load_run

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "datasets"))
import campaign  # noqa: E402

RECIPE = "clutch_mu,aero,timers,finger_weights,engine_multiplier,sensor_lag"


@pytest.fixture(scope="module")
def camp05(tmp_path_factory):
    runs = campaign.make_campaign(5, tmp_path_factory.mktemp("campaign"), seed=2026)
    return runs[4]


def _fit(cr):
    res = fit([load_run(cr.path)], RECIPE, multiplier_step_s=0.25, skip_start_s=0.05, log=None)
    assert res.success
    k = [i for i, f in enumerate(res.problem.free) if f.group == "timers"]
    return res, res.values[k], np.asarray(cr.truth_setup["timers"]["fire_s"], float)


def test_a_timer_next_to_a_release_is_tried_across_it(camp05, monkeypatch):
    release = min(campaign.true_releases_s(camp05), key=lambda e: abs(e - 2.0))
    res, fitted, truth = _fit(camp05)
    sheet = np.asarray(camp05.nominal_setup["timers"]["fire_s"], float)
    assert np.max(np.abs(sheet[4:] - truth[4:])) > 0.025  # control: the crew's sheet, unfitted
    assert truth[5] > release and fitted[5] > release  # timer 6 after it, as in the truth
    assert np.max(np.abs(fitted[4:] - truth[4:])) < 0.010
    assert "across a finger release" in res.solution.polish.message
    monkeypatch.setattr(timer_flips, "MAX_FLIPS", 0)  # control: no such check
    res0, fitted0, _ = _fit(camp05)
    assert fitted0[5] < release and abs(fitted0[4] - truth[4]) > 0.025, (
        "control: without the check this fit no longer ends on the wrong side of the release, "
        "so this run no longer shows what the check is for", fitted0)
    assert res.cost < res0.cost - 10.0  # the basin across is better by 35 chi-square units
