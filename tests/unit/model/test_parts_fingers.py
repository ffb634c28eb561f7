"""Clutch fingers (model/fingers.py), seed eqs 1-12, each against a hand calculation.

Angles from the radial direction: x (axial) = L sin(theta), y (radial) = L cos(theta).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model import fingers
from model.topfuel import START_MARGIN_RAD

# finger 1 of the Lex Joon car (a primary lever), written out so the test owns its numbers
F1 = {
    "base_mass_kg": 0.032, "pivot_radius_m": 0.085, "L_g_m": 0.034, "theta_d_rad": 0.30,
    "L_e_m": 0.062, "theta_r_rad": 0.113144, "y_f_m": 0.012, "L_f_base_m": 0.016,
    "dL_f_45deg_m": -0.002, "weight_L_m": 0.045, "weight_theta_d_rad": 0.35,
}
OMEGA = 8000 * math.pi / 30.0


def test_release_position_is_L_e_sin_theta_r():
    # 0.062 m * sin(0.113144) = 7.00 mm (the car file's comment)
    assert float(fingers.release_position_m(0.062, 0.113144)) == pytest.approx(7.00e-3, abs=5e-6)
    assert float(fingers.release_position_m(0.058, 0.161040)) == pytest.approx(9.30e-3, abs=5e-6)


def test_eq7_bearing_angle_and_eq3_inverse():
    x_c = 5.0e-3
    th = float(fingers.bearing_angle_rad(x_c, 0.062))
    assert th == pytest.approx(math.asin(5.0 / 62.0), rel=1e-12)
    assert 0.062 * math.sin(th) == pytest.approx(x_c, rel=1e-12)  # eq 3: x_e = L_e sin theta_e


def test_eq8_plate_angle_with_wear():
    assert float(fingers.plate_angle_rad(0.113144, 0.0, 0.012)) == pytest.approx(0.113144)
    # 0.1 mm of pack wear on a 12 mm arm: + asin(0.1 / 12)
    got = float(fingers.plate_angle_rad(0.113144, 1e-4, 0.012))
    assert got == pytest.approx(0.113144 + math.asin(1e-4 / 0.012), rel=1e-12)
    assert got > 0.113144  # wear makes the plate-restraint angle larger (seed)


def test_eqs_1_2_5_centre_of_gravity_without_added_weight():
    th_e = 0.12
    x_g, y_g, m = (float(v) for v in fingers.cg_vector_m(th_e, F1, 0.0))
    th_g = th_e + 0.30  # eq 5
    assert x_g == pytest.approx(0.034 * math.sin(th_g))  # eq 1
    assert y_g == pytest.approx(0.034 * math.cos(th_g))  # eq 2
    assert m == pytest.approx(0.032)


def test_eq6_mass_weighted_mean_with_added_weight():
    th_e, m_add = 0.12, 0.016
    x_g, y_g, m = (float(v) for v in fingers.cg_vector_m(th_e, F1, m_add))
    base = (0.034 * math.sin(0.42), 0.034 * math.cos(0.42))
    weight = (0.045 * math.sin(0.47), 0.045 * math.cos(0.47))
    m_tot = 0.032 + 0.016
    assert m == pytest.approx(m_tot)
    assert x_g == pytest.approx((base[0] * 0.032 + weight[0] * 0.016) / m_tot)
    assert y_g == pytest.approx((base[1] * 0.032 + weight[1] * 0.016) / m_tot)
    # with equal masses the CG sits half-way between the two centres
    x_h, y_h, _ = (float(v) for v in fingers.cg_vector_m(th_e, F1, 0.032))
    assert x_h == pytest.approx(0.5 * (base[0] + weight[0]))
    assert y_h == pytest.approx(0.5 * (base[1] + weight[1]))


def test_eqs_9_10_centrifugal_moment():
    th_e, m_add = 0.12, 0.016
    m_tot = 0.048
    x_g = (0.034 * math.sin(0.42) * 0.032 + 0.045 * math.sin(0.47) * 0.016) / m_tot
    y_g = (0.034 * math.cos(0.42) * 0.032 + 0.045 * math.cos(0.47) * 0.016) / m_tot
    r = 0.085 + y_g
    force = m_tot * r * OMEGA**2  # eq 9
    hand = x_g * force  # eq 10
    got = float(fingers.centrifugal_moment_Nm(th_e, OMEGA, F1, m_add))
    assert got == pytest.approx(hand, rel=1e-12)
    assert got == pytest.approx(64.3, rel=2e-3)  # to read: ~4 kN on the CG at 8000 rpm, 16 mm arm


def test_moment_scales_with_omega_squared_and_added_mass_raises_it():
    m1 = float(fingers.centrifugal_moment_Nm(0.12, OMEGA, F1, 0.0))
    m2 = float(fingers.centrifugal_moment_Nm(0.12, 2 * OMEGA, F1, 0.0))
    assert m2 == pytest.approx(4 * m1, rel=1e-12)
    assert float(fingers.centrifugal_moment_Nm(0.12, OMEGA, F1, 0.010)) > m1


@pytest.mark.parametrize(("theta_f", "L_f"), [
    (0.0, 0.016), (math.pi / 4, 0.014), (math.pi / 8, 0.015),
])
def test_eqs_11_12_clamp_lever(theta_f, L_f):
    th_free = F1["theta_r_rad"] + theta_f  # eq 11: theta_f = theta_e_free - theta_r
    # eq 12: L_f = L_f_base + (theta_f / 45 deg) dL_f_45; the arm is L_f cos(theta_f)
    assert float(fingers.clamp_lever_m(th_free, F1)) == pytest.approx(L_f * math.cos(theta_f))


def test_finger_loads_free_clamps_and_bound_pushes_the_cannon():
    x_c, wear = 6.0e-3, 5e-5
    th_b = math.asin(x_c / 0.062)
    th_f = 0.113144 + math.asin(wear / 0.012)
    m_free = float(fingers.centrifugal_moment_Nm(th_f, OMEGA, F1, 0.016))
    m_bear = float(fingers.centrifugal_moment_Nm(th_b, OMEGA, F1, 0.016))
    lever = (0.016 - 0.002 * (th_f - 0.113144) / (math.pi / 4)) * math.cos(th_f - 0.113144)
    clamp, cannon, margin = (float(v) for v in fingers.finger_loads(x_c, wear, OMEGA, F1, 0.016,
                                                                    1.0))
    assert clamp == pytest.approx(m_free / lever, rel=1e-12)  # clamp = moment / lever
    assert cannon == 0.0
    assert margin == pytest.approx(th_b - th_f, rel=1e-12)
    assert margin < 0  # bearing at 6 mm holds a finger that releases at 7 mm
    clamp, cannon, _ = (float(v) for v in fingers.finger_loads(x_c, wear, OMEGA, F1, 0.016, 0.0))
    assert clamp == 0.0
    y_e = 0.062 * math.cos(th_b)  # eq 4
    assert cannon == pytest.approx(m_bear / y_e, rel=1e-12)  # cannon force = moment / y_e


@given(x_c=st.floats(1e-3, 2e-2), wear=st.floats(0.0, 2e-4))
@settings(max_examples=50, deadline=None)
def test_margin_changes_sign_at_the_worn_release_position(x_c, wear):
    th_free = math.asin(wear / 0.012) + 0.113144
    x_release = 0.062 * math.sin(th_free)
    _, _, margin = fingers.finger_loads(x_c, wear, OMEGA, F1, 0.0, 0.0)
    assert (float(margin) >= 0) == (x_c >= x_release) or abs(x_c - x_release) < 1e-12


def test_preload_from_half_turns():
    prm = {
        "car.clutch.preload.springs": 6.0,
        "car.clutch.preload.spring_rate_N_m": 90000.0,
        "car.clutch.preload.base_compression_m": 0.002,
        "car.clutch.preload.compression_per_half_turn_m": 0.0005,
        "setup.clutch.preload_half_turns": 4.0,
    }
    # 6 springs * 90 kN/m * (2 mm + 4 * 0.5 mm) = 2160 N
    assert float(fingers.preload_N(prm)) == pytest.approx(2160.0)
    prm["setup.clutch.preload_half_turns"] = 8.0
    assert float(fingers.preload_N(prm)) == pytest.approx(3240.0)  # + 540 N per two half-turns


def _hand_finger_sums(ps):
    """Clamp (free fingers) and cannon force (bound fingers) at the hit, from the car file."""
    car, setup = ps.car, ps.setup
    omega = setup["engine"]["launch_rpm"] * math.pi / 30.0
    fl = car["clutch"]["finger"]
    added = [g * 1e-3 for g in setup["fingers"]["added_mass_g"]]
    k0 = setup["clutch"]["starting_finger"] - 1
    # the starting finger a fixed margin before its release (model.topfuel.start_position_m)
    x_c0 = fl[k0]["L_e_m"] * math.sin(fl[k0]["theta_r_rad"] - START_MARGIN_RAD)
    clamp = cannon_force = 0.0
    for f, m_add in zip(fl, added, strict=True):
        m = f["base_mass_kg"] + m_add

        def moment(th_e, f=f, m_add=m_add, m=m):
            x_g = (f["L_g_m"] * math.sin(th_e + f["theta_d_rad"]) * f["base_mass_kg"]
                   + f["weight_L_m"] * math.sin(th_e + f["weight_theta_d_rad"]) * m_add) / m
            y_g = (f["L_g_m"] * math.cos(th_e + f["theta_d_rad"]) * f["base_mass_kg"]
                   + f["weight_L_m"] * math.cos(th_e + f["weight_theta_d_rad"]) * m_add) / m
            return x_g * m * (f["pivot_radius_m"] + y_g) * omega**2

        if f["L_e_m"] * math.sin(f["theta_r_rad"]) < x_c0 - 1e-12:  # free: on the plate
            clamp += moment(f["theta_r_rad"]) / f["L_f_base_m"]  # no wear: theta_f = 0
        else:
            th_b = math.asin(x_c0 / f["L_e_m"])
            cannon_force += moment(th_b) / (f["L_e_m"] * math.cos(th_b))
    pre = car["clutch"]["preload"]
    preload = pre["springs"] * pre["spring_rate_N_m"] * (
        pre["base_compression_m"]
        + setup["clutch"]["preload_half_turns"] * pre["compression_per_half_turn_m"])
    return clamp - preload, cannon_force / car["cannon"]["piston_area_m2"]


@pytest.mark.parametrize("start", [9, 3])
def test_assembled_clamp_and_cannon_pressure_at_the_hit(start):
    """The assembly (model/topfuel.py) sums the parts as the seed says: clamp = sum of
    moment / lever over free fingers minus the preload; cannon P = sum of moment / y_e / A."""
    import numpy as np

    import model
    from model.topfuel import initial_latch

    ps = model.ParameterSet.load().set("clutch.starting_finger", start)
    lay, p = model.build_layout(ps)
    mdl = model.build_model(lay, "switched")
    x0 = np.asarray(mdl.x0(p)).ravel()
    u0 = np.concatenate([initial_latch(lay, p), np.zeros(mdl.n_timers)])
    y = dict(zip(mdl.outputs, np.asarray(mdl.y(x0, p, 0.0, u0)).ravel(), strict=True))
    clamp, pressure = _hand_finger_sums(ps)
    assert y["fingers_free"] == start - 1
    assert y["clamp_load_N"] == pytest.approx(max(clamp, 0.0), rel=1e-9)
    assert y["cannon_pressure_true_Pa"] == pytest.approx(pressure, rel=1e-9)
    # the smooth formulation agrees at the hit within its sigmoid tails
    ys = dict(zip(mdl.outputs, np.asarray(model.build_model(lay, "smooth").y(x0, p, 0.0)).ravel(),
                  strict=True))
    # (the clamp floor is a smooth max with a 50 N width)
    assert ys["clamp_load_N"] == pytest.approx(max(clamp, 0.0), rel=1e-3, abs=50.0)
    assert ys["cannon_pressure_true_Pa"] == pytest.approx(pressure, rel=1e-2)
