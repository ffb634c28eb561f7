"""Chance-constrained search on the car fitted to the SYNTHETIC reference run ref01
(datasets/fitted/, its posterior beside it) and an uncertain day: the point-estimate optimum
sits on the edge of smoke, the robust optimum is lighter, and an independent Monte Carlo on
200 fresh draws finds the robust setup inside every limit at the stated chance (within its
sampling error) and the point optimum well below it (the control)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tuner.commands.sweep import report_text, sweep
from tuner.search import Options

ROOT = Path(__file__).resolve().parents[2]
FITTED = ROOT / "datasets" / "fitted"
CAR = FITTED / "ref01_fitted.toml"
SETUP = FITTED / "ref01_fitted.ref01_santa_pod_baseline.setup.toml"
CHANCE = 0.9
pytestmark = pytest.mark.skipif(not CAR.is_file(), reason="no fitted reference car")

STUDY = f"""
[study]
name = "robust_test"
[car]
setup = "{SETUP}"
[conditions]
track = "santa_pod"
distance_ft = 1000.0
grip_factor = 0.97
[conditions.air]
temperature_F = 85.0
pressure_inHg = 29.80
relative_humidity = 0.45
[conditions.spread]
temperature_F_sd = 5.0
grip_factor_sd = 0.02
[robust]
posterior = "{CAR}"
samples = 32
chance = {CHANCE}
seed = 11
[limits]
peak_tyre_slip_max = 0.15
[space]
primary_added_mass_g = {{ low = 12.0, high = 21.0, step = 1.0 }}
[sampler]
kind = "random"
seed = 1
[budget]
trials = 10
"""


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    d = tmp_path_factory.mktemp("robust")
    study = d / "robust_test.toml"
    study.write_text(STUDY)
    s, errors = sweep(study, Options(output=d / "out", progress=False))
    assert not errors, errors
    return s


def test_every_setup_of_the_space_was_tried(summary):
    assert summary["n_complete"] == 10 and summary["n_failed"] == 0


def test_the_robust_optimum_is_lighter_than_the_point_optimum(summary):
    tr = summary["robust"]
    r, p = tr["robust"], tr["point"]
    mass = "primary_added_mass_g"
    assert r["params"][mass] < p["params"][mass], (r["params"], p["params"])
    # the point optimum is on the edge of smoke: inside the slip limit by a few thousandths
    assert 0.0 <= p["check"]["p_inside"]["peak_tyre_slip_max"] < CHANCE
    assert tr["et_cost_s"] > 0.0  # the safety costs time
    assert summary["best"]["params"] == r["params"]  # the recommended setup is the robust one


def test_an_independent_check_holds_the_robust_setup_to_its_chance(summary):
    tr = summary["robust"]
    r, p = tr["robust"]["check"], tr["point"]["check"]
    assert r["n"] == p["n"] == 200
    assert r["p_all"] >= CHANCE - 2.0 * r["p_all_se"], r  # holds, within sampling error
    assert p["p_all"] < CHANCE - 2.0 * p["p_all_se"], p  # control: the point optimum does not
    assert tr["risk_removed"] > 0.0


def test_the_trade_is_written(summary):
    files = summary["files"]
    assert Path(files["robust_plot"]).is_file()
    assert Path(files["best_setup"]).is_file()
    text = report_text(summary)
    assert "the safety costs" in text and "P(every limit holds)" in text
    assert "top setups over the draws" in text
