"""Plausibility flags: each fires on a run that has it and stays silent on a clean run."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from model import ParameterSet, simulate
from tuner.identify.synthetic import SyntheticRun
from tuner.plausibility import (
    BOG_RPM,
    EARLY_LOCKUP_S,
    flags,
    pacejka_peak_slip,
    rev_limit_rpm,
)

RPM = np.pi / 30.0


@pytest.fixture(scope="module")
def params() -> ParameterSet:
    return ParameterSet.load("lex_joon_top_fuel", None, "santa_pod")


def clean_run() -> pd.DataFrame:
    """A run a crew chief would sign: 7000-8400 rpm, slip under the peak, lock-up at 2.6 s."""
    t = np.round(np.arange(0.0, 4.0, 0.01), 6)
    rpm = 8400.0 - 1400.0 * np.sin(np.pi * t / 4.0)
    return pd.DataFrame({"time_s": t, "distance_m": 30.0 * t ** 2,
                         "engine_speed_rad_s": rpm * RPM,
                         "tyre_slip": 0.08 + 0.02 * np.sin(t),
                         "clutch_slip": np.clip(1.0 - t / 2.6, 0.0, 1.0)})


def kinds(lines: list[str]) -> list[str]:
    return [line.split(":")[0] for line in lines]


def test_clean_run_is_silent(params):
    assert flags(clean_run(), params) == []


def test_pacejka_peak_and_rev_limit_of_the_default_car(params):
    tyre = params.car["tyre"]
    x = np.linspace(0.0, 1.0, 200001)
    bx = tyre["pacejka_B"] * x
    y = np.sin(tyre["pacejka_C"] * np.arctan(bx - tyre["pacejka_E"] * (bx - np.arctan(bx))))
    assert pacejka_peak_slip(tyre["pacejka_B"], tyre["pacejka_C"], tyre["pacejka_E"]) == \
        pytest.approx(x[np.argmax(y)], abs=1e-5)
    assert pacejka_peak_slip(10.0, 0.9, 0.0) == np.inf  # no peak: never "past" it
    assert rev_limit_rpm(params) == 10500.0  # the map's limiter node (the car file's comment)


def test_tyre_smoke_fires_past_the_peak_for_longer_than_a_tenth(params):
    df = clean_run()
    df.loc[(df.time_s >= 0.5) & (df.time_s < 0.9), "tyre_slip"] = 0.45
    lines = flags(df, params)
    assert kinds(lines) == ["tyre smoke"], lines
    assert "45 %" in lines[0] and "0.40 s from 0.50 s" in lines[0]
    blip = clean_run()  # a control: past the peak for 0.05 s only
    blip.loc[(blip.time_s >= 0.5) & (blip.time_s < 0.55), "tyre_slip"] = 0.45
    assert flags(blip, params) == []


def test_tyre_smoke_from_a_logs_wheel_and_vehicle_speed(params):
    df = clean_run().drop(columns=["tyre_slip"])
    v = 30.0 * df.time_s.to_numpy()
    df["vehicle_speed_m_s"] = v
    df["wheel_speed_m_s"] = v * 1.05
    assert flags(df, params) == []
    df.loc[(df.time_s >= 1.0) & (df.time_s < 1.5), "wheel_speed_m_s"] *= 1.5
    assert kinds(flags(df, params)) == ["tyre smoke"]
    logged = SyntheticRun("log", df, (0.0, 4.0))  # a run object with its frame: the same
    assert kinds(flags(logged, params)) == ["tyre smoke"]


def test_bog_fires_below_the_floor_after_launch_only(params):
    df = clean_run()
    df.loc[df.time_s < 0.2, "engine_speed_rad_s"] = 4200.0 * RPM  # the hit: not a bog
    assert flags(df, params) == []
    df.loc[(df.time_s >= 1.2) & (df.time_s < 1.4), "engine_speed_rad_s"] = \
        (BOG_RPM - 400.0) * RPM
    lines = flags(df, params)
    assert kinds(lines) == ["engine bog"] and "5600 rpm at 1.20 s" in lines[0], lines


def test_over_rev_fires_above_the_cars_rev_limit(params):
    df = clean_run()
    df.loc[(df.time_s >= 3.0) & (df.time_s < 3.1), "engine_speed_rad_s"] = 10800.0 * RPM
    lines = flags(df, params)
    assert kinds(lines) == ["over-rev"] and "10800 rpm" in lines[0], lines


def test_early_lockup_fires_before_the_first_second(params):
    df = clean_run()
    df["clutch_slip"] = np.clip(1.0 - df.time_s / 0.5, 0.0, 1.0)
    lines = flags(df, params)
    assert kinds(lines) == ["early lock-up"], lines
    df["clutch_slip"] = np.clip(1.0 - df.time_s / (EARLY_LOCKUP_S + 0.1), 0.0, 1.0)
    assert flags(df, params) == []


def test_only_the_run_to_the_finish_line_is_judged(params):
    df = clean_run()
    finish_m = params.track["distance_ft"] * 0.3048 + params.track["rollout_m"]
    after = df.distance_m > finish_m + 5.0  # past the finish: the driver lifts, chutes
    df.loc[after, "engine_speed_rad_s"] = 3000.0 * RPM
    assert after.any() and flags(df, params) == []


def test_real_runs_clean_default_and_smoked_at_less_grip(params):
    assert flags(simulate(params), params) == []  # the default car hooks (a control)
    smoked = params.set("track.grip_factor", 0.6).set("track.distance_ft", 1000.0)
    lines = flags(simulate(smoked), smoked)
    assert {"tyre smoke", "early lock-up"} <= set(kinds(lines)), lines


def test_sweep_summary_never_quotes_a_gain_against_a_flagged_baseline_silently():
    from tuner.search.report import baseline_lines

    smoke = "tyre smoke: tyre slip 804 % (grip peak 16 %), past the peak for 1.86 s from 0.05 s"
    summary = {"objective": "et_1000ft_s", "target_s": None, "gain_s": 0.144,
               "best": {"values": [3.791], "flags": []},
               "baseline": {"values": [3.935], "flags": [smoke], "margins": {}}}
    lines = baseline_lines(summary)
    assert "0.144 s better" in lines[0] and "baseline itself is flagged (tyre smoke)" in lines[0]
    assert f"warning: baseline setup: {smoke}" in lines
    summary["baseline"]["flags"] = []  # a control: a clean baseline, the gain plainly
    assert baseline_lines(summary) == [
        "against the baseline setup: et_1000ft_s 3.935 -> 3.791 s (0.144 s better)"]


def test_simulate_prints_the_warnings_and_lists_them_in_json(capsys):
    import json

    from tuner.cli import main

    smoked = ["simulate", "--set", "track.grip_factor=0.6", "--distance-ft", "1000"]
    assert main(smoked) == 0
    out = capsys.readouterr().out
    assert "warning: tyre smoke: " in out and "warning: early lock-up: " in out
    assert main([*smoked, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [w.split(":")[0] for w in doc["warnings"]][:1] == ["tyre smoke"]
    assert main(["simulate", "--json"]) == 0  # a control: the default run hooks
    assert json.loads(capsys.readouterr().out)["warnings"] == []
