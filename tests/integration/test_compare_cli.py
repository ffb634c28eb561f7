"""``tuner compare``: a log, its fitted simulation and a proposed setup in one table and one
PNG; delta time against the first item; bad items are one line and exit 2."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
import tomli_w

from model.params.io import DATA_DIR
from tuner.cli import main

ROOT = Path(__file__).resolve().parents[2]
LOG = ROOT / "datasets" / "runs" / "ref01_santa_pod_baseline.csv"
SETUP = DATA_DIR / "setups" / "lex_joon_top_fuel.toml"
MARKS = (60, 330, 660, 1000, 1320)


def _toml(path: Path) -> dict:
    return tomllib.loads(path.read_text())


@pytest.fixture
def fitted(tmp_path: Path) -> Path:
    """What `tuner fit --out fitted.toml` writes for ref01 (by hand: a fit takes two
    minutes): the car under a new name, friction 3 % down, and the run's setup beside it."""
    car = _toml(DATA_DIR / "cars" / "lex_joon_top_fuel.toml")
    car["name"] = "lex_joon_top_fuel_fit_ref01_santa_pod_baseline"
    mu = car["clutch"]["mu"]
    mu["value"] = [[v * 0.97 for v in row] for row in mu["value"]]
    (tmp_path / "fitted.toml").write_text(tomli_w.dumps(car))
    setup = _toml(LOG.with_suffix(".toml"))["setup"]
    (tmp_path / "fitted.ref01_santa_pod_baseline.setup.toml").write_text(tomli_w.dumps(setup))
    return tmp_path / "fitted.toml"


def _setup(tmp_path: Path, name: str, **changes) -> Path:
    doc = _toml(SETUP)
    doc["name"] = name
    for key, value in changes.items():
        table, leaf = key.split("__")
        doc[table][leaf] = value
    p = tmp_path / f"{name}.toml"
    p.write_text(tomli_w.dumps(doc))
    return p


def test_log_fitted_and_proposed_in_one_png(tmp_path, fitted, capsys):
    proposed = _setup(tmp_path, "proposed", timers__fire_s=[0.55, 0.9, 1.25, 1.55, 1.85, 2.1])
    png = tmp_path / "cmp.png"
    assert main(["compare", str(LOG), str(fitted), f"mine={proposed}", "--plot", str(png),
                 "--axis", "distance"]) == 0
    out = capsys.readouterr().out
    assert png.stat().st_size > 50_000  # seven panels of curves, not an empty canvas
    head, *rows = out.splitlines()
    assert "60 ft" in head and "1320 ft" in head and "mph" in head
    table = rows[:rows.index(next(r for r in rows if r.startswith("delta time")))]
    assert [r.split()[0] for r in table] == ["ref01_santa_pod_baseline",
                                             "ref01_santa_pod_baseline", "mine"]
    assert "simulated on the track of the log ref01_santa_pod_baseline" in out

    assert main(["compare", str(LOG), str(fitted), f"mine={proposed}", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    items = doc["items"]
    assert [i["kind"] for i in items] == ["log", "fitted", "setup"]
    assert all(items[0][f"delta_{ft}ft_s"] == 0.0 for ft in (60, 330, 660, 1000))
    # the fitted car on its own run lands within a few hundredths of the log at every mark
    assert all(abs(items[1][f"delta_{ft}ft_s"]) < 0.05 for ft in (60, 330, 660, 1000))
    assert items[1]["timers_s"] == pytest.approx([0.51, 0.86, 1.21, 1.52, 1.83, 2.1])


def test_delta_time_zero_against_itself_and_positive_when_slower(tmp_path, capsys):
    slower = _setup(tmp_path, "weak_spark", engine__spark_fraction_of_mbt=0.6)
    assert main(["compare", str(SETUP), str(slower), str(SETUP), "--json"]) == 0
    base, weak, again = json.loads(capsys.readouterr().out)["items"]
    assert again["label"] == "lex_joon_default #2"
    for ft in MARKS:
        assert base[f"delta_{ft}ft_s"] == 0.0 and again[f"delta_{ft}ft_s"] == 0.0
        assert weak[f"delta_{ft}ft_s"] > 0.0, ft
    assert weak["delta_1320ft_s"] > weak["delta_60ft_s"]  # the deficit grows down the track


def test_delta_curve_of_a_trace_against_itself_is_zero():
    from model import ParameterSet, simulate
    from tuner.traces import delta_time, from_simulation

    sim = simulate(ParameterSet.load(), rate_hz=100.0)
    tr = from_simulation("a", sim, "setup", "bundled")
    dt = delta_time(tr, tr)
    assert len(dt) > 1000 and dt["delta_s"].abs().max() == 0.0
    # cut at the finish line: the last sample is the first one past it
    d = tr.distance_past_start_ft()
    assert d[-1] >= 1320.0 > d[-2]


@pytest.mark.parametrize("item, words", [
    ("missing.csv", "missing.csv: no such file"),
    ("track", "a track file, neither a setup TOML"),
    ("other", "neither a setup TOML ([fingers], [timers]) nor a car TOML"),
    ("lonely_car", "lonely_car.toml: a car with no lonely_car.<run>.setup.toml beside it"),
])
def test_bad_item_is_one_line_and_exit_2(tmp_path, capsys, item, words):
    files = {"track": DATA_DIR / "tracks" / "santa_pod.toml",
             "other": ROOT / "pyproject.toml",
             "lonely_car": tmp_path / "lonely_car.toml"}
    (tmp_path / "lonely_car.toml").write_text((DATA_DIR / "cars" / "lex_joon_top_fuel.toml")
                                              .read_text())
    arg = str(files.get(item, tmp_path / item))
    png = tmp_path / "never.png"
    assert main(["compare", str(SETUP), arg, "--plot", str(png)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "Traceback" not in err[0]
    assert not png.exists()
