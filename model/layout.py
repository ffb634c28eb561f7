"""The flat parameter vector ``p``: named slices in SI, built from a ``ParameterSet``.

Structure (table grids, finger and timer counts, the radius option) fixes the graph; every
value is a symbolic input, so a new setup or fit iterate never rebuilds it (design.md).
Keys whose unit is not SI are converted here, once: ``added_mass_g`` becomes
``added_mass_kg``, ``jet_diameter_mm`` becomes ``jet_diameter_m``, ``launch_rpm`` becomes
``launch_rad_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .params.io import ParameterSet
from .params.spec import SCHEMAS, Leaf

_TO_SI = {"_g": ("_kg", 1e-3), "_mm": ("_m", 1e-3), "_rpm": ("_rad_s", math.pi / 30.0)}


@dataclass(frozen=True)
class Sharpness:
    """Widths of the smooth formulation's switches (smaller is sharper).

    The finger, timer and table widths are set so that the smooth run at given parameters
    stays within a fraction of the logger noise of the switched reference (seed 000's logic):
    at the true car of the bundled runs, 0.19-0.6 of the injected noise in acceleration and
    0.05-0.18 in cannon pressure, against 1.2-2.9 and 0.6-0.7 with the former widths (4e-4
    rad, 5 ms, 0.05), for 5-15 % more integrator steps [ours; tests/integration/
    test_fidelity.py]. ``COLLOCATION`` keeps the former widths for the fit's 20 ms mesh."""

    finger_width_rad: float = 1.2e-4
    clutch_slip_width_rad_s: float = 2.0
    timer_width_s: float = 1.5e-3
    table_width_frac: float = 0.015
    pressure_width_Pa: float = 2e4
    volume_width_m3: float = 2e-8
    clamp_width_N: float = 50.0
    clutch_torque_width_Nm: float = 100.0  # knee between slipping and the locked damper
    speed_width_m_s: float = 0.25  # slip-ratio floor and rolling-drag onset at standstill
    slip_abs_width_rad_s: float = 0.5  # |clutch slip| fed to the friction table
    fuel_width_kg: float = 0.05  # fuel running out

    def scaled(self, factor: float) -> Sharpness:
        """All widths times ``factor`` (``factor`` < 1 sharpens)."""
        return Sharpness(**{f.name: getattr(self, f.name) * factor for f in fields(self)})

    @classmethod
    def collocation(cls) -> Sharpness:
        """The widths a collocation mesh of 20 ms intervals (degree 3) resolves: a timer step
        or a finger release spread over several collocation points, so that their times
        have a gradient in the NLP. The fit solves there, then refines on the simulated
        model at the default widths (tuner/identify/fit.py)."""
        return cls(finger_width_rad=4e-4, timer_width_s=5e-3, table_width_frac=0.05)


def _si_name(key: str) -> tuple[str, float]:
    for suffix, (si, factor) in _TO_SI.items():
        if key.endswith(suffix):
            return key[: -len(suffix)] + si, factor
    return key, 1.0


@dataclass
class Layout:
    """Names, sizes and offsets of the entries of ``p``, and the structure they belong to."""

    names: list[str] = field(default_factory=list)
    sizes: list[int] = field(default_factory=list)
    struct: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return sum(self.sizes)

    def offsets(self) -> dict[str, slice]:
        out, k = {}, 0
        for n, s in zip(self.names, self.sizes, strict=True):
            out[n] = slice(k, k + s)
            k += s
        return out

    def struct_key(self) -> tuple:
        return tuple(sorted((k, _freeze(v)) for k, v in self.struct.items()))


def _freeze(v):
    if isinstance(v, list):
        return tuple(_freeze(x) for x in v)
    return v


def _walk(doc: dict, schema: dict, prefix: str, add, struct: dict, spath: str = ""):
    for key, sub in schema.items():
        if key not in doc:
            continue
        name = f"{prefix}.{key}"
        sp = f"{spath}.{key}" if spath else key
        value = doc[key]
        if isinstance(sub, dict):
            _walk(value, sub, name, add, struct, sp)
        elif isinstance(sub, list):  # the finger list: one vector per key
            for fkey, fleaf in sub[0].items():
                if fleaf.kind == "str":
                    struct[f"{sp}.{fkey}"] = [item[fkey] for item in value]
                    continue
                si, factor = _si_name(fkey)
                add(f"{name}.{si}", [item[fkey] * factor for item in value])
        elif isinstance(sub, Leaf):
            if sub.kind == "str":
                struct[sp] = value
            elif sub.kind == "floats" and sub.increasing and sub.length is None:
                struct[sp] = list(value)  # a grid: structure
            elif sub.kind == "matrix":
                add(name, [x for row in value for x in row])
            else:
                si, factor = _si_name(name)
                vals = value if isinstance(value, list) else [value]
                add(si, [float(v) * factor for v in vals])


def build(ps: ParameterSet, sharpness: Sharpness | None = None) -> tuple[Layout, np.ndarray]:
    """Layout and numeric values of ``p`` for one parameter set."""
    lay = Layout()
    values: list[float] = []

    def add(name, vals):
        lay.names.append(name)
        lay.sizes.append(len(vals))
        values.extend(vals)

    for kind in ("car", "setup"):
        _walk(getattr(ps, kind), SCHEMAS[kind], kind, add, lay.struct)
    tr = ps.track
    add("track.grip_factor", [tr["grip_factor"]])
    add("track.air_density_kg_m3", [ps.air_density_kg_m3()])
    add("track.air_pressure_Pa", [ps.air_pressure_Pa()])
    onehot = [0.0] * ps.n_fingers
    onehot[ps.setup["clutch"]["starting_finger"] - 1] = 1.0
    add("setup.clutch.start_onehot", onehot)
    sh = sharpness or Sharpness()
    for f in fields(sh):
        add(f"smooth.{f.name}", [getattr(sh, f.name)])
    lay.struct["n_fingers"] = ps.n_fingers
    lay.struct["n_timers"] = ps.n_timers
    lay.struct.pop("name", None)
    for k in [k for k in lay.struct if k.endswith(".name") or k == "name"]:
        lay.struct.pop(k)
    return lay, np.asarray(values, dtype=float)
