"""The campaign's timer bound (datasets/campaign.py): what a log can fix of the sheet's timers,
checked in closed form."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "datasets"))

from campaign import least_change_split_error_s  # noqa: E402

TRUE = np.array([0.50, 0.85, 1.20, 1.50])
RELEASES = [0.90, 1.25, 1.55]  # groups: timers 1-2, timer 3, timer 4; nothing after


def test_a_timer_alone_between_releases_is_fixed_exactly():
    sheet = TRUE + np.array([0.0, 0.0, 0.030, 0.0])
    err = least_change_split_error_s(TRUE, sheet, np.ones(4), RELEASES)
    assert err == pytest.approx(np.zeros(4), abs=1e-12)


def test_two_equal_jets_share_the_sheets_error_half_and_half():
    sheet = TRUE + np.array([0.022, 0.0, 0.0, 0.0])
    err = least_change_split_error_s(TRUE, sheet, np.ones(4), RELEASES)
    # the log fixes the mean: each moves 11 ms, so each is 11 ms from the truth
    assert err == pytest.approx([0.011, 0.011, 0.0, 0.0], abs=1e-12)
    # control: the sheet itself is 22 ms off on timer 1
    assert np.max(np.abs(sheet - TRUE)) == pytest.approx(0.022)


def test_the_bigger_jet_takes_the_larger_share():
    sheet = TRUE + np.array([0.0, 0.030, 0.0, 0.0])
    flow = np.array([1.0, 4.0, 1.0, 1.0])  # jet 2 has twice the diameter
    err = least_change_split_error_s(TRUE, sheet, flow, RELEASES)
    w = np.array([0.2, 0.8])
    shift = w @ np.array([0.0, -0.030])
    moved = shift * w / (w @ w)
    assert err[:2] == pytest.approx(np.abs(np.array([0.0, 0.030]) + moved), abs=1e-12)
    assert err[1] < err[0] < 0.030  # the big jet's timer ends nearer its truth


def test_a_timer_after_the_last_release_keeps_the_sheets_error():
    sheet = TRUE + np.array([0.0, 0.0, 0.0, 0.025])
    err = least_change_split_error_s(TRUE, sheet, np.ones(4), RELEASES[:2])
    assert err == pytest.approx([0.0, 0.0, 0.0, 0.025], abs=1e-12)
