"""The assembled right-hand side (model/topfuel.py): the smooth formulation must converge to the
switched one as the sharpness goes up (design.md, "Two formulations"), state by state."""

from __future__ import annotations

import numpy as np
import pytest

import model
from model.clutch import KERNEL_RATES_PER_S, KERNEL_WEIGHTS
from model.topfuel import START_MARGIN_RAD, STATES

Q_END_W_M2 = 3.0e6  # a constant flux into the end plates since the hit (kernel states below)


@pytest.fixture(scope="module")
def parts():
    ps = model.ParameterSet.load()
    lay, _ = model.build_layout(ps)
    return ps, lay, model.build_model(lay, "smooth"), model.build_model(lay, "switched")


def _state(v=50.0, slip=0.1, t_twist=0.1, t=1.0):
    """A mid-run state away from every switch: slipping clutch, tyre at 10 % slip, the rear
    tyres 3 cm down and rising, the end plates after a constant flux since the hit."""
    r = 0.465
    x = dict(engine_speed_rad_s=800.0, pack_speed_rad_s=600.0, driveshaft_twist_rad=0.05,
             axle_speed_rad_s=600.0 / 2.8, sidewall_twist_rad=t_twist,
             tread_speed_rad_s=v * (1 + slip) / r, vehicle_speed_m_s=v, distance_m=100.0,
             cannon_volume_out_m3=5.0e-6, clutch_work_J=3.0e6, wear_m=3.0e-5,
             cannon_pressure_sensor_Pa=2.0e6, rear_tyre_deflection_m=0.03,
             rear_tyre_deflection_rate_m_s=-0.1, tyre_slip_patch=0.8 * slip)
    for k, a in enumerate(KERNEL_RATES_PER_S):
        x[f"end_plate_flux_{k + 1}_J_m2"] = Q_END_W_M2 * (1.0 - np.exp(-a * t)) / a
    return np.array([x[s] for s in STATES])


def _rhs_error(parts, x, t, scale):
    ps, _, smooth, switched = parts
    lay, p = model.build_layout(ps, model.Sharpness().scaled(scale))
    latch = (np.asarray(switched.margin(x, p)).ravel() >= 0).astype(float)
    fire = np.asarray(ps.setup["timers"]["fire_s"])
    u = np.concatenate([latch, (fire <= t).astype(float)])
    f_sm = np.asarray(smooth.f(x, p, t)).ravel()
    f_sw = np.asarray(switched.f(x, p, t, u)).ravel()
    return np.abs(f_sm - f_sw) / (np.abs(f_sw) + 1e-9 + 1e-6 * np.abs(x))


JET = STATES.index("cannon_volume_out_m3")
TYRE = [STATES.index("tread_speed_rad_s"), STATES.index("vehicle_speed_m_s")]


def test_rhs_converges_with_sharpness_mid_run(parts):
    x, t = _state(), 1.0
    errs = [_rhs_error(parts, x, t, k) for k in (1.0, 1e-1, 1e-2, 1e-3)]
    others = [np.delete(e, JET).max() for e in errs]
    assert others[-1] < 5e-4, others
    assert others[-1] < others[0]
    # the jet flow: the switched law sqrt(P + 1 Pa) - 1 is eq 15 up to 1 / sqrt(P) (~1e-3 at
    # the ~1.7 MPa of this state), so the smooth one converges to eq 15, not to it
    assert errs[-1][JET] < 1.5e-3


def test_rhs_converges_with_sharpness_at_launch_speed(parts):
    # at v = the slip-speed floor (1 m/s): the smooth floor max(v, floor) and the rolling-drag
    # onset must sharpen with Sharpness too (they were fixed at 0.25 floor and tanh(v / floor))
    x, t = _state(v=1.0, slip=0.2), 1.0
    err = _rhs_error(parts, x, t, 1e-4)[TYRE].max()
    assert err < 5e-4, err


