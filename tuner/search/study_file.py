"""Study files (TOML): car, conditions, search space, objective, limits, sampler and budget.

Read strictly: an unknown key, a wrong type or a bad range raises ``UserError`` (exit 2) with
one line naming the file and the dotted key. Sections (only ``study`` and ``space`` required):

- ``[study]`` name (output folder and optuna study name), description
- ``[car]`` car (bundled name or TOML path, e.g. a fitted car), setup (the baseline)
- ``[conditions]`` track, distance_ft (1000 or 1320), grip_factor, ``[conditions.air]``
  temperature_K, pressure_Pa, relative_humidity (density by ``model.air``) or density_kg_m3;
  or in race units temperature_F, pressure_inHg, relative_humidity or dew_point_F, or
  density_altitude_ft alone (ISA standard-day air), converted to SI here
- ``[objective]`` metric (an ``et_*ft_s`` increment; default the finish line), target_s
  (minimise the distance to a target increment), second (``wear_mm`` ...: two objectives)
- ``[limits]`` peak_tyre_slip_max, shake_margin_min, peak_clutch_temp_K_max, wear_mm_max,
  engine_rpm_min (bog), engine_rpm_max (over-rev)
- ``[space]`` primary_added_mass_g / secondary_added_mass_g / rear_gear_ratio
  ``{low, high, step}``; timer_first_ms, timer_gap_ms (with ``timers = [2, ...]``),
  starting_finger, preload_half_turns, discs ``{low, high[, step]}`` (ints);
  jet_diameter_mm ``{choices = [...], timers = [...]}`` (an ordered catalogue)
- ``[sampler]`` kind (tpe, random, nsga2), seed, n_startup_trials, multivariate
- ``[budget]`` trials (distinct setups to try, the total across workers and reruns; never
  more than the space holds), workers, top
- ``[robust]`` (chance-constrained search, ``robust.py``) posterior (a fitted car file with
  its ``.posterior.parquet`` beside it: the car of the study), samples, chance, objective
  (``mean`` or a quantile ``q50`` ... ``q99``), seed (the draws, the same for every trial);
  with ``[conditions.spread]``: standard deviations of tomorrow's conditions,
  grip_factor_sd, temperature_K_sd or temperature_F_sd, pressure_Pa_sd or pressure_inHg_sd,
  relative_humidity_sd, or the half-widths of uniform ranges (``grip_factor_pm = 0.03``:
  0.97 +- 0.03, any value as likely)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from model.air import RACE_AIR_KEYS, air_to_si
from model.errors import ModelInputError

from ..errors import UserError

SAMPLERS = ("tpe", "random", "nsga2")
TRACK_DISTANCES_FT = (1000.0, 1320.0)
#: limit key -> (metric it bounds, "max" or "min")
LIMITS: dict[str, tuple[str, str]] = {
    "peak_tyre_slip_max": ("peak_tyre_slip", "max"),
    "shake_margin_min": ("shake_margin", "min"),
    "peak_clutch_temp_K_max": ("peak_clutch_temp_K", "max"),
    "wear_mm_max": ("wear_mm", "max"),
    "engine_rpm_min": ("engine_rpm_min_after_0_3s", "min"),
    "engine_rpm_max": ("engine_rpm_max_after_0_3s", "max"),
}
OBJECTIVE_METRICS = ("et_60ft_s", "et_330ft_s", "et_660ft_s", "et_1000ft_s", "et_1320ft_s")
SECOND_OBJECTIVES = ("wear_mm", "peak_clutch_temp_K", "peak_tyre_slip")
#: space key -> (kind, keys allowed in its table). kind: "float" stepped, "int" stepped,
#: "choice" (an ordered catalogue sampled by index)
SPACE_KEYS: dict[str, tuple[str, tuple[str, ...]]] = {
    "primary_added_mass_g": ("float", ("low", "high", "step")),
    "secondary_added_mass_g": ("float", ("low", "high", "step")),
    "timer_first_ms": ("int", ("low", "high", "step")),
    "timer_gap_ms": ("int", ("low", "high", "step", "timers")),
    "jet_diameter_mm": ("choice", ("choices", "timers")),
    "starting_finger": ("int", ("low", "high", "step")),
    "preload_half_turns": ("int", ("low", "high", "step")),
    "discs": ("int", ("low", "high", "step")),
    "rear_gear_ratio": ("float", ("low", "high", "step")),
}


@dataclass(frozen=True)
class Range:
    """One searched quantity: a stepped range or an ordered catalogue, and which timers."""

    kind: str  # "float", "int" or "choice"
    low: float = 0.0
    high: float = 0.0
    step: float = 1.0
    choices: tuple[float, ...] = ()
    timers: tuple[int, ...] = ()


@dataclass(frozen=True)
class Robust:
    """The ``[robust]`` section: the car's posterior, the draws and the chance to hold."""

    posterior: str  # the fitted car file (its posterior beside it)
    samples: int
    chance: float
    objective: str  # "mean" or "qNN"
    seed: int
    spread: dict[str, float] = field(default_factory=dict)  # SI standard deviations
    ranges: dict[str, float] = field(default_factory=dict)  # SI half-widths (uniform)

    @property
    def quantile(self) -> float | None:
        return None if self.objective == "mean" else int(self.objective[1:]) / 100.0


