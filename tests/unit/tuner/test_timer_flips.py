"""Which timers the fit tries across a finger release (tuner/identify/timer_flips.py): those
within FLIP_WINDOW_S of a release, mirrored across it (at least FLIP_MIN_S), the closest first,
never where the mirror image breaks the timer order."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tuner.identify import problem, timer_flips
from tuner.identify.fit import run_params
from tuner.runs import load_run

RUNS = Path(__file__).resolve().parents[3] / "datasets" / "runs"


@pytest.fixture(scope="module")
def prob():
    run = load_run(RUNS / "ref01_santa_pod_baseline.csv")
    d = problem.run_data(run, run_params(run), (0.05, 2.6), max_rate_hz=100.0)
    return problem.build([d], ["timers"])


def _fire(prob, z):
    prior = prob.prior_values()
    return np.array([f.value(zz, p0) for f, zz, p0 in zip(prob.free, z, prior, strict=True)])


def test_timers_next_to_a_release_are_mirrored_across_it_closest_first(prob):
    z = np.zeros(prob.n_z)
    fire = _fire(prob, z)
    rel = [[fire[2] + 0.008, fire[4] - 0.003, fire[0] + 0.040]]
    got = timer_flips.candidates(prob, z, rel)
    assert [k for _, k, _, _ in got] == [4, 2]  # timer 5 (3 ms), then timer 3 (8 ms)
    (d5, _, e5, t5), (d3, _, e3, t3) = got
    assert d5 == pytest.approx(0.003) and d3 == pytest.approx(0.008)
    assert t5 == pytest.approx(e5 - timer_flips.FLIP_MIN_S)  # 3 ms after: 5 ms before
    assert t3 == pytest.approx(e3 + 0.008)  # 8 ms before: 8 ms after
    # control: 40 ms from a release (timer 1) is a release of its own, not a near one
    assert timer_flips.candidates(prob, z, [[fire[0] + 0.040]]) == []


def test_a_mirror_image_that_breaks_the_timer_order_is_not_tried(prob):
    z = np.zeros(prob.n_z)
    fire = _fire(prob, z)
    z[1] = (fire[0] + 0.030 - prob.prior_values()[1]) / problem.TIMER_SCALE_S  # timer 2
    rel = [[fire[0] + 0.014]]  # timer 1 14 ms before it: across, 2 ms before timer 2
    assert timer_flips.candidates(prob, z, rel) == []
    # control: with timer 2 where it was, the same release makes timer 1 a candidate
    assert [k for _, k, _, _ in timer_flips.candidates(prob, np.zeros(prob.n_z), rel)] == [0]