def _outputs(parts, x, t):
    ps, lay, _, switched = parts
    _, p = model.build_layout(ps)
    latch = (np.asarray(switched.margin(x, p)).ravel() >= 0).astype(float)
    fire = np.asarray(ps.setup["timers"]["fire_s"])
    u = np.concatenate([latch, (fire <= t).astype(float)])
    y = dict(zip(switched.outputs, np.asarray(switched.y(x, p, t, u)).ravel(), strict=True))
    xdot = dict(zip(STATES, np.asarray(switched.f(x, p, t, u)).ravel(), strict=True))
    return y, xdot


def test_tyre_and_vertical_load_chain_by_hand(parts):
    """Eqs 22-28, the chassis pitch and the slip relaxation, assembled, at one state
    (switched: exact ops)."""
    ps = parts[0]
    x, t = _state(v=50.0, slip=0.1, t_twist=0.1), 1.0
    y, xdot = _outputs(parts, x, t)
    car, g = ps.car, 9.80665
    veh, ty, aero = car["vehicle"], car["tyre"], car["aero"]
    rho = ps.air_density_kg_m3()
    v, w_t, tw_t = 50.0, x[STATES.index("tread_speed_rad_s")], 0.1
    z, zd, kappa = 0.03, -0.1, 0.08
    m = veh["mass_kg"] - veh["fuel_burn_kg_per_s"] * t
    a, wb, h = veh["cg_to_front_m"], veh["wheelbase_m"], veh["cg_height_m"]
    c_df = float(np.interp(v, aero["downforce"]["speed_m_s"], aero["downforce"]["coefficient"]))
    f_down = 0.5 * c_df * rho * v**2 * aero["wing_plan_area_m2"]  # eq 25
    drag = 0.5 * rho * aero["drag_coefficient"] * aero["frontal_area_m2"] * v**2
    w_r = 2 * (ty["vertical_stiffness_N_m"] * z + ty["vertical_damping_N_s_m"] * zd)
    squat = tw_t * ty["squat_m_per_rad"]  # eq 26
    extra = 0.5 * (w_r - veh["mass_kg"] * g * a / wb)
    growth = (ty["growth_mass_kg"] * ty["static_radius_m"] * w_t**2 - extra) / ty[
        "radial_stiffness_N_m"]  # eq 27
    r = ty["static_radius_m"] + growth - squat  # eq 28
    wheel_slip = (w_t * r - v) / max(v, ty["slip_speed_floor_m_s"])
    bk = ty["pacejka_B"] * kappa
    mu = ps.track["grip_factor"] * ty["pacejka_D"] * np.sin(ty["pacejka_C"] * np.arctan(
        bk - ty["pacejka_E"] * (bk - np.arctan(bk))))  # eq 22, at the patch's slip
    f_x = mu * w_r
    w_24 = m * g * a / wb + f_x * h / wb + f_down  # eq 24, quasi-static
    f_roll = m * g * (ty["rolling_A"] + ty["rolling_B_s_m"] * v)  # eq 23
    accel = (f_x - drag - f_roll) / m
    hand = {"mass_kg": m, "downforce_N": f_down, "drag_N": drag, "squat_m": squat,
            "growth_m": growth, "rolling_radius_m": r, "wheel_slip": wheel_slip,
            "tyre_slip": kappa, "tyre_mu": mu, "rear_load_N": w_r, "rear_load_eq24_N": w_24,
            "drive_force_N": f_x, "accel_m_s2": accel, "rear_tyre_deflection_m": z}
    for k, val in hand.items():
        assert y[k] == pytest.approx(val, rel=1e-9), k
    assert xdot["vehicle_speed_m_s"] == pytest.approx(accel, rel=1e-9)
    j_t = ty["tread_inertia_kgm2"]
    t_side = ty["sidewall_stiffness_Nm_rad"] * tw_t + ty["sidewall_damping_Nm_s_rad"] * (
        x[STATES.index("axle_speed_rad_s")] - w_t)
    assert xdot["tread_speed_rad_s"] == pytest.approx((t_side - f_x * r) / j_t, rel=1e-9)
    # the chassis pitches about the front contact: M_p z'' = W_r,eq24 - W_r
    m_p = (veh["pitch_inertia_kgm2"] + m * a**2) / wb**2
    assert xdot["rear_tyre_deflection_m"] == pytest.approx(zd)
    assert xdot["rear_tyre_deflection_rate_m_s"] == pytest.approx((w_24 - w_r) / m_p, rel=1e-9)
    # sigma dk/dt + V k = omega r - v (Pacejka's transient slip)
    assert xdot["tyre_slip_patch"] == pytest.approx(
        (w_t * r - v - v * kappa) / ty["relaxation_length_m"], rel=1e-9)


