"""Race units for people, SI for files: every conversion and formatter the commands use.

Human output speaks the crew chief's units (``race``: degF, inHg, thousandths of an inch, %,
mph, rpm, ft, g, psi); ``--units si`` switches it to SI. JSON and files stay SI with the unit
in the key name; :func:`column_unit` reads that unit back for a units row or Parquet metadata.

Exact definitions: 1 in = 25.4 mm, 1 ft = 0.3048 m, 1 mph = 0.44704 m/s, 1 lbf/in2 =
6894.757 Pa, 1 inHg (at 0 degC) = 3386.389 Pa, degF = (K - 273.15) * 9/5 + 32, g = 9.80665.
Keep the names stable: ``tuner compare`` and the reports import them.
"""

from __future__ import annotations

import math
from typing import Literal

from model.air import air_density_kg_m3, density_altitude_ft

Units = Literal["race", "si"]
UNIT_SYSTEMS: tuple[str, ...] = ("race", "si")

G_M_S2 = 9.80665
PA_PER_INHG = 3386.389
PA_PER_PSI = 6894.757293168
M_PER_FT = 0.3048
M_PER_THOU = 25.4e-6          # a thousandth of an inch
M_S_PER_MPH = 0.44704
RAD_S_PER_RPM = 2.0 * math.pi / 60.0


# -- conversions (SI in, race out, and back) ---------------------------------------------------
def K_to_F(temperature_K: float) -> float:
    return (temperature_K - 273.15) * 9.0 / 5.0 + 32.0


def F_to_K(temperature_F: float) -> float:
    return (temperature_F - 32.0) * 5.0 / 9.0 + 273.15


def Pa_to_inHg(pressure_Pa: float) -> float:
    return pressure_Pa / PA_PER_INHG


def inHg_to_Pa(pressure_inHg: float) -> float:
    return pressure_inHg * PA_PER_INHG


def Pa_to_psi(pressure_Pa: float) -> float:
    return pressure_Pa / PA_PER_PSI


def m_to_thou(length_m: float) -> float:
    return length_m / M_PER_THOU


def m_to_ft(length_m: float) -> float:
    return length_m / M_PER_FT


def m_s_to_mph(speed_m_s: float) -> float:
    return speed_m_s / M_S_PER_MPH


def rad_s_to_rpm(speed_rad_s: float) -> float:
    return speed_rad_s / RAD_S_PER_RPM


def m_s2_to_g(accel_m_s2: float) -> float:
    return accel_m_s2 / G_M_S2


