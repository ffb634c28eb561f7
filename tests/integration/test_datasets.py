"""The bundled datasets: every reference run and timeslip loads with the expected channels,
window and conditions; regenerating a run reproduces the committed bytes; the README lists
every file; ``tuner inspect`` works on every file."""

from __future__ import annotations

import importlib.util
import json
import sys
import tomllib
from pathlib import Path

import pytest

import model
from tuner.cli import main
from tuner.runs import load_run

DATASETS = Path(__file__).resolve().parents[2] / "datasets"
TRUTH = tomllib.loads((DATASETS / "truth" / "runs.toml").read_text())


def _script():
    spec = importlib.util.spec_from_file_location("make_reference_runs",
                                                  DATASETS / "make_reference_runs.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up here
    spec.loader.exec_module(mod)
    return mod


GEN = _script()
RUN_FILES = sorted(p for p in (DATASETS / "runs").iterdir()
                   if p.suffix in (".csv", ".parquet"))
SLIPS = sorted((DATASETS / "timeslips").glob("*.timeslip.csv"))
CHANNELS = {"engine_speed_rad_s", "driveshaft_speed_rad_s", "wheel_speed_m_s",
            "vehicle_speed_m_s", "cannon_pressure_Pa", "accel_m_s2", "throttle"}


def test_six_reference_runs_with_different_setups_and_tracks():
    assert len(RUN_FILES) >= 6 and {p.stem for p in RUN_FILES} == set(TRUTH["runs"])
    runs = [load_run(p) for p in RUN_FILES]
    assert len({json.dumps(r.setup, sort_keys=True) for r in runs}) == len(runs)
    assert len({json.dumps(r.track, sort_keys=True) for r in runs}) >= 5


def test_the_hit_is_found_within_3_ms_from_the_engine_surge():
    """The hit from the engine's surge off the launch rpm is within 3 ms of the truth on every
    bundled run (the fit's time base: a few ms off shifts every fitted timer by as much);
    control: the driveshaft alone (half a 10 ms sample, and it rings at the hit) misses 3 ms
    on some of them."""
    import numpy as np

    from tuner.runs import align

    err_surge, err_shaft = [], []
    for path in RUN_FILES:
        run = load_run(path)
        true_s = TRUTH["runs"][path.stem]["hit_logger_time_s"]
        assert run.provenance["hit_from"].startswith("engine surge")
        err_surge.append(abs(run.provenance["hit_logger_time_s"] - true_s))
        # the driveshaft's own estimate on the same samples, in logger time
        t = run.data["time_s"].to_numpy() + run.provenance["hit_logger_time_s"]
        shaft = align.hit_from_driveshaft(t, run.data["driveshaft_speed_rad_s"].to_numpy())[0]
        err_shaft.append(abs(shaft - true_s))
    assert max(err_surge) < 0.003, err_surge
    assert 0.003 < max(err_shaft) < 0.010, err_shaft  # the control: within a sample, no better
    assert np.mean(err_surge) < 0.5 * np.mean(err_shaft)


@pytest.mark.parametrize("path", RUN_FILES, ids=lambda p: p.stem)
def test_reference_run_loads_as_generated(path):
    run = load_run(path)
    spec = {s.name: s for s in GEN.RUNS}[path.stem]
    truth = TRUTH["runs"][path.stem]
    assert set(run.channels) == CHANNELS and run.warnings == []
    for c in CHANNELS:
        want = 50.0 if c in ("cannon_pressure_Pa", "throttle") else 100.0
        assert run.rates_hz[c] == pytest.approx(want, rel=1e-6)
    # t = 0 within one 10 ms sample of the true hit; the window ends at the lift (4.4 s, 50 Hz
    # throttle)
    assert abs(run.provenance["hit_logger_time_s"] - truth["hit_logger_time_s"]) < 0.010
    assert run.window[0] == 0.0 and run.window[1] == pytest.approx(truth["lift_s"], abs=0.035)
    assert run.provenance["window_from"] == "driver lift in throttle"
    assert run.provenance["synthetic"] is True and run.provenance["notes"].startswith("SYNTHETIC")
    assert run.setup == GEN._setup_doc(spec) and run.setup["driver"]["lift_s"] == 4.4
    assert run.track == GEN._track_doc(spec)
    model.ParameterSet.from_docs(GEN.true_car(), run.setup, run.track)
    # physically sane in SI: ~8000+ rpm engine, 280+ mph at the lift, ~4 g launch
    w = run.data[(run.data.time_s >= 0) & (run.data.time_s <= run.window[1])]
    assert 800 < w.engine_speed_rad_s.max() < 1000
    assert w.vehicle_speed_m_s.max() > 125 and 30 < w.accel_m_s2.max() < 60


@pytest.mark.parametrize("path", SLIPS, ids=lambda p: p.name)
def test_timeslip_loads(path):
    run = load_run(path)
    assert run.channels == [] and run.provenance["synthetic"] is False
    assert run.provenance["source"] and run.provenance["notes"].startswith("REAL")
    assert all(k.startswith(("et_", "mph_")) for k in run.timeslip)


def test_reading_2021_timeslips_and_weather():
    k = load_run(DATASETS / "timeslips" / "reading_2021_kalitta.timeslip.csv")
    lg = load_run(DATASETS / "timeslips" / "reading_2021_langdon.timeslip.csv")
    assert k.timeslip == {"et_60ft_s": 0.851, "et_330ft_s": 2.154, "et_660ft_s": 3.037,
                          "mph_660ft": 288.09, "et_1000ft_s": 3.780, "mph_1000ft": 322.19}
    assert lg.timeslip["et_1000ft_s"] == 3.813 and lg.timeslip["mph_1000ft"] == 321.27
    for r in (k, lg):
        assert r.window == (0.0, r.timeslip["et_1000ft_s"])
        assert r.track["distance_ft"] == 1000.0
        assert r.track["air"]["temperature_K"] == pytest.approx((72 - 32) / 1.8 + 273.15,
                                                                abs=0.01)
        assert r.track["air"]["relative_humidity"] == 0.67
        ps = model.ParameterSet.load(track=DATASETS.parent / "model/data/tracks/reading_2021.toml")
        assert r.track["air"] == ps.track["air"]


def test_truth_car_differs_from_the_default_car():
    true = model.ParameterSet.from_docs(
        tomllib.loads((DATASETS / "truth" / "true_car.toml").read_text()),
        model.ParameterSet.load().setup, model.ParameterSet.load().track)
    base = model.ParameterSet.load()
    for key in ("aero.drag_coefficient", "vehicle.fuel_burn_kg_per_s", "cannon.sensor_lag_s",
                "clutch.finger[1].base_mass_kg", "clutch.mu.value"):
        assert true.get(key) != base.get(key), key
    assert len(set(true.get("engine.multiplier.factor"))) > 3


@pytest.mark.parametrize("name", ["ref01_santa_pod_baseline", "ref06_dense_air_gear"])
def test_regenerating_reproduces_the_files_byte_for_byte(name, tmp_path):
    assert GEN.main(["--only", name, "--out", str(tmp_path)]) == 0
    fmt = TRUTH["runs"][name]["format"]
    for rel in (f"runs/{name}.{fmt}", f"runs/{name}.toml", "runs/logger.channels.toml"):
        assert (tmp_path / rel).read_bytes() == (DATASETS / rel).read_bytes(), (
            f"{rel} differs: the model or the script changed; regenerate with "
            "`python datasets/make_reference_runs.py` and commit")


def test_readme_lists_every_file():
    readme = (DATASETS / "README.md").read_text()
    files = [p for p in DATASETS.rglob("*") if p.is_file() and "__pycache__" not in p.parts
             and p.name != "README.md"]
    missing = [str(p.relative_to(DATASETS)) for p in files
               if str(p.relative_to(DATASETS)) not in readme]
    assert not missing, missing
    assert sum(p.stat().st_size for p in files) < 400_000


@pytest.mark.parametrize("path", RUN_FILES + SLIPS, ids=lambda p: p.name)
def test_inspect_every_bundled_file(path, capsys, tmp_path):
    assert main(["inspect", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["name"] and doc["warnings"] == []
    assert main(["inspect", str(path)]) == 0
    assert "warnings: 0" in capsys.readouterr().out