#: spread key -> (SI quantity, factor to SI)
SPREAD_KEYS = {"grip_factor_sd": ("grip_factor", 1.0),
               "temperature_K_sd": ("temperature_K", 1.0),
               "temperature_F_sd": ("temperature_K", 5.0 / 9.0),
               "pressure_Pa_sd": ("pressure_Pa", 1.0),
               "pressure_inHg_sd": ("pressure_Pa", 3386.389),
               "relative_humidity_sd": ("relative_humidity", 1.0)}
SPREAD_KEYS.update({k[:-3] + "_pm": v for k, v in list(SPREAD_KEYS.items())})  # +- a range


@dataclass(frozen=True)
class Study:
    """A parsed, checked study file. Paths are resolved against the file's folder."""

    path: Path
    name: str
    description: str
    car: str
    setup: str | None
    track: str
    distance_ft: float | None
    grip_factor: float | None
    air: dict[str, float] | None
    objective_metric: str
    target_s: float | None
    second_objective: str | None
    limits: dict[str, float]
    space: dict[str, Range]
    sampler: str
    seed: int | None
    n_startup_trials: int
    multivariate: bool
    trials: int
    workers: int
    top: int
    extra: dict[str, Any] = field(default_factory=dict)
    robust: Robust | None = None

    @property
    def multi_objective(self) -> bool:
        return self.second_objective is not None

    @property
    def default_output(self) -> Path:
        return self.path.parent / "out" / self.name