# -- formatters: a number with its unit, in the chosen system ---------------------------------
def _num(x: float | None, fmt: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(x, fmt)


def fmt_temperature(temperature_K: float | None, units: Units = "race") -> str:
    """Clutch or air temperature: ``165 degF`` / ``347 K``."""
    if units == "si" or temperature_K is None:
        return f"{_num(temperature_K, '.0f')} K"
    return f"{_num(K_to_F(temperature_K), '.0f')} degF"


def fmt_air_temperature(temperature_K: float | None, units: Units = "race") -> str:
    """Air temperature: ``72.0 degF`` / ``295.37 K``."""
    if units == "si" or temperature_K is None:
        return f"{_num(temperature_K, '.2f')} K"
    return f"{_num(K_to_F(temperature_K), '.1f')} degF"


def fmt_barometer(pressure_Pa: float | None, units: Units = "race") -> str:
    """Air pressure: ``30.21 inHg`` / ``102302 Pa``."""
    if units == "si" or pressure_Pa is None:
        return f"{_num(pressure_Pa, '.0f')} Pa"
    return f"{_num(Pa_to_inHg(pressure_Pa), '.2f')} inHg"


def fmt_pressure(pressure_Pa: float | None, units: Units = "race") -> str:
    """Cannon or boost pressure: ``55 psi`` / ``382 kPa``."""
    if units == "si" or pressure_Pa is None:
        return f"{_num(None if pressure_Pa is None else pressure_Pa / 1e3, '.0f')} kPa"
    return f"{_num(Pa_to_psi(pressure_Pa), '.0f')} psi"


def fmt_psi(pressure_psi: float | None, units: Units = "race") -> str:
    """A pressure already in psi (a metric named ``*_psi``)."""
    return fmt_pressure(None if pressure_psi is None else pressure_psi * PA_PER_PSI, units)


def fmt_wear(length_m: float | None, units: Units = "race") -> str:
    """Wear and clearances: ``45.2 thou`` (thousandths of an inch) / ``1.148 mm``."""
    if units == "si" or length_m is None:
        return f"{_num(None if length_m is None else length_m * 1e3, '.3f')} mm"
    return f"{_num(m_to_thou(length_m), '.1f')} thou"


def fmt_slip(fraction: float | None, units: Units = "race") -> str:
    """Tyre or clutch slip: ``12.8 %`` / ``0.128``."""
    if units == "si" or fraction is None:
        return _num(fraction, ".3f")
    return f"{_num(fraction * 100.0, '.1f')} %"


def fmt_speed(speed_m_s: float | None, units: Units = "race") -> str:
    """Vehicle speed: ``323.90 mph`` / ``144.80 m/s``."""
    if units == "si" or speed_m_s is None:
        return f"{_num(speed_m_s, '.2f')} m/s"
    return f"{_num(m_s_to_mph(speed_m_s), '.2f')} mph"


def fmt_rpm(speed_rad_s: float | None, units: Units = "race") -> str:
    """Shaft speed: ``7247 rpm`` / ``759 rad/s``."""
    if units == "si" or speed_rad_s is None:
        return f"{_num(speed_rad_s, '.0f')} rad/s"
    return f"{_num(rad_s_to_rpm(speed_rad_s), '.0f')} rpm"


def fmt_distance(length_m: float | None, units: Units = "race") -> str:
    """Track distance and altitude: ``1000 ft`` / ``304.8 m``."""
    if units == "si" or length_m is None:
        return f"{_num(length_m, '.1f')} m"
    return f"{_num(m_to_ft(length_m), '.0f')} ft"


def fmt_accel(accel_m_s2: float | None, units: Units = "race") -> str:
    """Acceleration: ``5.12 g`` / ``50.2 m/s2``."""
    if units == "si" or accel_m_s2 is None:
        return f"{_num(accel_m_s2, '.1f')} m/s2"
    return f"{_num(m_s2_to_g(accel_m_s2), '.2f')} g"


def fmt_density_altitude(altitude_ft: float | None, units: Units = "race") -> str:
    """Density altitude: ``DA 743 ft`` / ``DA 226 m``."""
    if units == "si" or altitude_ft is None:
        return f"DA {_num(None if altitude_ft is None else altitude_ft * M_PER_FT, '.0f')} m"
    return f"DA {_num(altitude_ft, '.0f')} ft"


def air_summary(air: dict, units: Units = "race") -> str:
    """One line of weather from an SI air table (temperature_K, pressure_Pa,
    relative_humidity, or density_kg_m3): temperature, barometer, humidity, density and its
    density altitude, e.g. ``72.0 degF, 30.21 inHg, 67 % RH, 1.1808 kg/m3, DA 743 ft``."""
    rho = air.get("density_kg_m3")
    parts = []
    if "temperature_K" in air and "pressure_Pa" in air:
        rh = air.get("relative_humidity", 0.0)
        if rho is None:
            rho = air_density_kg_m3(air["temperature_K"], air["pressure_Pa"], rh)
        parts += [fmt_air_temperature(air["temperature_K"], units),
                  fmt_barometer(air["pressure_Pa"], units),
                  f"{rh * 100:.0f} % RH" if units == "race" else f"RH {rh:.2f}"]
    if rho is None:
        return "air unknown"
    parts.append(f"{rho:.4f} kg/m3")
    parts.append(fmt_density_altitude(density_altitude_ft(rho), units))
    return ", ".join(parts)


# -- units of SI columns and keys ---------------------------------------------------------------
_SUFFIX_UNITS = (  # longest first
    ("_rad_s", "rad/s"), ("_m_s2", "m/s2"), ("_m_s", "m/s"), ("_kg_m3", "kg/m3"),
    ("_kgm2", "kg m2"), ("_Nm", "N m"), ("_Pa", "Pa"), ("_K", "K"), ("_J", "J"), ("_N", "N"),
    ("_kg", "kg"), ("_mm", "mm"), ("_m", "m"), ("_s", "s"), ("_hz", "Hz"), ("_Hz", "Hz"),
    ("_ft", "ft"), ("_mph", "mph"), ("_rpm", "rpm"), ("_psi", "psi"), ("_g", "g"),
)
_DIMENSIONLESS = {"throttle", "air_factor", "clutch_slip", "clutch_mu", "fingers_free",
                  "tyre_slip", "wheel_slip", "tyre_mu", "energy_residual", "shake_margin"}


def column_unit(name: str) -> str:
    """The unit a column or key name carries in its suffix (``clutch_temp_K`` -> ``K``);
    ``1`` for fractions and counts, ``""`` when the name does not say."""
    if name in _DIMENSIONLESS or name.startswith("peak_tyre_slip"):
        return "1"
    if name.startswith("mph_"):
        return "mph"
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def column_units(names) -> dict[str, str]:
    """``{column: unit}`` for a table's columns (the units row of a CSV, Parquet metadata)."""
    return {n: column_unit(str(n)) for n in names}


# SI unit of a column -> (race unit, scale, offset): race = SI * scale + offset
_RACE_OF_SI = {
    "rad/s": ("rpm", 1.0 / RAD_S_PER_RPM, 0.0), "m/s": ("mph", 1.0 / M_S_PER_MPH, 0.0),
    "m/s2": ("g", 1.0 / G_M_S2, 0.0), "Pa": ("psi", 1.0 / PA_PER_PSI, 0.0),
    "K": ("degF", 9.0 / 5.0, 32.0 - 273.15 * 9.0 / 5.0),
}
_SMALL_LENGTHS = ("wear", "clearance", "squat", "growth", "deflection", "bearing_position",
                  "gap", "stroke")
_PERCENT = ("slip", "throttle")


def display(name: str, values, units: Units = "race"):
    """An SI column or key (``clutch_temp_K``, ``wear_m``, ``tyre_slip`` ...) as shown to a
    person: ``(values, unit)``, in race units (rpm, mph, g, psi, degF, thou for wear and
    clearances, ft for distances, % for slips) or unchanged in SI. Works on numbers and
    numpy arrays; a column whose unit it does not know is returned as it is."""
    unit = column_unit(name)
    if units == "si":
        return values, unit
    if unit == "Pa" and ("air" in name or "baro" in name):  # weather: a barometer
        return values / PA_PER_INHG, "inHg"
    if unit in _RACE_OF_SI:
        race, scale, offset = _RACE_OF_SI[unit]
        return values * scale + offset, race
    if unit == "m":
        if any(word in name for word in _SMALL_LENGTHS):
            return values / M_PER_THOU, "thou"
        if "distance" in name or "altitude" in name:
            return values / M_PER_FT, "ft"
        return values, unit
    if unit == "mm" and any(word in name for word in _SMALL_LENGTHS):
        return values * 1e-3 / M_PER_THOU, "thou"
    if unit == "1" and any(word in name for word in _PERCENT):
        return values * 100.0, "%"
    return values, unit


def display_delta(name: str, value, units: Units = "race"):
    """A difference or RMS of an SI column in display units (the scale, no offset: a 10 K
    misfit is 18 degF, not -441): ``(value, unit)``."""
    shown, unit = display(name, value, units)
    zero, _ = display(name, 0.0 * value, units)
    return shown - zero, unit


# -- the --units switch ---------------------------------------------------------------------------
UNITS_HELP = ("units of the human output: race (degF, inHg, thou, %%, mph, rpm, ft, g, psi; the "
              "default) or si (K, Pa, mm, fraction, m/s, rad/s, m); --json and files are SI")


def add_units_option(parser, *, per_command: bool = False) -> None:
    """``--units race|si``: on the main parser (global, default race) or on a command
    (``per_command``: no default of its own, so ``tuner --units si CMD`` still holds)."""
    import argparse

    if "--units" in getattr(parser, "_option_string_actions", {}):
        return
    parser.add_argument("--units", choices=UNIT_SYSTEMS,
                        default=argparse.SUPPRESS if per_command else "race", help=UNITS_HELP)


def units_of(args) -> Units:
    """The unit system a command's arguments ask for (race unless ``--units si``)."""
    return getattr(args, "units", "race") or "race"
