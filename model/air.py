"""Air: density from temperature, pressure and humidity, and the density altitude.

Moist air as a mixture of ideal gases (dry air and water vapour), with the saturation vapour
pressure of Buck (1981, over water, 1996 coefficients):
    rho = p_d / (R_d T) + p_v / (R_v T),  p_v = RH * p_sat(T),  p_d = p - p_v
Within 0.2 % of the CIPM-2007 equation between 0 and 40 degC at sea-level pressures.

Density altitude: the height in the ICAO standard atmosphere (troposphere: 288.15 K and
101325 Pa at sea level, lapse 6.5 K/km) whose density equals the air's:
    h = (T0 / L) (1 - (rho / rho0) ** (1 / (g / (R L) - 1)))
Tracks publish a "corrected altitude" from their weather stations by formulas of their own
(Reading 2021: 1712 ft for air whose density altitude is 744 ft); ours is the standard one.
Its inverse gives the ISA density of a density altitude (standard-day air):
    rho = rho0 (1 - L h / T0) ** (g / (R L) - 1)        (ISA at 5000 ft: 1.0556 kg/m3)

Race units in (``air_to_si``): degF -> K by K = (F - 32) 5/9 + 273.15; inHg -> Pa at
3386.389 Pa/inHg (mercury at 0 degC); a dew point Td -> RH = p_sat(Td) / p_sat(T) (Buck).
"""

from __future__ import annotations

import math

from .errors import ModelInputError

R_DRY_J_KGK = 287.058
R_VAPOUR_J_KGK = 461.495
ISA_T0_K = 288.15
ISA_P0_PA = 101325.0
ISA_LAPSE_K_M = 0.0065
G0_M_S2 = 9.80665
ISA_RHO0_KG_M3 = ISA_P0_PA / (R_DRY_J_KGK * ISA_T0_K)  # 1.2250
_ISA_EXP = G0_M_S2 / (R_DRY_J_KGK * ISA_LAPSE_K_M)  # 5.2559
FT_PER_M = 1.0 / 0.3048


def saturation_vapour_pressure_Pa(temperature_K: float) -> float:
    """Buck's equation over liquid water."""
    t_c = temperature_K - 273.15
    return 611.21 * math.exp((18.678 - t_c / 234.5) * (t_c / (257.14 + t_c)))


def air_density_kg_m3(temperature_K: float, pressure_Pa: float,
                      relative_humidity: float = 0.0) -> float:
    """Density of moist air; relative humidity as a fraction 0..1."""
    if not 0.0 <= relative_humidity <= 1.0:
        raise ValueError(f"relative humidity {relative_humidity} is not a fraction in 0..1")
    p_v = relative_humidity * saturation_vapour_pressure_Pa(temperature_K)
    p_d = pressure_Pa - p_v
    return p_d / (R_DRY_J_KGK * temperature_K) + p_v / (R_VAPOUR_J_KGK * temperature_K)


def density_altitude_ft(density_kg_m3: float) -> float:
    """Standard-atmosphere height of equal density, in feet (negative below sea level)."""
    if not density_kg_m3 > 0.0:
        raise ValueError(f"air density {density_kg_m3} is not positive")
    ratio = density_kg_m3 / ISA_RHO0_KG_M3
    h_m = ISA_T0_K / ISA_LAPSE_K_M * (1.0 - ratio ** (1.0 / (_ISA_EXP - 1.0)))
    return h_m * FT_PER_M


def density_at_altitude_kg_m3(density_altitude_ft: float) -> float:
    """The inverse of ``density_altitude_ft``."""
    h_m = density_altitude_ft / FT_PER_M
    base = 1.0 - ISA_LAPSE_K_M * h_m / ISA_T0_K
    if not base > 0.0:
        raise ValueError(f"density altitude {density_altitude_ft:g} ft is beyond the model "
                         f"atmosphere")
    return ISA_RHO0_KG_M3 * base ** (_ISA_EXP - 1.0)


def pressure_at_altitude_Pa(altitude_ft: float) -> float:
    """Standard-atmosphere pressure at a height (used when only a density is given)."""
    h_m = altitude_ft / FT_PER_M
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * h_m / ISA_T0_K) ** _ISA_EXP


# -- race units in, SI out -------------------------------------------------------------------
# A track's or a study's [air] table in SI (temperature_K, pressure_Pa, relative_humidity, or
# density_kg_m3 alone) or in race units (temperature_F, pressure_inHg, relative_humidity or
# dew_point_F, or density_altitude_ft alone: standard-day air of that density altitude, ISA).
# Converted once, at load: everything downstream is SI.
PA_PER_INHG = 3386.389  # inch of mercury at 0 degC
RACE_AIR_KEYS = ("temperature_F", "pressure_inHg", "dew_point_F", "density_altitude_ft")
_SAME_QUANTITY = (("temperature_K", "temperature_F"), ("pressure_Pa", "pressure_inHg"),
                  ("relative_humidity", "dew_point_F"),
                  ("density_kg_m3", "density_altitude_ft"))
