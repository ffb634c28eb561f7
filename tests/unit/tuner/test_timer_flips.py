"""Which timers the fit tries across a finger release (tuner/identify/timer_flips.py): those
within FLIP_WINDOW_S of a release, mirrored across it (at least FLIP_MIN_S), the closest first,
never where the mirror image breaks the timer order."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import model
from tuner.identify import problem, shooting, timer_flips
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


def test_a_timer_just_before_a_release_goes_at_least_flip_min_after_it(prob):
    z = np.zeros(prob.n_z)
    fire = _fire(prob, z)
    ((d, k, e, t_new),) = timer_flips.candidates(prob, z, [[fire[3] + 0.002]])
    assert k == 3 and d == pytest.approx(0.002)
    assert t_new == pytest.approx(e + timer_flips.FLIP_MIN_S)  # not 2 ms after: 5


@pytest.fixture(scope="module")
def full_lm(prob):
    """Levenberg-Marquardt from timers 3 and 5 30 ms off, to convergence (the control)."""
    z0 = np.zeros(prob.n_z)
    z0[2], z0[4] = 0.3, -0.3
    sharp = problem.sharpness_vector(model.Sharpness())
    return z0, sharp, shooting.lm(prob, z0, sharp, np.eye(prob.n_z), 15, 1e-6, None, None)


def test_lm_stops_once_below_the_cost_it_is_asked_to_beat(prob, full_lm):
    z0, sharp, full = full_lm
    target = 0.5 * (full.cost_start + full.cost)
    got = shooting.lm(prob, z0, sharp, np.eye(prob.n_z), 15, 1e-6, None, None,
                      stop_below=target)
    assert got.cost < target and not got.converged and got.message.startswith("below")
    # control: without the target the same fit goes on, to a lower cost
    assert full.iterations > got.iterations and full.cost < got.cost


def test_lm_stops_when_a_step_gains_less_than_asked(prob, full_lm):
    z0, sharp, full = full_lm
    got = shooting.lm(prob, z0, sharp, np.eye(prob.n_z), 15, 1e-6, None, None,
                      min_gain=full.cost_start)  # no step can gain all of the cost
    assert got.iterations == 1 and got.message.startswith("a step gained less")
    assert full.iterations > 1  # control
