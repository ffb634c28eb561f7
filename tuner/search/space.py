"""The search space: what a crew chief changes, in his steps, as optuna parameters.

Ordered quantities are stepped ints or floats (never categoricals), so the sampler can learn
that 14 g lies between 12 g and 16 g. Timers are sampled as the first fire time and the gaps
between successive timers, so they always fire in order. Jet sizes are an ordered catalogue
sampled by index.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from optuna.distributions import BaseDistribution, FloatDistribution, IntDistribution

from model import ModelInputError, ParameterSet

from ..errors import UserError
from .study_file import Range, Study


class Suggests(Protocol):
    def suggest_int(self, name: str, low: int, high: int, *, step: int = 1) -> int: ...

    def suggest_float(self, name: str, low: float, high: float, *,
                      step: float | None = None) -> float: ...


def _snap(value: float, r: Range) -> float:
    """The value on the step grid (guards against 2.6000000000000005)."""
    k = round((value - r.low) / r.step)
    return round(r.low + k * r.step, 9)


class Space:
    """Maps optuna parameters (``name -> number``) to a setup of the baseline car."""

    def __init__(self, study: Study, base: ParameterSet):
        self.study, self.base, self.ranges = study, base, study.space
        groups = [f["group"] for f in base.car["clutch"]["finger"]]
        self.fingers = {g: [i for i, x in enumerate(groups) if x == g]
                        for g in ("primary", "secondary")}
        self.n_timers = base.n_timers
        for key in ("timer_gap_ms", "jet_diameter_mm"):
            if key in self.ranges and max(self.ranges[key].timers) > self.n_timers:
                raise UserError(f"{study.path}: space.{key}.timers: the car has "
                                f"{self.n_timers} timers")
        self._check_corners()

    # -- optuna parameters -----------------------------------------------------------------
    def names(self) -> list[str]:
        """The optuna parameter names, in sampling order."""
        out: list[str] = []
        for key, r in self.ranges.items():
            if key == "timer_first_ms":
                out.append("timer1_fire_ms")
            elif key == "timer_gap_ms":
                out += [f"timer{k}_gap_ms" for k in r.timers]
            elif key == "jet_diameter_mm":
                out += [f"jet{k}_catalogue_index" for k in r.timers]
            else:
                out.append(key)
        return out

    def bounds(self, name: str) -> tuple[str, float, float, float]:
        """(kind, low, high, step) of one optuna parameter; catalogue indices are ints."""
        r = self._range_of(name)
        if r.kind == "choice":
            return "int", 0, len(r.choices) - 1, 1
        return r.kind, r.low, r.high, r.step

    def suggest(self, trial: Suggests) -> dict[str, float]:
        """Ask the trial for every parameter of the space."""
        params: dict[str, float] = {}
        for name in self.names():
            kind, low, high, step = self.bounds(name)
            if kind == "int":
                params[name] = trial.suggest_int(name, int(low), int(high), step=int(step))
            else:
                params[name] = _snap(trial.suggest_float(name, low, high, step=step),
                                     self._range_of(name))
        return params

    def distributions(self) -> dict[str, BaseDistribution]:
        """The optuna distribution of each parameter, as ``suggest`` asks for it."""
        out: dict[str, BaseDistribution] = {}
        for name in self.names():
            kind, low, high, step = self.bounds(name)
            out[name] = (IntDistribution(int(low), int(high), step=int(step)) if kind == "int"
                         else FloatDistribution(low, high, step=step))
        return out

    def size(self) -> int:
        """How many distinct setups the space holds (the product of the grid sizes)."""
        return math.prod(len(self.grid_values(n)) for n in self.names())

    def grid_values(self, name: str) -> list[float]:
        """Every value a parameter can take (for brute force and plots)."""
        kind, low, high, step = self.bounds(name)
        n = int(round((high - low) / step))
        vals = [low + k * step for k in range(n + 1)]
        return [int(v) for v in vals] if kind == "int" else [round(v, 9) for v in vals]

    # -- setups ----------------------------------------------------------------------------
    def setup_values(self, params: dict[str, float]) -> dict[str, Any]:
        """The setup keys (dotted, model.ParameterSet names) a parameter set changes."""
        s = self.base.setup
        out: dict[str, Any] = {}
        mass = list(s["fingers"]["added_mass_g"])
        for group, idx in self.fingers.items():
            name = f"{group}_added_mass_g"
            if name in params:
                for i in idx:
                    mass[i] = float(params[name])
        if mass != s["fingers"]["added_mass_g"]:
            out["fingers.added_mass_g"] = mass
        fire = list(s["timers"]["fire_s"])
        gaps_ms = [round(1000.0 * (b - a)) for a, b in zip([0.0] + fire[:-1], fire, strict=True)]
        if "timer1_fire_ms" in params:
            gaps_ms[0] = int(params["timer1_fire_ms"])
        for k in range(2, self.n_timers + 1):
            if f"timer{k}_gap_ms" in params:
                gaps_ms[k - 1] = int(params[f"timer{k}_gap_ms"])
        if any(n.startswith("timer") for n in params):
            total, new = 0, []
            for g in gaps_ms:
                total += g
                new.append(total / 1000.0)
            out["timers.fire_s"] = new
        if "jet_diameter_mm" in self.ranges:
            r = self.ranges["jet_diameter_mm"]
            jets = list(s["timers"]["jet_diameter_mm"])
            for k in r.timers:
                jets[k - 1] = r.choices[int(params[f"jet{k}_catalogue_index"])]
            out["timers.jet_diameter_mm"] = jets
        for name, key in (("starting_finger", "clutch.starting_finger"),
                          ("preload_half_turns", "clutch.preload_half_turns"),
                          ("discs", "clutch.discs")):
            if name in params:
                out[key] = int(params[name])
        if "rear_gear_ratio" in params:
            out["driveline.rear_gear_ratio"] = float(params["rear_gear_ratio"])
        return out

    def apply(self, params: dict[str, float], name: str | None = None) -> ParameterSet:
        """The baseline set with the parameters applied, checked by the model."""
        setup = {k: dict(v) if isinstance(v, dict) else v for k, v in self.base.setup.items()}
        for key, value in self.setup_values(params).items():
            section, leaf = key.split(".")
            setup[section][leaf] = value
        if name:
            setup["name"] = name
        return self.base.with_setup(setup)

    # -- helpers ---------------------------------------------------------------------------
    def _range_of(self, name: str) -> Range:
        if name == "timer1_fire_ms":
            return self.ranges["timer_first_ms"]
        if name.startswith("timer") and name.endswith("_gap_ms"):
            return self.ranges["timer_gap_ms"]
        if name.startswith("jet"):
            return self.ranges["jet_diameter_mm"]
        return self.ranges[name]

    def _check_corners(self) -> None:
        """Every low and every high must give a setup the model accepts."""
        for corner in (1, 2):
            params = {}
            for name in self.names():
                _, low, high, _ = self.bounds(name)
                params[name] = low if corner == 1 else high
            try:
                self.apply(params)
            except ModelInputError as exc:
                side = "low" if corner == 1 else "high"
                raise UserError(f"{self.study.path}: space: the {side} end of the space is "
                                f"not a valid setup: {exc}") from None
