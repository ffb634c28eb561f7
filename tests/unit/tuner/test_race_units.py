"""Race units: weather in degF / inHg / dew point / density altitude, human output in race
units (``--units si`` for SI), files in SI with a units row or Parquet field metadata."""

from __future__ import annotations

import math

import pyarrow.parquet as pq
import pytest

from model import ParameterSet, simulate
from model.air import air_density_kg_m3, air_to_si
from model.errors import ModelInputError
from tuner.cli import main
from tuner.search.study_file import load_study
from tuner.units import (
    K_to_F,
    air_summary,
    column_unit,
    display,
    display_delta,
    fmt_barometer,
    fmt_slip,
    fmt_temperature,
    fmt_wear,
)

TRACK = """name = "{name}"
distance_ft = 1000.0
rollout_m = 0.30
grip_factor = 1.0
[air]
{air}
"""
# reading_2021.toml in race units: 72 degF, 30.21 inHg, 67 % RH
READING_RACE = "temperature_F = 72.0\npressure_inHg = 30.21\nrelative_humidity = 0.67"


def _track(tmp_path, air: str, name: str = "race") -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(TRACK.format(name=name, air=air))
    return str(path)


def test_race_unit_track_runs_as_the_same_air_in_si(tmp_path):
    race = ParameterSet.load(track=_track(tmp_path, READING_RACE))
    si = ParameterSet.load(track="reading_2021")
    assert race.track["air"]["temperature_K"] == pytest.approx(295.372, abs=1e-3)
    assert race.track["air"]["pressure_Pa"] == pytest.approx(102302.0, abs=1.0)
    m_race, m_si = simulate(race).metrics(), simulate(si).metrics()
    assert abs(m_race["et_1000ft_s"] - m_si["et_1000ft_s"]) < 1e-3
    assert abs(m_race["mph_1000ft"] - m_si["mph_1000ft"]) < 0.05


def test_density_altitude_alone_is_isa_standard_day(tmp_path):
    # ICAO standard atmosphere (Doc 7488): 1.2250 kg/m3 at sea level, 1.0556 at 5000 ft
    ps = ParameterSet.load(track=_track(tmp_path, "density_altitude_ft = 5000"))
    assert ps.track["air"] == {"density_kg_m3": pytest.approx(1.0556, abs=2e-4)}
    assert ps.density_altitude_ft() == pytest.approx(5000.0, abs=0.01)
    assert air_to_si({"density_altitude_ft": 0})["density_kg_m3"] == pytest.approx(1.2250,
                                                                                   abs=1e-4)


def test_dew_point_gives_relative_humidity():
    # 25 degC air, 15 degC dew point: p_sat 17.04 / 31.67 hPa = 53.8 % RH
    air = air_to_si({"temperature_F": 77.0, "pressure_inHg": 29.92, "dew_point_F": 59.0})
    assert air["relative_humidity"] == pytest.approx(0.538, abs=0.003)
    assert air_to_si({"temperature_F": 60.0, "pressure_inHg": 29.92,
                      "dew_point_F": 60.0})["relative_humidity"] == pytest.approx(1.0)
    with pytest.raises(ModelInputError, match="dew_point_F: 70 degF is above"):
        air_to_si({"temperature_F": 60.0, "pressure_inHg": 29.92, "dew_point_F": 70.0})


