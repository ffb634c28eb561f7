"""The noise a log shows, from its second differences: the white noise of a smooth signal
within a few per cent, unmoved by a kink or a spike, and never zero for a held channel."""

from __future__ import annotations

import numpy as np
import pytest

import model
from tuner.identify.noise import log_noise
from tuner.identify.problem import RunData


def _data(y: np.ndarray) -> RunData:
    t = np.arange(y.shape[1]) * 0.01  # a 100 Hz logger
    return RunData("t", model.ParameterSet.load(), t, ["a", "b"], y, np.ones(2), (0.0, t[-1]))


def test_white_noise_on_a_smooth_signal_with_a_kink_and_a_spike():
    rng = np.random.default_rng(3)
    t = np.arange(450) * 0.01
    smooth = 400.0 + 300.0 * np.tanh(t - 1.0) + np.where(t > 2.0, -30.0 * (t - 2.0), 0.0)
    y = smooth + 2.0 * rng.standard_normal(len(t))
    y[200] += 80.0  # a spike
    est = log_noise(_data(np.vstack([y, smooth])))
    assert est[0] == pytest.approx(2.0, rel=0.1)
    assert est[1] < 0.05  # control: the signal alone shows (almost) no noise


def test_a_held_channel_is_not_noise_free():
    rng = np.random.default_rng(4)
    y = np.repeat(100.0 + rng.standard_normal(45), 10)  # 10 Hz data held at 100 Hz
    est = log_noise(_data(np.vstack([y, y])))
    assert est[0] > 0.0
