"""Parameter files (model/params): every bad input raises ModelInputError with a one-line
message naming the dotted key path and the file; a written set loads back identically."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import model
from model.params import write_toml
from model.params.io import DATA_DIR

CAR_FILE = DATA_DIR / "cars" / "lex_joon_top_fuel.toml"
SETUP_FILE = DATA_DIR / "setups" / "lex_joon_top_fuel.toml"
TRACK_FILE = DATA_DIR / "tracks" / "santa_pod.toml"
SOURCES = {"car": "my_car.toml", "setup": "my_setup.toml", "track": "my_track.toml"}


@pytest.fixture(scope="module")
def docs():
    return {k: tomllib.loads(p.read_text()) for k, p in
            (("car", CAR_FILE), ("setup", SETUP_FILE), ("track", TRACK_FILE))}


def _from_docs(docs, kind, mutate):
    d = copy.deepcopy(docs)
    mutate(d[kind])
    return model.ParameterSet.from_docs(d["car"], d["setup"], d["track"], SOURCES)


def _assert_names(exc: pytest.ExceptionInfo, key: str, source: str | None):
    msg = str(exc.value)
    assert "\n" not in msg, msg
    assert key in msg, msg
    if source is not None:
        assert source in msg, msg


def _setitem(path, value):
    def mutate(doc):
        node = doc
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value
    return mutate


def _delitem(path):
    def mutate(doc):
        node = doc
        for part in path[:-1]:
            node = node[part]
        del node[path[-1]]
    return mutate


def _finger(i, key, value):
    def mutate(doc):
        doc["clutch"]["finger"][i - 1][key] = value
    return mutate


CASES = [
    # (id, kind, mutate, key named in the message)
    ("unknown key", "car", _setitem(["vehicle", "masss_kg"], 1000.0), "vehicle.masss_kg"),
    ("unknown table", "setup", _setitem(["gearbox"], {"ratio": 1.0}), "gearbox"),
    ("missing key", "car", _delitem(["tyre", "pacejka_B"]), "tyre.pacejka_B"),
    ("missing table", "car", _delitem(["cannon"]), "cannon"),
    ("missing track key", "track", _delitem(["grip_factor"]), "grip_factor"),
    ("wrong type str", "car", _setitem(["vehicle", "mass_kg"], "heavy"), "vehicle.mass_kg"),
    ("wrong type bool", "setup", _setitem(["clutch", "discs"], True), "clutch.discs"),
    ("wrong type float for int", "setup", _setitem(["clutch", "preload_half_turns"], 4.5),
     "clutch.preload_half_turns"),
    ("wrong type scalar for array", "setup", _setitem(["timers", "fire_s"], 0.4),
     "timers.fire_s"),
    ("wrong type choice", "car", _setitem(["clutch", "radius_model"], "median"),
     "clutch.radius_model"),
    ("NaN", "car", _setitem(["aero", "drag_coefficient"], math.nan), "aero.drag_coefficient"),
    ("inf", "track", _setitem(["grip_factor"], math.inf), "grip_factor"),
    ("NaN in an array", "setup", lambda d: d["fingers"]["added_mass_g"].__setitem__(4, math.nan),
     "fingers.added_mass_g[5]"),
    ("NaN in a table", "car",
     lambda d: d["engine"]["torque_map"]["torque_Nm"][1].__setitem__(2, math.nan),
     "engine.torque_map.torque_Nm[2][3]"),
    ("negative mass", "car", _setitem(["vehicle", "mass_kg"], -1045.0), "vehicle.mass_kg"),
    ("negative finger mass", "car", _finger(3, "base_mass_kg", -0.03),
     "clutch.finger[3].base_mass_kg"),
    ("negative added mass", "setup",
     lambda d: d["fingers"]["added_mass_g"].__setitem__(0, -5.0), "fingers.added_mass_g[1]"),
    ("above bound", "car", _setitem(["tyre", "pacejka_C"], 5.0), "tyre.pacejka_C"),
    ("above bound track", "track", _setitem(["grip_factor"], 3.0), "grip_factor"),
    ("below bound int", "setup", _setitem(["clutch", "discs"], 0), "clutch.discs"),
    ("jet too big", "setup", lambda d: d["timers"]["jet_diameter_mm"].__setitem__(5, 9.0),
     "timers.jet_diameter_mm[6]"),
    ("timers out of order", "setup", _setitem(["timers", "fire_s"],
                                              [0.4, 0.8, 0.7, 1.55, 1.9, 2.2]), "timers.fire_s"),
    ("timers equal", "setup", _setitem(["timers", "fire_s"], [0.4, 0.8, 0.8, 1.55, 1.9, 2.2]),
     "timers.fire_s"),
    ("timer after the lift", "setup", _setitem(["driver", "lift_s"], 2.0), "timers.fire_s[6]"),
    ("grid not increasing", "car",
     _setitem(["aero", "downforce", "speed_m_s"], [0.0, 100.0, 60.0, 130.0, 160.0]),
     "aero.downforce.speed_m_s"),
    ("wrong array length fingers", "setup", _setitem(["fingers", "added_mass_g"], [8.0] * 17),
     "fingers.added_mass_g"),
    ("wrong array length jets", "setup", _setitem(["timers", "jet_diameter_mm"], [0.3] * 5),
     "timers.jet_diameter_mm"),
    ("wrong table length", "car", _setitem(["aero", "downforce", "coefficient"], [1.9] * 4),
     "aero.downforce.coefficient"),
    ("wrong matrix rows", "car",
     lambda d: d["engine"]["torque_map"].__setitem__("torque_Nm",
                                                       d["engine"]["torque_map"]["torque_Nm"][:1]),
     "engine.torque_map.torque_Nm"),
    ("wrong matrix row length", "car",
     lambda d: d["clutch"]["mu"]["value"][2].pop(), "clutch.mu.value"),
    ("no fingers", "car", lambda d: d["clutch"].__setitem__("finger", []), "clutch.finger"),
    ("starting finger beyond 18", "setup", _setitem(["clutch", "starting_finger"], 19),
     "clutch.starting_finger"),
    ("starting finger 0", "setup", _setitem(["clutch", "starting_finger"], 0),
     "clutch.starting_finger"),
    ("inner radius outside", "car", _setitem(["clutch", "r_inner_m"], 0.09), "clutch.r_inner_m"),
    ("cg behind the rear axle", "car", _setitem(["vehicle", "cg_to_front_m"], 8.0),
     "vehicle.cg_to_front_m"),
    ("cg too high for eq 24", "car", _setitem(["vehicle", "cg_height_m"], 1.5),
     "vehicle.cg_height_m"),
    ("air both ways", "track", lambda d: d["air"].__setitem__("density_kg_m3", 1.2), "air"),
    ("air missing", "track", _setitem(["air"], {}), "air"),
    ("humidity above 1", "track", lambda d: d["air"].__setitem__("relative_humidity", 1.5),
     "air.relative_humidity"),
]


@pytest.mark.parametrize(("kind", "mutate", "key"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_bad_documents_name_key_and_file(docs, kind, mutate, key):
    with pytest.raises(model.ModelInputError) as exc:
        _from_docs(docs, kind, mutate)
    _assert_names(exc, key, SOURCES[kind])
    assert exc.value.source == SOURCES[kind]


def test_error_carries_key_and_source_attributes(docs):
    with pytest.raises(model.ModelInputError) as exc:
        _from_docs(docs, "car", _finger(3, "base_mass_kg", -0.03))
    assert exc.value.key == "clutch.finger[3].base_mass_kg"
    assert exc.value.source == "my_car.toml"
    assert isinstance(exc.value, ValueError)


# -- files -------------------------------------------------------------------------------------

def test_malformed_toml_names_the_file(tmp_path):
    bad = tmp_path / "broken_car.toml"
    bad.write_text(CAR_FILE.read_text().replace("mass_kg = 1045.0", "mass_kg = = 1045.0", 1))
    with pytest.raises(model.ModelInputError) as exc:
        model.ParameterSet.load(car=bad)
    _assert_names(exc, "malformed TOML", str(bad))


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(model.ModelInputError) as exc:
        model.ParameterSet.load(car=tmp_path / "nope.toml")
    _assert_names(exc, "no such car file", str(tmp_path / "nope.toml"))
    with pytest.raises(model.ModelInputError) as exc:
        model.ParameterSet.load(car="no_such_bundled_car")
    _assert_names(exc, "no_such_bundled_car", None)


def _write_car(tmp_path: Path, mutate) -> Path:
    doc = tomllib.loads(CAR_FILE.read_text())
    mutate(doc)
    path = tmp_path / "car.toml"
    write_toml(doc, path)
    return path


@pytest.mark.parametrize(("mutate", "key"), [
    (_setitem(["vehicle", "masss_kg"], 1.0), "vehicle.masss_kg"),
    (_delitem(["tyre", "pacejka_D"]), "tyre.pacejka_D"),
    (_setitem(["vehicle", "mass_kg"], "1045"), "vehicle.mass_kg"),
    (_setitem(["cannon", "piston_area_m2"], math.nan), "cannon.piston_area_m2"),
    (_finger(18, "base_mass_kg", -1.0), "clutch.finger[18].base_mass_kg"),
    (_setitem(["clutch", "r_outer_m"], 2.0), "clutch.r_outer_m"),
], ids=["unknown", "missing", "type", "nan", "negative mass", "bound"])
def test_bad_car_file_on_disk(tmp_path, mutate, key):
    path = _write_car(tmp_path, mutate)
    with pytest.raises(model.ModelInputError) as exc:
        model.ParameterSet.load(car=path)
    _assert_names(exc, key, str(path))


def test_bad_setup_file_on_disk(tmp_path):
    doc = tomllib.loads(SETUP_FILE.read_text())
    doc["timers"]["fire_s"] = [0.4, 0.8, 1.2, 1.1, 1.9, 2.2]
    path = tmp_path / "setup.toml"
    write_toml(doc, path)
    with pytest.raises(model.ModelInputError) as exc:
        model.ParameterSet.load(setup=path)
    _assert_names(exc, "timers.fire_s", str(path))


# -- ps.set ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ps():
    return model.ParameterSet.load()


@pytest.mark.parametrize(("key", "value", "named"), [
    ("nosuch.key", 1.0, "nosuch.key"),
    ("vehicle.masss_kg", 1.0, "vehicle.masss_kg"),
    ("vehicle", 1.0, "vehicle"),
    ("clutch.finger[2]", 1.0, "clutch.finger[2]"),
    ("timers.fire_s[0]", 1.0, "timers.fire_s[0]"),
    ("timers.fire_s[x]", 1.0, "timers.fire_s[x]"),
    ("vehicle.mass_kg", "heavy", "vehicle.mass_kg"),
    ("vehicle.mass_kg", math.nan, "vehicle.mass_kg"),
    ("vehicle.mass_kg", -5.0, "vehicle.mass_kg"),
    ("timers.fire_s[2]", 0.3, "timers.fire_s"),
    ("fingers.added_mass_g", [8.0] * 17, "fingers.added_mass_g"),
    ("clutch.starting_finger", 19, "clutch.starting_finger"),
    ("setup.clutch.r_outer_m", 0.1, "setup.clutch.r_outer_m"),  # prefix picks the wrong file
])
def test_set_bad_input(ps, key, value, named):
    with pytest.raises(model.ModelInputError) as exc:
        ps.set(key, value)
    _assert_names(exc, named, None)


@pytest.mark.parametrize("key", ["timers.fire_s[7]", "clutch.finger[19].base_mass_kg"])
def test_set_index_out_of_range(ps, key):
    with pytest.raises(model.ModelInputError) as exc:
        ps.set(key, 3.0)
    _assert_names(exc, key, None)
    with pytest.raises(model.ModelInputError):
        ps.get(key)


def test_set_changes_one_value_and_leaves_the_original(ps):
    new = ps.set("clutch.preload_half_turns", 8)
    assert new.get("clutch.preload_half_turns") == 8
    assert ps.get("clutch.preload_half_turns") == 4
    assert new.set("timers.fire_s[6]", 2.6).get("timers.fire_s[6]") == 2.6
    assert ps.set("car.clutch.finger[2].base_mass_kg", 0.04).car["clutch"]["finger"][1][
        "base_mass_kg"] == 0.04


# -- round trip --------------------------------------------------------------------------------

def test_round_trip_through_written_files(tmp_path, ps):
    ps2 = ps.set("timers.fire_s[6]", 2.45).set("fingers.added_mass_g[3]", 19.5)
    paths = {}
    for kind, doc in ps2.to_docs().items():
        paths[kind] = tmp_path / f"{kind}.toml"
        write_toml(doc, paths[kind], header=f"round trip of the {kind} file")
    back = model.ParameterSet.load(car=paths["car"], setup=paths["setup"], track=paths["track"])
    assert back.to_docs() == ps2.to_docs()
    assert back.sources == {k: str(v) for k, v in paths.items()}
    lay1, p1 = model.build_layout(ps2)
    lay2, p2 = model.build_layout(back)
    assert lay1.names == lay2.names and lay1.struct == lay2.struct
    np.testing.assert_array_equal(p1, p2)
    # writing is atomic: no temporary file is left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["car.toml", "setup.toml", "track.toml"]


def test_with_setup_checks_only_the_setup_and_gives_what_from_docs_gives():
    ps = model.ParameterSet.load()
    setup = {k: dict(v) if isinstance(v, dict) else v for k, v in ps.setup.items()}
    setup["clutch"]["preload_half_turns"] = 3
    a = ps.with_setup(setup, "new.toml")
    b = model.ParameterSet.from_docs(ps.car, setup, ps.track, dict(ps.sources, setup="new.toml"))
    assert (a.car, a.setup, a.track, a.sources) == (b.car, b.setup, b.track, b.sources)
    assert a.car is ps.car and b.car is not ps.car  # shared, not validated again
    bad = dict(setup, clutch=dict(setup["clutch"], starting_finger=99))
    with pytest.raises(model.ModelInputError, match="new.toml"):
        ps.with_setup(bad, "new.toml")