@pytest.mark.parametrize("air, key, words", [
    ("temperature_F = 300\npressure_inHg = 30.0", "air.temperature_F", "outside"),
    ("temperature_F = 70\npressure_inHg = 1000", "air.pressure_inHg", "hPa"),
    ("temperature_F = 70\npressure_inHg = 30\nrelative_humidity = 67", "air.relative_humidity",
     "0.67"),
    ("temperature_K = 290\ntemperature_F = 62\npressure_Pa = 101325", "air.temperature_F",
     "temperature_K and temperature_F"),
    ("temperature_F = 70\npressure_inHg = 30\nrelative_humidity = 0.5\ndew_point_F = 50",
     "air.dew_point_F", "relative_humidity and dew_point_F"),
    ("density_altitude_ft = 2000\ntemperature_F = 80", "air.density_altitude_ft",
     "drop temperature_F"),
])
def test_bad_race_units_are_one_line_exit_2(tmp_path, capsys, air, key, words):
    track = _track(tmp_path, air)
    assert main(["simulate", "--track", track]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{track}: {key}:" in err and words in err


def test_study_air_in_race_units_is_the_same_as_si(tmp_path):
    head = '[study]\nname = "u"\n[conditions]\ntrack = "reading_2021"\n[conditions.air]\n'
    space = '\n[space]\nprimary_added_mass_g = {low = 0, high = 10, step = 1}\n'
    race = tmp_path / "race.toml"
    race.write_text(head + READING_RACE + space)
    si = tmp_path / "si.toml"
    si.write_text(head + "temperature_K = 295.372\npressure_Pa = 102302.8\n"
                         "relative_humidity = 0.67" + space)
    a, b = load_study(race).air, load_study(si).air
    assert set(a) == set(b) == {"temperature_K", "pressure_Pa", "relative_humidity"}
    assert all(a[k] == pytest.approx(b[k], rel=1e-5) for k in a)
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(head + "pressure_Pa = 101325\npressure_inHg = 29.92\ntemperature_F = 60"
                     + space)
    with pytest.raises(Exception, match=r"conditions\.air\.pressure_inHg: pressure_Pa and "):
        load_study(mixed)


def test_simulate_speaks_race_units_and_si_on_request(tmp_path, capsys):
    track = _track(tmp_path, READING_RACE)
    assert main(["simulate", "--track", track]) == 0
    race = capsys.readouterr().out
    assert "72.0 degF, 30.21 inHg, 67 % RH" in race and "DA 743 ft" in race
    assert "degF, pack wear" in race and " thou" in race and " %, peak clutch" in race
    assert " K," not in race and " Pa" not in race
    for argv in (["simulate", "--track", track, "--units", "si"],
                 ["--units", "si", "simulate", "--track", track]):
        assert main(argv) == 0
        si = capsys.readouterr().out
        assert "295.37 K, 102303 Pa" in si and "DA 227 m" in si and " mm" in si
        assert "degF" not in si and "inHg" not in si and "thou" not in si


def test_simulate_files_carry_their_units(tmp_path, capsys):
    csv, parquet = tmp_path / "run.csv", tmp_path / "run.parquet"
    assert main(["simulate", "--out", str(csv), "--json"]) == 0
    header, units = csv.read_text().splitlines()[:2]
    row = dict(zip(header.split(","), units.split(","), strict=True))
    assert row["time_s"] == "s" and row["clutch_temp_K"] == "K" and row["tyre_slip"] == "1"
    assert row["engine_speed_rad_s"] == "rad/s" and row["cannon_pressure_Pa"] == "Pa"
    assert main(["simulate", "--out", str(parquet), "--json"]) == 0
    schema = pq.read_schema(parquet)
    assert schema.field("wear_m").metadata[b"unit"] == b"m"
    assert schema.field("accel_m_s2").metadata[b"unit"] == b"m/s2"
    assert main(["inspect", str(csv)]) == 0  # the units row reads back
    out = capsys.readouterr().out
    assert "engine_speed_rad_s" in out and " rpm" in out


def test_conversions_and_formatters():
    assert K_to_F(373.15) == pytest.approx(212.0)
    assert fmt_temperature(373.15) == "212 degF" and fmt_temperature(373.15, "si") == "373 K"
    assert fmt_barometer(101325.0) == "29.92 inHg"
    assert fmt_wear(0.001) == "39.4 thou" and fmt_wear(0.001, "si") == "1.000 mm"
    assert fmt_slip(0.128) == "12.8 %" and fmt_slip(0.128, "si") == "0.128"
    v, u = display("engine_speed_rad_s", 2 * math.pi * 100)
    assert (round(v), u) == (6000, "rpm")
    assert display("tyre_slip", 0.2) == (pytest.approx(20.0), "%")
    assert display("wear_m", 0.000254) == (pytest.approx(10.0), "thou")
    assert display_delta("clutch_temp_K", 10.0) == (pytest.approx(18.0), "degF")
    assert display("clutch_temp_K", 300.0, "si") == (300.0, "K")
    assert column_unit("mph_1000ft") == "mph" and column_unit("peak_boost_psi") == "psi"
    rho = air_density_kg_m3(288.15, 101325.0, 0.0)
    assert air_summary({"density_kg_m3": rho}) == f"{rho:.4f} kg/m3, DA 0 ft"


def test_sweep_and_fit_summaries_show_the_weather_with_density_altitude():
    from collections import defaultdict
    from types import SimpleNamespace

    from tuner.commands.sweep import report_text
    from tuner.identify.report import summary_text
    from tuner.search.conditions import describe

    ps = ParameterSet.load(track="reading_2021")
    summary = defaultdict(int, {  # the trial counts 0, whichever the report counts
        "study": "s", "wall_s": 1.0, "conditions": describe(ps), "objective": "et_1000ft_s",
        "target_s": None, "second_objective": None, "top": [], "files": {}, "notes": []})
    race, si = report_text(summary), report_text(summary, "si")
    assert "72.0 degF, 30.21 inHg, 67 % RH, 1.1986 kg/m3, DA 743 ft" in race
    assert "295.37 K, 102302 Pa" in si and "DA 227 m" in si
    run = SimpleNamespace(name="ref", params=ps, rms={"engine_speed_rad_s": 2 * math.pi},
                          sigma={"engine_speed_rad_s": math.pi})
    res = SimpleNamespace(cost=1.0, polished=False, status="ok", success=True, iterations=3,
                          wall_s=1.0, runs=[run], warnings=[])
    text = summary_text(res)
    assert "air 72.0 degF, 30.21 inHg, 67 % RH" in text and "DA 743 ft" in text
    assert "RH" in text and "60 rpm" in text.replace("        ", " ") and "2.00 sigma" in text
    assert "6.283 rad/s" in summary_text(res, "si").replace("     ", " ")


def test_sweep_top_table_margins_in_race_units_and_si():
    """The top-setups table gives a margin to the tyre-slip limit in %, to the clutch
    temperature in degF (a difference: 1.8 x K) and to wear in thousandths; SI on request."""
    from tuner.search.report import table

    entry = {"rank": 1, "trial": 7, "increments_s": {"et_60ft_s": 0.85}, "values": [3.8],
             "params": {"primary_added_mass_g": 15.5},
             "margins": {"peak_tyre_slip_max": 0.012, "peak_clutch_temp_K_max": 50.0,
                         "wear_mm_max": 0.254}}
    race = table({"top": [entry]}).splitlines()
    si = table({"top": [entry]}, "si").splitlines()
    assert "m:slip %" in race[0] and "m:temp F" in race[0] and "m:wear thou" in race[0]
    assert race[1].split()[-3:] == ["1.20", "90", "10"], race
    assert "m:temp K" in si[0] and "m:wear mm" in si[0]
    assert si[1].split()[-3:] == ["0.0120", "50", "0.2540"], si