_RANGES = {  # the schema's SI ranges (model/params/spec.py) in race units, with a hint
    "temperature_F": (-63.0, 152.0, "degF", "a temperature in K? write temperature_K"),
    "dew_point_F": (-80.0, 152.0, "degF", "a dew point in degC? convert to degF"),
    "pressure_inHg": (14.8, 32.4, "inHg", "a barometer in hPa or mbar? 1013 hPa = 29.92 inHg"),
    "density_altitude_ft": (-5000.0, 15000.0, "ft", "an altitude in m? 1 m = 3.281 ft"),
}


def F_to_K(temperature_F: float) -> float:
    return (temperature_F - 32.0) * 5.0 / 9.0 + 273.15


def relative_humidity_from_dew_point(temperature_K: float, dew_point_K: float) -> float:
    """RH = p_sat(dew point) / p_sat(air temperature), both by Buck's equation."""
    return saturation_vapour_pressure_Pa(dew_point_K) / saturation_vapour_pressure_Pa(
        temperature_K)


def _air_error(message: str, source: str | None, key: str) -> ModelInputError:
    return ModelInputError(message, source=source, key=key)


def air_to_si(air: dict, source: str | None = None, path: str = "air") -> dict:
    """An air table with its race-unit keys converted to SI (SI keys pass through unchanged).

    Raises ``ModelInputError`` naming ``source`` and ``path.key`` for a quantity given twice
    (in SI and race units), ``density_altitude_ft`` beside anything else, a value out of the
    range of its unit, a dew point above the air temperature or a humidity given in percent.
    """
    if not isinstance(air, dict) or not (set(air) & set(RACE_AIR_KEYS)
                                         or "relative_humidity" in air):
        return air
    for si_key, race_key in _SAME_QUANTITY:
        if si_key in air and race_key in air:
            raise _air_error(f"{si_key} and {race_key} give the same quantity twice: keep one",
                             source, f"{path}.{race_key}")
    values: dict[str, float] = {}
    for key in air:  # in the file's order, so the first bad key is the one named
        if key not in RACE_AIR_KEYS and key != "relative_humidity":
            continue
        v = air[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _air_error(f"expected a finite number, got {v!r}", source, f"{path}.{key}")
        values[key] = float(v)
        if key in _RANGES:
            lo, hi, unit, hint = _RANGES[key]
            if not lo <= v <= hi:
                raise _air_error(f"{v:g} {unit} is outside {lo:g} to {hi:g} {unit} ({hint})",
                                 source, f"{path}.{key}")
    rh = values.get("relative_humidity")
    if rh is not None and not 0.0 <= rh <= 1.0:
        hint = f" ({rh:g} %? write {rh / 100:g})" if 1.0 < rh <= 100.0 else ""
        raise _air_error(f"{rh:g} is not a fraction in 0..1{hint}", source,
                         f"{path}.relative_humidity")
    if "density_altitude_ft" in air:
        others = sorted(set(air) - {"density_altitude_ft"})
        if others:
            raise _air_error(f"density_altitude_ft stands alone (standard-day air of that "
                             f"density altitude); drop {', '.join(others)}", source,
                             f"{path}.density_altitude_ft")
        return {"density_kg_m3": density_at_altitude_kg_m3(values["density_altitude_ft"])}
    out = {k: v for k, v in air.items() if k not in RACE_AIR_KEYS}
    if "temperature_F" in values:
        out["temperature_K"] = F_to_K(values["temperature_F"])
    if "pressure_inHg" in values:
        out["pressure_Pa"] = values["pressure_inHg"] * PA_PER_INHG
    if "dew_point_F" in values:
        if "temperature_K" not in out:
            raise _air_error("a dew point needs the air temperature (temperature_F or "
                             "temperature_K)", source, f"{path}.dew_point_F")
        dew_K = F_to_K(values["dew_point_F"])
        if dew_K > out["temperature_K"] + 1e-9:
            raise _air_error(f"{values['dew_point_F']:g} degF is above the air temperature "
                             f"({(out['temperature_K'] - 273.15) * 1.8 + 32:.1f} degF)",
                             source, f"{path}.dew_point_F")
        out["relative_humidity"] = min(1.0, relative_humidity_from_dew_point(
            out["temperature_K"], dew_K))
    return out
