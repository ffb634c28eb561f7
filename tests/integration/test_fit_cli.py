"""``tuner fit`` end to end on a reference run: JSON, fitted car, report; and its errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import model

ROOT = Path(__file__).resolve().parents[2]
REF01 = ROOT / "datasets" / "runs" / "ref01_santa_pod_baseline.csv"
pytestmark = pytest.mark.skipif(not REF01.is_file(), reason="reference runs not generated")


def tuner(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tuner.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def test_fit_json_out_and_report(tmp_path):
    out, rep = tmp_path / "fitted.toml", tmp_path / "report"
    r = tuner("fit", str(REF01), "--free", "aero,timers", "--window", "0,2.5",
              "--max-rate-hz", "50", "--json", "--out", str(out), "--report", str(rep))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["success"] and res["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level",
                                                "Shooting_Converged")
    for key in ("params", "stderr", "rms", "cost", "iterations", "wall_s"):
        assert key in res
    assert len(res["params"]) == 12 and set(res["params"]) == set(res["stderr"])
    assert set(res["rms"]) >= {"engine_speed_rad_s", "driveshaft_speed_rad_s"}
    assert "ipopt" in r.stderr  # progress goes to stderr with --json
    ps = model.ParameterSet.load(car=out)
    assert ps.car["aero"]["drag_coefficient"] == pytest.approx(
        res["params"]["car.aero.drag_coefficient"], rel=1e-5)  # 6 significant digits
    # a new name, the provenance and every fitted value with its error in the header
    text = out.read_text()
    assert ps.car["name"] == "lex_joon_top_fuel_fit_ref01_santa_pod_baseline"
    assert text.startswith("# Fitted by `tuner fit` on ") and "ref01_santa_pod_baseline" in text
    for name in res["params"]:
        assert f"#   {name} = " in text and "+-" in text, name
    # the run's fitted setup loads with the fitted car
    setup = tmp_path / "fitted.ref01_santa_pod_baseline.setup.toml"
    fitted = model.ParameterSet.load(car=out, setup=setup)
    assert fitted.setup["timers"]["fire_s"][0] == pytest.approx(
        res["params"]["setup.timers.fire_s[1]"], rel=1e-5)
    # the car's uncertainty beside it: the shared car parameters only, the fit's errors
    import pandas as pd

    post = pd.read_parquet(tmp_path / "fitted.posterior.parquet").set_index("name")
    assert "car.aero.drag_coefficient" in post.index
    assert not any(n.startswith("setup.") for n in post.index)  # the run's, not the car's
    assert post.loc["car.aero.drag_coefficient", "stderr"] == pytest.approx(
        res["stderr"]["car.aero.drag_coefficient"], rel=1e-9)
    for f in ("fit_ref01_santa_pod_baseline.png", "residuals_ref01_santa_pod_baseline.png",
              "parameters.csv", "parameters.md", "fit.json", "correlation.png"):
        assert (rep / f).is_file(), f


def _one_line_error(r: subprocess.CompletedProcess, code: int, text: str) -> None:
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("  ipopt")
             and not ln.startswith("fit:") and "homotopy" not in ln]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert text in lines[0], lines[0]


def test_unknown_group():
    _one_line_error(tuner("fit", str(REF01), "--free", "aero,gearbox"), 2,
                    "unknown free group 'gearbox'")


def test_window_outside_the_data():
    _one_line_error(tuner("fit", str(REF01), "--window", "0,9"), 2, "outside the data")


def test_corrupt_log(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("Time,Engine RPM\ns,rpm\n0.0,4000\n0.01,abc\n0.005,x\n")
    _one_line_error(tuner("fit", str(bad)), 2, "bad.csv")


def test_missing_run_file(tmp_path):
    _one_line_error(tuner("fit", str(tmp_path / "nope.csv")), 2, "nope.csv")


def test_solver_failure_exits_3_and_writes_no_car(tmp_path):
    out = tmp_path / "fitted.toml"
    r = tuner("fit", str(REF01), "--free", "clutch_mu,aero", "--window", "0,2.5",
              "--max-rate-hz", "50", "--max-iter", "2", "--out", str(out))
    assert r.returncode == 3, r.stderr
    assert "did not converge" in r.stderr and "Traceback" not in r.stderr
    assert "NOT converged" in r.stdout
    assert not out.exists()


def test_read_only_output_folder_is_refused_before_the_work():
    """/proc: no one can create a file there, root included (root ignores chmod)."""
    r = tuner("fit", str(REF01), "--out", "/proc/fitted.toml", "--report", "/proc/report")
    _one_line_error(r, 2, "not writable")
    assert "/proc" in r.stderr


def test_a_log_without_setup_or_track_says_which_defaults(tmp_path):
    """A log copied without its sidecar: the fit names the defaults it used, on one line."""
    import shutil

    log = tmp_path / "bare.csv"
    shutil.copy(REF01, log)
    shutil.copy(REF01.parent / "logger.channels.toml", tmp_path / "logger.channels.toml")
    r = tuner("fit", str(log), "--free", "aero", "--window", "0,1.2", "--max-rate-hz", "25",
              "--channel-map", str(tmp_path / "logger.channels.toml"))
    notes = [ln for ln in r.stdout.splitlines() if ln.startswith("note: bare")]
    assert len(notes) == 1 and "no setup and no track" in notes[0], r.stdout[-2000:]
