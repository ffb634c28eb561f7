"""Clutch fingers: geometry, added weights, status, centrifugal moment, clamp and cannon load.

Seed 000 eqs 1-12. Angles are measured from the radial direction: x (axial) = L sin(theta),
y (radial) = L cos(theta). Each function takes per-finger arrays (lists of floats or SX).
"""

from __future__ import annotations

import math

import casadi as ca


def release_position_m(L_e_m, theta_r_rad):
    """Bearing position at which a finger is released with no wear (eq 7 = eq 8, x_w = 0)."""
    return L_e_m * ca.sin(theta_r_rad)


def bearing_angle_rad(x_c_m, L_e_m):
    """Tip angle of a finger restrained by the release bearing (eq 7)."""
    return ca.asin(x_c_m / L_e_m)


def plate_angle_rad(theta_r_rad, wear_m, y_f_m):
    """Tip angle of a finger restrained by the pressure plate, with pack wear (eq 8)."""
    return theta_r_rad + ca.asin(wear_m / y_f_m)


def cg_vector_m(theta_e_rad, f: dict, added_mass_kg):
    """Centre of gravity of lever plus added weight (eqs 1, 2, 5, 6): (x_g, y_g, total mass).

    Eq 6 read as the mass-weighted mean of the two centre vectors (design.md).
    """
    return _cg_from_sin_cos(ca.sin(theta_e_rad), ca.cos(theta_e_rad), f, added_mass_kg)


def _cg_from_sin_cos(sin_e, cos_e, f: dict, added_mass_kg):
    """``cg_vector_m`` from the sine and cosine of the tip angle: eqs 1, 2, 5, 6 with
    sin(theta_e + theta_d) and cos(theta_e + theta_d) expanded, so that the lever's own
    angles enter through factors of the parameters alone (no trigonometry of the state)."""
    m0 = f["base_mass_kg"]
    m = m0 + added_mass_kg
    L_g, L_w = f["L_g_m"], f["weight_L_m"]
    d_g, d_w = f["theta_d_rad"], f["weight_theta_d_rad"]  # eq 5: theta_g = theta_e + d_g
    a = (L_g * m0 * ca.cos(d_g) + L_w * added_mass_kg * ca.cos(d_w)) / m
    b = (L_g * m0 * ca.sin(d_g) + L_w * added_mass_kg * ca.sin(d_w)) / m
    return a * sin_e + b * cos_e, a * cos_e - b * sin_e, m


def centrifugal_moment_Nm(theta_e_rad, omega_rad_s, f: dict, added_mass_kg):
    """Moment about the pivot, M = x_g m r omega^2 (eqs 9, 10), r = pivot radius + y_g."""
    return _moment_from_sin_cos(ca.sin(theta_e_rad), ca.cos(theta_e_rad), omega_rad_s, f,
                                added_mass_kg)


def _moment_from_sin_cos(sin_e, cos_e, omega_rad_s, f: dict, added_mass_kg):
    x_g, y_g, m = _cg_from_sin_cos(sin_e, cos_e, f, added_mass_kg)
    return x_g * m * (f["pivot_radius_m"] + y_g) * omega_rad_s**2


def clamp_lever_m(theta_free_rad, f: dict):
    """Perpendicular arm from pivot to the pressure-plate contact (eqs 11, 12)."""
    theta_f = theta_free_rad - f["theta_r_rad"]  # eq 11
    return _lever_length_m(theta_f, f) * ca.cos(theta_f)


def _lever_length_m(theta_f_rad, f: dict):
    return f["L_f_base_m"] + theta_f_rad / (math.pi / 4.0) * f["dL_f_45deg_m"]  # eq 12


def finger_loads(x_c_m, wear_m, omega_rad_s, f: dict, added_mass_kg, status_free):
    """Per-finger (clamp force on the plate, force on the cannon, release margin in rad).

    ``status_free`` is 1 for a finger on the pressure plate and 0 for one on the bearing
    (the switched latch or the smooth sigmoid of the margin, chosen by the caller).

    The same equations as ``bearing_angle_rad``, ``plate_angle_rad``,
    ``centrifugal_moment_Nm`` and ``clamp_lever_m``, written with the sines and cosines of
    the two tip angles in closed form (sin asin s = s, cos asin s = sqrt(1 - s^2), the angle
    sums expanded): two arcsines and two square roots per finger where the angles took ten
    sines and cosines, and every trigonometric factor of the lever's geometry a function of
    the parameters alone, which the compiled right-hand side evaluates once per run
    (``model.simulate``).
    """
    s_b = x_c_m / f["L_e_m"]  # eq 7: sin of the bearing-restrained tip angle
    c_b = ca.sqrt(1.0 - s_b * s_b)  # |theta| < 90 deg: the cosine is positive
    u = wear_m / f["y_f_m"]  # eq 8: theta_free = theta_r + asin(u)
    c_u = ca.sqrt(1.0 - u * u)
    s_r, c_r = ca.sin(f["theta_r_rad"]), ca.cos(f["theta_r_rad"])
    s_f, c_f = s_r * c_u + c_r * u, c_r * c_u - s_r * u
    theta_f = ca.asin(u)  # eq 11: theta_free - theta_r
    m_free = _moment_from_sin_cos(s_f, c_f, omega_rad_s, f, added_mass_kg)
    m_bear = _moment_from_sin_cos(s_b, c_b, omega_rad_s, f, added_mass_kg)
    clamp = status_free * m_free / (_lever_length_m(theta_f, f) * c_u)
    cannon = (1.0 - status_free) * m_bear / (f["L_e_m"] * c_b)  # y_e, eq 4
    return clamp, cannon, release_margin_rad(x_c_m, wear_m, f)


def release_margin_rad(x_c_m, wear_m, f: dict):
    """Bearing-restrained less plate-restrained tip angle (eq 7 less eq 8): > 0 released."""
    return bearing_angle_rad(x_c_m, f["L_e_m"]) - plate_angle_rad(f["theta_r_rad"], wear_m,
                                                                   f["y_f_m"])


def preload_N(prm: dict):
    """Preload-spring load subtracted from the summed finger clamp (seed, clamp load)."""
    p = "car.clutch.preload."
    turns = prm["setup.clutch.preload_half_turns"]
    compression = prm[p + "base_compression_m"] + turns * prm[p + "compression_per_half_turn_m"]
    return prm[p + "springs"] * prm[p + "spring_rate_N_m"] * compression
