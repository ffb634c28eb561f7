"""Reading, checking, changing and writing the car, setup and track files (TOML)."""

from __future__ import annotations

import copy
import os
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from ..air import (
    air_density_kg_m3,
    air_to_si,
    density_altitude_ft,
    pressure_at_altitude_Pa,
)
from ..errors import ModelInputError
from .spec import SCHEMAS, Leaf
from .validate import validate

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
KINDS = ("car", "setup", "track")
_FOLDERS = {"car": "cars", "setup": "setups", "track": "tracks"}


def bundled(kind: str) -> list[str]:
    """Names of the parameter files of one kind shipped with the model."""
    return sorted(p.stem for p in (DATA_DIR / _FOLDERS[kind]).glob("*.toml"))


def resolve(kind: str, name_or_path: str | os.PathLike) -> Path:
    """A bundled name (``lex_joon_top_fuel``) or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or os.sep in str(name_or_path):
        if not p.is_file():
            raise ModelInputError(f"no such {kind} file", source=str(p))
        return p
    q = DATA_DIR / _FOLDERS[kind] / f"{name_or_path}.toml"
    if not q.is_file():
        raise ModelInputError(
            f"unknown {kind} {str(name_or_path)!r} (bundled: {', '.join(bundled(kind))})")
    return q


def read_toml(path: str | os.PathLike) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ModelInputError(f"malformed TOML: {exc}", source=str(path)) from None
    except OSError as exc:
        raise ModelInputError(f"cannot read: {exc.strerror}", source=str(path)) from None


def write_toml(doc: dict, path: str | os.PathLike, header: str = "") -> None:
    """Write atomically: a temporary file in the same folder, then rename."""
    path = Path(path)
    text = tomli_w.dumps(doc)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + "\n" + text
    fd, tmp = tempfile.mkstemp(dir=path.parent or ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a parameter file is for sharing
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@dataclass
class ParameterSet:
    """A car, a setup and a track, checked together. Values in the units of their keys."""

    car: dict
    setup: dict
    track: dict
    sources: dict[str, str] = field(default_factory=dict)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def load(cls, car: str | os.PathLike = "lex_joon_top_fuel",
             setup: str | os.PathLike | None = None,
             track: str | os.PathLike | None = None) -> ParameterSet:
        """Load from bundled names or paths. The car's bundled setup is the default setup."""
        car_path = resolve("car", car)
        car_doc = read_toml(car_path)
        if setup is None:
            base = car_doc.get("name", car_path.stem) if isinstance(car_doc, dict) else None
            setup = base if base in bundled("setup") else "lex_joon_top_fuel"
        setup_path = resolve("setup", setup)
        track_path = resolve("track", track or "santa_pod")
        return cls.from_docs(car_doc, read_toml(setup_path), read_toml(track_path),
                             {"car": str(car_path), "setup": str(setup_path),
                              "track": str(track_path)})

    @classmethod
    def from_docs(cls, car: dict, setup: dict, track: dict,
                  sources: dict[str, str] | None = None) -> ParameterSet:
        sources = dict(sources or {k: f"<{k}>" for k in KINDS})
        car_c = validate(car, SCHEMAS["car"], sources["car"])
        counts = {"fingers": len(car_c["clutch"]["finger"])}
        setup_c = validate(setup, SCHEMAS["setup"], sources["setup"], counts)
        if isinstance(track, dict) and "air" in track:  # race units (degF, inHg, DA) to SI
            track = dict(track, air=air_to_si(track["air"], sources["track"]))
        track_c = validate(track, SCHEMAS["track"], sources["track"])
        ps = cls(car_c, setup_c, track_c, sources)
        ps.check()
        return ps

    def with_setup(self, setup: dict, name: str | None = None) -> ParameterSet:
        """This car and track with another setup (``name`` for its source): only the setup is
        validated, and the cross-file checks run, since the car and track were at load (a
        sweep trial: 0.06-0.09 ms against 0.5-0.6 ms for ``from_docs``). The car and track
        documents are shared with this set, as ``copy`` and ``set`` never change a document
        in place."""
        sources = dict(self.sources, setup=name or self.sources["setup"])
        counts = {"fingers": len(self.car["clutch"]["finger"])}
        ps = type(self)(self.car, validate(setup, SCHEMAS["setup"], sources["setup"], counts),
                        self.track, sources)
        ps.check()
        return ps

    def copy(self) -> ParameterSet:
        return ParameterSet(copy.deepcopy(self.car), copy.deepcopy(self.setup),
                            copy.deepcopy(self.track), dict(self.sources))

    # -- cross-file checks --------------------------------------------------------------
    def check(self) -> None:
        car, setup, track, src = self.car, self.setup, self.track, self.sources
        n = len(car["clutch"]["finger"])
        k = setup["clutch"]["starting_finger"]
        if k > n:
            raise ModelInputError(f"{k} but the car has {n} fingers", source=src["setup"],
                                  key="clutch.starting_finger")
        if car["clutch"]["r_inner_m"] >= car["clutch"]["r_outer_m"]:
            raise ModelInputError("must be smaller than clutch.r_outer_m", source=src["car"],
                                  key="clutch.r_inner_m")
        v = car["vehicle"]
        if v["cg_to_front_m"] >= v["wheelbase_m"]:
            raise ModelInputError("must be shorter than vehicle.wheelbase_m",
                                  source=src["car"], key="vehicle.cg_to_front_m")
        if v["fuel_load_kg"] >= v["mass_kg"]:
            raise ModelInputError("must be less than vehicle.mass_kg", source=src["car"],
                                  key="vehicle.fuel_load_kg")
        mu_peak = track["grip_factor"] * car["tyre"]["pacejka_D"]
        if mu_peak * v["cg_height_m"] / v["wheelbase_m"] >= 0.9:
            raise ModelInputError(
                f"too high for the load-transfer closure of eq 24 with a peak tyre friction of "
                f"{mu_peak:.2f} (grip x Pacejka D): mu h / L must stay below 0.9",
                source=src["car"], key="vehicle.cg_height_m")
        air = track["air"]
        if "density_kg_m3" not in air and not {"temperature_K", "pressure_Pa"} <= set(air):
            raise ModelInputError(
                "give density_kg_m3, or temperature_K and pressure_Pa (and relative_humidity);"
                " or in race units density_altitude_ft, or temperature_F and pressure_inHg (and"
                " relative_humidity or dew_point_F)",
                source=src["track"], key="air")
        if "density_kg_m3" in air and len(air) > 1:
            raise ModelInputError("give density_kg_m3 or the weather, not both",
                                  source=src["track"], key="air")
        for i, t in enumerate(setup["timers"]["fire_s"]):
            if t >= setup["driver"]["lift_s"]:
                raise ModelInputError(f"timer {i + 1} fires at {t:g} s, after the lift",
                                      source=src["setup"], key=f"timers.fire_s[{i + 1}]")

    # -- derived values -----------------------------------------------------------------
    @property
    def n_fingers(self) -> int:
        return len(self.car["clutch"]["finger"])

    @property
    def n_timers(self) -> int:
        return len(self.setup["timers"]["fire_s"])

    def air_density_kg_m3(self) -> float:
        air = self.track["air"]
        if "density_kg_m3" in air:
            return air["density_kg_m3"]
        return air_density_kg_m3(air["temperature_K"], air["pressure_Pa"],
                                 air.get("relative_humidity", 0.0))

    def air_pressure_Pa(self) -> float:
        """Ambient pressure; with a density alone, the standard atmosphere's at that density
        altitude."""
        air = self.track["air"]
        if "pressure_Pa" in air:
            return air["pressure_Pa"]
        return pressure_at_altitude_Pa(self.density_altitude_ft())

    def density_altitude_ft(self) -> float:
        """Standard-atmosphere height of the track's air density (model/air.py)."""
        return density_altitude_ft(self.air_density_kg_m3())

    # -- dotted-key access --------------------------------------------------------------
    def get(self, key: str) -> Any:
        kind, path = self._locate(key)
        node = getattr(self, kind)
        for part, idx in path:
            node = node[part]
            if idx is not None:
                if idx >= len(node):
                    raise ModelInputError(f"index {idx + 1} is beyond the {len(node)} values",
                                          key=key)
                node = node[idx]
        return node

    def set(self, key: str, value: Any) -> ParameterSet:
        """A new, re-checked set with ``key`` changed. ``key`` is dotted, e.g.
        ``timers.fire_s[3]``, ``aero.drag_coefficient``, ``clutch.finger[2].base_mass_kg``;
        a ``car.``/``setup.``/``track.`` prefix picks the file where a name is ambiguous."""
        kind, path = self._locate(key)
        self.get(key)  # the path exists and every index is in range
        new = self.copy()
        doc = getattr(new, kind)
        node = doc
        for i, (part, idx) in enumerate(path):
            last = i == len(path) - 1
            if last and idx is None:
                node[part] = value
            elif last:
                node[part][idx] = value
            else:
                node = node[part] if idx is None else node[part][idx]
        try:
            checked = ParameterSet.from_docs(new.car, new.setup, new.track, self.sources)
        except ModelInputError as exc:
            raise ModelInputError(f"--set {key}={value!r}: {exc}") from None
        return checked

    def _locate(self, key: str) -> tuple[str, list[tuple[str, int | None]]]:
        parts = key.split(".")
        kinds = KINDS
        if parts[0] in KINDS and len(parts) > 1:
            kinds, parts = (parts[0],), parts[1:]
        parsed = [_parse_part(p, key) for p in parts]
        for kind in kinds:
            if _resolves(SCHEMAS[kind], parsed):
                return kind, parsed
        raise ModelInputError("unknown parameter key (see the car, setup and track files)",
                              key=key)

    def to_docs(self) -> dict[str, dict]:
        return {"car": self.car, "setup": self.setup, "track": self.track}


def _parse_part(part: str, key: str) -> tuple[str, int | None]:
    if part.endswith("]") and "[" in part:
        name, idx = part[:-1].split("[", 1)
        try:
            i = int(idx)
        except ValueError:
            raise ModelInputError(f"index {idx!r} is not an integer", key=key) from None
        if i < 1:
            raise ModelInputError("indices count from 1", key=key)
        return name, i - 1
    return part, None


def _resolves(schema: Any, parsed: list[tuple[str, int | None]]) -> bool:
    node = schema
    for part, idx in parsed:
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
        if isinstance(node, list):
            if idx is None:
                return False
            node = node[0]
        elif isinstance(node, Leaf):
            if idx is not None and node.kind not in ("floats", "matrix"):
                return False
    return isinstance(node, (Leaf, dict))  # a leaf, or a whole table (e.g. track.air)


def parse_value(text: str) -> Any:
    """A --set value: a TOML value (number, string, array), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text