def test_clutch_chain_by_hand(parts):
    """Fingers (eqs 1-12), clamp, eqs 19-21 and the engine, assembled, at one state."""
    ps = parts[0]
    x, t = _state(), 1.0
    y, xdot = _outputs(parts, x, t)
    car, setup = ps.car, ps.setup
    cl = car["clutch"]
    w_e, w_c = 800.0, 600.0
    wear, v_out, work = 3.0e-5, 5.0e-6, 3.0e6
    fl = cl["finger"]
    k0 = setup["clutch"]["starting_finger"] - 1
    w = START_MARGIN_RAD  # the start: this margin before its release (topfuel.start_position_m)
    x_c = fl[k0]["L_e_m"] * np.sin(fl[k0]["theta_r_rad"] - w) + v_out / car["cannon"][
        "chamber_area_m2"]  # eqs 16, 17
    clamp = cannon = 0.0
    n_free = 0
    for f, g_add in zip(fl, setup["fingers"]["added_mass_g"], strict=True):
        m_add, m0 = g_add * 1e-3, f["base_mass_kg"]
        th_b = np.arcsin(x_c / f["L_e_m"])  # eq 7
        th_f = f["theta_r_rad"] + np.arcsin(wear / f["y_f_m"])  # eq 8
        th = th_f if th_b >= th_f else th_b
        x_g = (f["L_g_m"] * np.sin(th + f["theta_d_rad"]) * m0
               + f["weight_L_m"] * np.sin(th + f["weight_theta_d_rad"]) * m_add) / (m0 + m_add)
        y_g = (f["L_g_m"] * np.cos(th + f["theta_d_rad"]) * m0
               + f["weight_L_m"] * np.cos(th + f["weight_theta_d_rad"]) * m_add) / (m0 + m_add)
        moment = x_g * (m0 + m_add) * (f["pivot_radius_m"] + y_g) * w_e**2  # eqs 9, 10
        if th_b >= th_f:
            n_free += 1
            theta_f = th_f - f["theta_r_rad"]  # eq 11
            l_f = f["L_f_base_m"] + theta_f / (np.pi / 4) * f["dL_f_45deg_m"]  # eq 12
            clamp += moment / (l_f * np.cos(theta_f))
        else:
            cannon += moment / (f["L_e_m"] * np.cos(th_b))
    pre = cl["preload"]
    clamp -= pre["springs"] * pre["spring_rate_N_m"] * (
        pre["base_compression_m"]
        + setup["clutch"]["preload_half_turns"] * pre["compression_per_half_turn_m"])
    assert y["fingers_free"] == n_free and 8 < n_free < 18
    assert y["bearing_position_m"] == pytest.approx(x_c, rel=1e-12)
    assert y["clamp_load_N"] == pytest.approx(clamp, rel=1e-9)
    assert y["cannon_pressure_true_Pa"] == pytest.approx(
        cannon / car["cannon"]["piston_area_m2"], rel=1e-9)  # eq 13
    # temperatures (eqs 19, 20) and the friction table
    th = cl["thermal"]
    surfaces = 2 * setup["clutch"]["discs"]
    w_area = work / (surfaces * np.pi * (cl["r_outer_m"] ** 2 - cl["r_inner_m"] ** 2))
    rc = th["plate_density_kg_m3"] * th["plate_heat_capacity_J_kgK"]
    t_fl = th["initial_temp_K"] + th["floater_sides_heated"] * w_area / (
        rc * th["floater_thickness_m"])
    # eq 20 for a constant flux q since the hit: F gamma (q t) / sqrt(rho c lambda t); the
    # model's five-exponential Duhamel kernel holds it within 1.2 %
    gain = th["end_plate_flux_factor"] * th["end_plate_heat_share"] / np.sqrt(
        rc * th["end_plate_conductivity_W_mK"])
    t_end_seed = th["initial_temp_K"] + gain * Q_END_W_M2 * t / np.sqrt(t)
    conv = sum(w * x[STATES.index(f"end_plate_flux_{k + 1}_J_m2")]
               for k, w in enumerate(KERNEL_WEIGHTS))
    t_end = th["initial_temp_K"] + 0.5 * gain * conv
    floaters = setup["clutch"]["discs"] - 1
    t_mean = (floaters * t_fl + 2 * t_end) / (floaters + 2)
    assert y["floater_temp_K"] == pytest.approx(t_fl, rel=1e-9)
    assert y["end_plate_temp_K"] == pytest.approx(t_end, rel=1e-9)
    assert y["end_plate_temp_K"] - th["initial_temp_K"] == pytest.approx(
        t_end_seed - th["initial_temp_K"], rel=0.012)
    assert y["clutch_temp_K"] == pytest.approx(t_mean, rel=1e-9)
    mu_rows = [np.interp(200.0, cl["mu"]["slip_rad_s"], row) for row in cl["mu"]["value"]]
    mu = float(np.interp(y["clutch_temp_K"], cl["mu"]["temp_K"], mu_rows))
    assert y["clutch_mu"] == pytest.approx(mu, rel=1e-9)
    r_eff = 0.5 * (cl["r_outer_m"] + cl["r_inner_m"])
    cap = surfaces * mu * clamp * r_eff  # eq 21
    assert y["clutch_torque_Nm"] == pytest.approx(min(cap, cl["lock_damping_Nm_s_rad"] * 200.0),
                                                  rel=1e-9)
    # engine: wide open map at 800 rad/s x spark 1 x the tune at 1 s x the air (a Roots
    # blower: air per cycle ~ rho x drive x w_b / (w_b + w_leak), torque ~ air ** k)
    tm, bl = car["engine"]["torque_map"], car["engine"]["blower"]
    mult = float(np.interp(t, car["engine"]["multiplier"]["time_s"],
                           car["engine"]["multiplier"]["factor"]))
    drive, leak = setup["engine"]["blower_drive_ratio"], bl["leak_speed_rpm"] * np.pi / 30
    ref = bl["reference_drive_ratio"]
    air = (ps.air_density_kg_m3() / bl["reference_density_kg_m3"] * (drive * drive * w_e / (
        drive * w_e + leak)) / (ref * ref * w_e / (ref * w_e + leak))) ** bl["density_exponent"]
    t_e = float(np.interp(w_e * 30 / np.pi, tm["speed_rpm"], tm["torque_Nm"][-1])) * mult * air
    assert y["air_factor"] == pytest.approx(air, rel=1e-9)
    assert y["engine_torque_Nm"] == pytest.approx(t_e, rel=1e-9)
    j_e = car["engine"]["inertia_kgm2"]
    assert xdot["engine_speed_rad_s"] == pytest.approx((t_e - y["clutch_torque_Nm"]) / j_e,
                                                       rel=1e-9)
    # heat rate (eq 18 as a rate) and jets: timers 1, 2 have fired at t = 1 s
    assert xdot["clutch_work_J"] == pytest.approx(y["clutch_torque_Nm"] * (w_e - w_c), rel=1e-9)
    cn = car["cannon"]
    p = y["cannon_pressure_true_Pa"]
    q = sum(cn["discharge_coefficient"] * np.pi / 4 * (d * 1e-3) ** 2 * np.sqrt(2 * p / cn[
        "fluid_density_kg_m3"]) for d, tf in zip(setup["timers"]["jet_diameter_mm"],
                                                 setup["timers"]["fire_s"], strict=True) if tf <= t)
    assert xdot["cannon_volume_out_m3"] == pytest.approx(q, rel=2.0 / np.sqrt(p))