class _Reader:
    """Pops keys from a table, checking types; ``done`` rejects what is left over."""

    def __init__(self, source: str, table: dict, path: str):
        self.source, self.table, self.path = source, dict(table), path

    def _err(self, key: str, message: str) -> UserError:
        where = f"{self.path}.{key}" if self.path else key
        return UserError(f"{self.source}: {where}: {message}")

    def get(self, key: str, kind: type | tuple, default: Any = ..., *, lo: float | None = None,
            hi: float | None = None) -> Any:
        if key not in self.table:
            if default is ...:
                raise self._err(key, "missing key")
            return default
        value = self.table.pop(key)
        kinds = kind if isinstance(kind, tuple) else (kind,)
        ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if not ok:
            names = " or ".join(k.__name__ for k in kinds)
            raise self._err(key, f"expected {names}, got {type(value).__name__} {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self._err(key, "must be finite")
        if lo is not None and value < lo or hi is not None and value > hi:
            raise self._err(key, f"{value!r} is outside [{lo}, {hi}]")
        return value

    def sub(self, key: str, required: bool = False) -> _Reader:
        value = self.get(key, dict) if required else self.get(key, dict, {})
        return _Reader(self.source, value, f"{self.path}.{key}" if self.path else key)

    def done(self, known: tuple[str, ...] | list[str]) -> None:
        if self.table:
            key = sorted(self.table)[0]
            raise self._err(key, f"unknown key (known here: {', '.join(sorted(known))})")


def _numbers(r: _Reader, key: str, kind: type, lo: float, hi: float) -> tuple:
    values = r.get(key, list)
    if not values:
        raise r._err(key, "must not be empty")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (
                kind is int and not isinstance(v, int)):
            raise r._err(key, f"expected an array of {kind.__name__}, got {v!r}")
        if not lo <= v <= hi:
            raise r._err(key, f"{v!r} is outside [{lo}, {hi}]")
        out.append(kind(v))
    if len(set(out)) != len(out) or out != sorted(out):
        raise r._err(key, "must be strictly increasing")
    return tuple(out)


def _range(r: _Reader, key: str) -> Range:
    kind, allowed = SPACE_KEYS[key]
    sub = r.sub(key, required=True)
    timers: tuple[int, ...] = ()
    if "timers" in allowed:
        first = 1 if key == "jet_diameter_mm" else 2
        default = list(range(first, 7))
        timers = _numbers(_Reader(sub.source, {"timers": sub.get("timers", list, default)},
                                  sub.path), "timers", int, first, 6)
    if kind == "choice":
        choices = _numbers(sub, "choices", float, 0.0, 5.0)
        sub.done(allowed)
        return Range("choice", choices=choices, timers=timers)
    num = int if kind == "int" else float
    low = sub.get("low", num)
    high = sub.get("high", num)
    step = sub.get("step", num, 1 if kind == "int" else ...)
    sub.done(allowed)
    if step <= 0:
        raise sub._err("step", f"must be positive, got {step!r}")
    if high < low:
        raise sub._err("high", f"{high!r} is below low = {low!r}")
    n = (high - low) / step
    if abs(n - round(n)) > 1e-6:
        raise sub._err("step", f"(high - low) = {high - low:g} is not a multiple of {step:g}")
    return Range(kind, float(low), float(high), float(step), timers=timers)


def load_study(path: str | Path) -> Study:
    """Parse and check a study file; raise ``UserError`` naming the file and key."""
    path = Path(path)
    src = str(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise UserError(f"{src}: no such study file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{src}: malformed TOML: {exc}") from None
    except OSError as exc:
        raise UserError(f"{src}: cannot read: {exc.strerror}") from None
    root = _Reader(src, doc, "")

    st = root.sub("study", required=True)
    name = st.get("name", str)
    if not name or not all(c.isalnum() or c in "-_." for c in name) or name.startswith("."):
        raise st._err("name", f"{name!r} must be letters, digits, '-', '_' or '.'")
    description = st.get("description", str, "")
    st.done(("name", "description"))

    car = root.sub("car")
    car_given = car.get("car", str, None)
    car_file = _file_ref(path, car_given or "lex_joon_top_fuel")
    setup = car.get("setup", str, None)
    car.done(("car", "setup"))

    cond = root.sub("conditions")
    track = _file_ref(path, cond.get("track", str, "santa_pod"))
    distance_ft = cond.get("distance_ft", float, None)
    if distance_ft is not None and distance_ft not in TRACK_DISTANCES_FT:
        raise cond._err("distance_ft", f"{distance_ft:g} must be 1000 or 1320")
    grip = cond.get("grip_factor", float, None, lo=0.1, hi=2.0)
    air = None
    if "air" in cond.table:
        a = cond.sub("air", required=True)
        try:  # race units (degF, inHg, dew point, density altitude) to SI, once
            a.table = air_to_si(a.table, src, "conditions.air")
        except ModelInputError as exc:
            raise UserError(str(exc)) from None
        air = {}
        if "density_kg_m3" in a.table:
            air["density_kg_m3"] = a.get("density_kg_m3", float, lo=0.5, hi=1.6)
            a.done(("density_kg_m3", "density_altitude_ft"))
        else:
            air["temperature_K"] = a.get("temperature_K", float, lo=220.0, hi=340.0)
            air["pressure_Pa"] = a.get("pressure_Pa", float, lo=50000.0, hi=110000.0)
            air["relative_humidity"] = a.get("relative_humidity", float, 0.0, lo=0.0, hi=1.0)
            a.done(("density_kg_m3", "temperature_K", "pressure_Pa", "relative_humidity")
                   + RACE_AIR_KEYS)
    spread = _spread(cond.sub("spread")) if "spread" in cond.table else None
    cond.done(("track", "distance_ft", "grip_factor", "air", "spread"))

    obj = root.sub("objective")
    finish = distance_ft or 0.0
    metric = obj.get("metric", str, "")
    if metric and metric not in OBJECTIVE_METRICS:
        raise obj._err("metric", f"{metric!r} is not one of {', '.join(OBJECTIVE_METRICS)}")
    if metric and finish and float(metric[3:-4]) > finish:
        raise obj._err("metric", f"{metric} is beyond the {finish:g} ft finish line")
    target = obj.get("target_s", float, None, lo=0.1, hi=20.0)
    second = obj.get("second", str, None)
    if second is not None and second not in SECOND_OBJECTIVES:
        raise obj._err("second", f"{second!r} is not one of {', '.join(SECOND_OBJECTIVES)}")
    obj.done(("metric", "target_s", "second"))

    lim = root.sub("limits")
    limits = {}
    for key in list(lim.table):
        if key in LIMITS:
            limits[key] = lim.get(key, float)
    lim.done(tuple(LIMITS))
    if "engine_rpm_min" in limits and "engine_rpm_max" in limits and \
            limits["engine_rpm_min"] >= limits["engine_rpm_max"]:
        raise UserError(f"{src}: limits.engine_rpm_min: must be below limits.engine_rpm_max")

    sp = root.sub("space", required=True)
    space = {key: _range(sp, key) for key in list(sp.table) if key in SPACE_KEYS}
    sp.done(tuple(SPACE_KEYS))
    if not space:
        raise UserError(f"{src}: space: nothing to search (known: {', '.join(SPACE_KEYS)})")

    sa = root.sub("sampler")
    sampler = sa.get("kind", str, "tpe")
    if sampler not in SAMPLERS:
        raise sa._err("kind", f"{sampler!r} is not one of {', '.join(SAMPLERS)}")
    seed = sa.get("seed", int, None, lo=0)
    n_startup = sa.get("n_startup_trials", int, 10, lo=1)
    multivariate = sa.get("multivariate", bool, True)
    sa.done(("kind", "seed", "n_startup_trials", "multivariate"))

    bu = root.sub("budget")
    trials = bu.get("trials", int, 100, lo=1, hi=1_000_000)
    workers = bu.get("workers", int, 1, lo=1, hi=256)
    top = bu.get("top", int, 5, lo=1, hi=100)
    bu.done(("trials", "workers", "top"))
    robust = None
    if "robust" in root.table:
        robust = _robust(root.sub("robust"), path, *(spread or ({}, {})))
        if car_given is not None and _file_ref(path, car_given) != robust.posterior:
            raise UserError(f"{src}: car.car: {car_given!r} is not the car of "
                            f"robust.posterior ({robust.posterior}): give one of them")
        car_file = robust.posterior
        if second is not None:
            raise UserError(f"{src}: objective.second: a robust study has one objective")
        if target is not None:
            raise UserError(f"{src}: objective.target_s: a robust study minimises the mean or a "
                            f"quantile of the time over its draws, not a distance to a target")
    elif spread is not None:
        raise UserError(f"{src}: conditions.spread: uncertain conditions need a [robust] "
                        f"section (the car's posterior, samples, chance)")
    root.done(("study", "car", "conditions", "objective", "limits", "space", "sampler",
               "budget", "robust"))
    return Study(path=path, name=name, description=description, car=car_file, setup=setup and
                 _file_ref(path, setup), track=track, distance_ft=distance_ft, grip_factor=grip,
                 air=air, objective_metric=metric, target_s=target, second_objective=second,
                 limits=limits, space=space, sampler=sampler, seed=seed,
                 n_startup_trials=n_startup, multivariate=multivariate, trials=trials,
                 workers=workers, top=top, robust=robust)


def _spread(r: _Reader) -> tuple[dict[str, float], dict[str, float]]:
    """``[conditions.spread]``: standard deviations (``*_sd``) and half-widths of uniform
    ranges (``*_pm``), to SI; one per quantity."""
    sd: dict[str, float] = {}
    pm: dict[str, float] = {}
    for key in list(r.table):
        if key not in SPREAD_KEYS:
            continue
        quantity, factor = SPREAD_KEYS[key]
        if quantity in sd or quantity in pm:
            raise r._err(key, f"the spread of {quantity} is given twice: keep one")
        hi = {"grip_factor": 0.5, "relative_humidity": 0.5, "temperature_K": 30.0,
              "pressure_Pa": 10000.0}[quantity] / factor
        (sd if key.endswith("_sd") else pm)[quantity] = r.get(key, float, lo=0.0,
                                                              hi=hi) * factor
    r.done(tuple(SPREAD_KEYS))
    return sd, pm


def _robust(r: _Reader, study_path: Path, spread: dict[str, float],
            ranges: dict[str, float]) -> Robust:
    post = _file_ref(study_path, r.get("posterior", str))
    samples = r.get("samples", int, 32, lo=4, hi=4096)
    chance = r.get("chance", float, 0.9, lo=0.5, hi=0.999)
    objective = r.get("objective", str, "mean")
    if objective != "mean" and not (len(objective) == 3 and objective[0] == "q"
                                    and objective[1:].isdigit() and 50 <= int(objective[1:]) <= 99):
        raise r._err("objective", f"{objective!r} is not 'mean' or a quantile q50 ... q99")
    seed = r.get("seed", int, 0, lo=0)
    r.done(("posterior", "samples", "chance", "objective", "seed"))
    if not Path(post).is_file():
        raise r._err("posterior", f"{post}: no such fitted car file")
    return Robust(post, samples, chance, objective, seed, dict(spread), dict(ranges))


def _file_ref(study_path: Path, ref: str) -> str:
    """A bundled name stays a name; a relative path is taken from the study file's folder."""
    if ref.endswith(".toml") or "/" in ref:
        p = Path(ref)
        return str(p if p.is_absolute() else (study_path.parent / p))
    return ref
