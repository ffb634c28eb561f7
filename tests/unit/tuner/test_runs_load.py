"""tuner.runs: loading a user's log (CSV, Parquet, MDF), units, alignment, window, sidecars."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tuner.runs import RunFileError, load_run
from tuner.runs.channels import guess
from tuner.runs.units import parse_unit

MAP = """
[columns.RPM]
channel = "engine_speed_rad_s"
unit = "rpm"
rate_hz = 100
[columns.DS]
channel = "driveshaft_speed_rad_s"
unit = "rpm"
[columns.MPH]
channel = "vehicle_speed_m_s"
unit = "mph"
[columns.BAR]
channel = "cannon_pressure_Pa"
unit = "bar"
rate_hz = 50
[columns.G]
channel = "accel_m_s2"
unit = "g"
[columns.TPS]
channel = "throttle"
unit = "%"
"""


def user_log(hit_s: float = 0.5, lift_s: float = 3.0, end_s: float = 4.0, dt: float = 0.01):
    """A clean, plausible log without the model: (time, columns) in file units."""
    t = np.round(np.arange(0.0, end_s, dt), 3)
    tm = t - hit_s
    on = tm >= 0
    rpm = np.where(on, np.minimum(4200 + 40000 * tm, 8200.0), 4200.0)
    ds = np.where(on, np.minimum(2500 * np.maximum(tm, 0), 8000.0), 0.0)
    mph = np.where(on, 60 * np.maximum(tm, 0), 0.0)
    bar = np.where(on, 40.0 - 10 * np.maximum(tm, 0), 10.0)
    g = np.where(on, 4.0, 0.0)
    tps = np.where(on & (tm < lift_s), 100.0, 20.0)
    return t, {"RPM": rpm, "DS": ds, "MPH": mph, "BAR": bar, "G": g, "TPS": tps}


def write_csv(path, t, cols, slow=("BAR",), units_row=True):
    lines = ["Time," + ",".join(cols)]
    if units_row:
        lines.append("s," + ",".join({"RPM": "rpm", "DS": "rpm", "MPH": "mph", "BAR": "bar",
                                      "G": "g", "TPS": "%"}.get(c, "") for c in cols))
    for i, ti in enumerate(t):
        cells = [f"{ti:.3f}"]
        for c, v in cols.items():
            cells.append("" if (c in slow and i % 2) else f"{v[i]:.3f}")
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def user_csv(tmp_path):
    t, cols = user_log()
    (tmp_path / "map.toml").write_text(MAP)
    return write_csv(tmp_path / "pass1.csv", t, cols), tmp_path / "map.toml"


def test_units_convert_to_si():
    assert parse_unit("rpm").to_si * 60 == pytest.approx(2 * math.pi)
    assert parse_unit("mph").to_si == pytest.approx(0.44704)
    assert parse_unit("km/h").to_si == pytest.approx(1 / 3.6)
    assert parse_unit("psi").to_si == pytest.approx(6894.757, rel=1e-6)
    assert parse_unit("bar").to_si == 1e5 and parse_unit("kPa").to_si == 1e3
    assert parse_unit("g").to_si == pytest.approx(9.80665)
    assert parse_unit("m/s²").name == "m/s2" and parse_unit("%").to_si == 0.01
    assert parse_unit("furlongs") is None


@pytest.mark.parametrize("column, channel, unit", [
    ("engine_rpm", "engine_speed_rad_s", "rpm"), ("vehicle_mph", "vehicle_speed_m_s", "mph"),
    ("cannon_psi", "cannon_pressure_Pa", "psi"), ("accel_g", "accel_m_s2", "g"),
    ("throttle_pct", "throttle", "%"), ("driveshaft_speed_rad_s", "driveshaft_speed_rad_s",
                                       "rad/s"), ("wheel_km_h", "wheel_speed_m_s", "km/h")])
def test_column_names_by_convention(column, channel, unit):
    ch, u = guess(column)
    assert ch == channel and u.name == unit


def test_user_csv_with_channel_map(user_csv):
    path, cmap = user_csv
    run = load_run(path, channel_map=cmap)
    assert set(run.channels) == {"engine_speed_rad_s", "driveshaft_speed_rad_s",
                                 "vehicle_speed_m_s", "cannon_pressure_Pa", "accel_m_s2",
                                 "throttle"}
    assert run.rates_hz["engine_speed_rad_s"] == pytest.approx(100.0)
    assert run.rates_hz["cannon_pressure_Pa"] == pytest.approx(50.0)
    assert run.provenance["hit_logger_time_s"] == pytest.approx(0.5, abs=0.011)
    assert run.window[0] == 0.0 and run.window[1] == pytest.approx(3.0, abs=0.02)
    assert run.provenance["window_from"] == "driver lift in throttle"
    late = run.data[run.data.time_s > 1.0].iloc[0]
    assert late.engine_speed_rad_s == pytest.approx(8200 * 2 * math.pi / 60)
    assert run.data.accel_m_s2.max() == pytest.approx(4 * 9.80665)
    bar = run.data.cannon_pressure_Pa.to_numpy()
    assert np.isnan(bar[1::2]).all() and bar[0] == pytest.approx(10e5)
    assert run.setup is None and run.track is None and run.timeslip is None
    assert run.warnings == []


def test_channel_map_from_sidecar_and_hints(user_csv):
    path, cmap = user_csv
    path.with_suffix(".toml").write_text(
        'synthetic = false\nsource = "test"\nchannel_map = "map.toml"\nhit_s = 0.52\n'
        'until_s = 2.0\n[track]\nname = "t"\ndistance_ft = 1000.0\nrollout_m = 0.3\n'
        'grip_factor = 1.0\n[track.air]\ndensity_kg_m3 = 1.2\n')
    run = load_run(path)
    assert run.provenance["hit_logger_time_s"] == 0.52
    assert run.provenance["hit_from"] == "hit_s in the sidecar"
    assert run.window == (0.0, 2.0) and run.provenance["window_from"] == "until_s in the sidecar"
    assert run.track["air"]["density_kg_m3"] == 1.2 and run.provenance["synthetic"] is False


def test_marker_channel_sets_the_hit(tmp_path):
    t, cols = user_log(hit_s=0.5)
    cols["MARK"] = (t >= 0.6).astype(float)
    (tmp_path / "m.toml").write_text(MAP + '[columns.MARK]\nchannel = "marker"\nunit = "1"\n')
    run = load_run(write_csv(tmp_path / "r.csv", t, cols, units_row=False), tmp_path / "m.toml")
    assert run.provenance["hit_from"] == "marker channel"
    assert run.provenance["hit_logger_time_s"] == pytest.approx(0.6)


def test_names_by_convention_without_a_map(tmp_path):
    t, cols = user_log()
    named = {"engine_rpm": cols["RPM"], "driveshaft_rpm": cols["DS"], "vehicle_mph": cols["MPH"],
             "throttle_pct": cols["TPS"], "egt_left": cols["G"]}
    run = load_run(write_csv(tmp_path / "r.csv", t, named, slow=(), units_row=False))
    assert "engine_speed_rad_s" in run.channels and "throttle" in run.channels
    assert any("egt_left" in w for w in run.warnings)


def test_parquet_with_units_in_metadata(tmp_path):
    from tuner.runs.parquet_log import write_parquet

    t, cols = user_log()
    path = tmp_path / "r.parquet"
    write_parquet(str(path), t, {"engine_rpm": (cols["RPM"], "rpm"),
                                 "driveshaft_rpm": (cols["DS"], "rpm"),
                                 "cannon": (cols["BAR"], "bar"),
                                 "throttle": (cols["TPS"], "%")}, {"engine_rpm": 100.0})
    run = load_run(path)
    assert run.provenance["format"] == "parquet"
    assert run.data.cannon_pressure_Pa.iloc[0] == pytest.approx(10e5)
    assert run.window[1] == pytest.approx(3.0, abs=0.02)


def test_parquet_declared_rate_checked(tmp_path):
    from tuner.runs.parquet_log import write_parquet

    t, cols = user_log()
    path = tmp_path / "r.parquet"
    write_parquet(str(path), t, {"engine_rpm": (cols["RPM"], "rpm"),
                                 "driveshaft_rpm": (cols["DS"], "rpm")}, {"engine_rpm": 20.0})
    with pytest.raises(RunFileError, match=r"r.parquet, channel engine_rpm: declared 20 Hz"):
        load_run(path)


def test_mdf_without_asammdf_says_how_to_install(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_asammdf(name, *a, **k):
        if name.startswith("asammdf"):
            raise ImportError("no asammdf")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_asammdf)
    monkeypatch.setattr("tuner.runs.mdf_log.IN_CHILD", False)  # the import is in this process
    (tmp_path / "r.mf4").write_bytes(b"MDF     4.10")
    with pytest.raises(RunFileError, match=r"pip install 'topfuel-clutch-tuner\[mdf\]'"):
        load_run(tmp_path / "r.mf4")


def test_timeslip(tmp_path):
    p = tmp_path / "slip.timeslip.csv"
    p.write_text("# a slip\nmark_ft,et_s,mph\n60,0.85,\n330,2.15,\n660,3.04,288.1\n"
                 "1000,3.78,322.2\n")
    run = load_run(p)
    assert run.timeslip == {"et_60ft_s": 0.85, "et_330ft_s": 2.15, "et_660ft_s": 3.04,
                            "mph_660ft": 288.1, "et_1000ft_s": 3.78, "mph_1000ft": 322.2}
    assert run.channels == [] and run.window == (0.0, 3.78)
    p.write_text("mark_ft,et_s,mph\n60,0.85,\n330,0.80,\n")
    with pytest.raises(RunFileError, match=r"slip.timeslip.csv line 3, channel et_s"):
        load_run(p)


def test_sidecar_setup_is_checked_against_the_model(user_csv):
    path, cmap = user_csv
    path.with_suffix(".toml").write_text('[setup]\nname = "x"\n[setup.fingers]\n'
                                         'added_mass_g = [1.0, 2.0]\n')
    with pytest.raises(RunFileError, match=r"pass1.toml: .*setup"):
        load_run(path, cmap)


def test_unknown_sidecar_key(user_csv):
    path, cmap = user_csv
    path.with_suffix(".toml").write_text('untill_s = 3.0\n')
    with pytest.raises(RunFileError, match="unknown key 'untill_s'"):
        load_run(path, cmap)


def test_samples_in_window(user_csv):
    path, cmap = user_csv
    run = load_run(path, cmap)
    s = run.samples("cannon_pressure_Pa")
    assert s.time_s.min() >= 0.0 and s.time_s.max() <= run.window[1]
    assert not s.cannon_pressure_Pa.isna().any()


def test_mdf_channels_on_their_own_time_stamps(tmp_path, monkeypatch):
    """The MDF reader, against a stand-in for asammdf (channels with their own stamps)."""
    import sys
    import types
    from dataclasses import dataclass

    t, cols = user_log()

    @dataclass
    class Signal:
        name: str
        samples: np.ndarray
        timestamps: np.ndarray
        unit: str

    class MDF:
        def __init__(self, path):
            self.path = path

        def iter_channels(self):
            yield Signal("EngRPM", cols["RPM"], t, "rpm")
            yield Signal("DS", cols["DS"], t, "rpm")
            yield Signal("Cannon", cols["BAR"][::5], t[::5], "bar")

    monkeypatch.setitem(sys.modules, "asammdf", types.SimpleNamespace(MDF=MDF))
    monkeypatch.setattr("tuner.runs.mdf_log.IN_CHILD", False)  # the stand-in is here only
    (tmp_path / "m.toml").write_text('[columns.EngRPM]\nchannel = "engine_speed_rad_s"\n'
                                     '[columns.DS]\nchannel = "driveshaft_speed_rad_s"\n'
                                     '[columns.Cannon]\nchannel = "cannon_pressure_Pa"\n'
                                     'rate_hz = 20\n')
    (tmp_path / "r.mf4").write_bytes(b"stand-in")
    run = load_run(tmp_path / "r.mf4", tmp_path / "m.toml")
    assert run.provenance["format"] == "mdf"
    assert run.rates_hz["cannon_pressure_Pa"] == pytest.approx(20.0)
    assert run.data.cannon_pressure_Pa.notna().sum() == len(t[::5])


@pytest.mark.parametrize("sidecar, fragment", [
    ("setup = 3\n", "setup must be a table"),
    ("synthetic = \"yes\"\n", "synthetic must be true or false"),
    ("until_s = \"4.4\"\n", "until_s must be a number"),
    ("hit_s = 99.0\n", "hit_s = 99 s is outside the log"),
    ("channel_map = \"nowhere.toml\"\n", "not found"),
    ("[track\n", "malformed TOML"),
])
def test_bad_sidecar_is_named(user_csv, sidecar, fragment):
    path, cmap = user_csv
    path.with_suffix(".toml").write_text(sidecar)
    with pytest.raises(RunFileError, match="pass1.toml") as info:
        load_run(path, cmap if "channel_map" not in sidecar else None)
    assert fragment in str(info.value)


@pytest.mark.parametrize("text, fragment", [
    ("[time]\nunit = 3\n[columns.RPM]\nchannel = \"engine_speed_rad_s\"\n", "[time] takes"),
    ("[columns.RPM]\nchannel = \"engine_speed_rad_s\"\nunit = 7\n", "unit must be a string"),
    ("[columns.RPM]\nunit = \"rpm\"\n", "needs channel"),
    ("[columns.RPM]\nchannel = \"engine_speed_rad_s\"\nrate_hz = -1\n", "rate_hz must be"),
    ("[time]\nunit = \"h\"\n[columns.RPM]\nchannel = \"engine_speed_rad_s\"\n", "not s or ms"),
    ("[columns]\n", "no [columns"),
    ("colums = 1\n", "unknown key 'colums'"),
])
def test_bad_channel_map_is_named(user_csv, text, fragment):
    path, cmap = user_csv
    cmap.write_text(text)
    with pytest.raises(RunFileError) as info:
        load_run(path, cmap)
    assert fragment in str(info.value)
