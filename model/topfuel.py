"""The Top Fuel driveline assembled from its parts: states, dynamics f, outputs y, energy q.

States (x), all SI:
    0 engine speed, 1 clutch pack speed, 2 driveshaft twist (pack side), 3 axle speed,
    4 sidewall twist, 5 tread speed, 6 vehicle speed, 7 distance, 8 fluid bled from the cannon,
    9 clutch friction work, 10 pack wear, 11 logged cannon pressure (sensor lag),
    12, 13 rear tyre vertical deflection and its rate (chassis pitch, model/chassis.py),
    14-18 the end plates' flux history (eq 20 by Duhamel, model/clutch.py),
    19 the contact patch's slip (relaxation length, model/tyre.py).

``smooth``: f(x, p, t), y(x, p, t) twice differentiable (the collocation code uses them as
they are). ``switched``: the same parts with exact switches, and an extra input u holding the
per-finger one-way latch and the timer flags, updated between steps by the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from . import cannon, chassis, clutch, engine, fingers, shafts, tyre
from .layout import Layout, Sharpness
from .smoothing import Exact, Smooth

# state name -> typical magnitude (the integrators work on x / scale, so that one tolerance
# fits engine speed and bled volume alike)
STATE_SCALES = {
    "engine_speed_rad_s": 1e3, "pack_speed_rad_s": 1e3, "driveshaft_twist_rad": 1.0,
    "axle_speed_rad_s": 3e2, "sidewall_twist_rad": 1.0, "tread_speed_rad_s": 3e2,
    "vehicle_speed_m_s": 1e2, "distance_m": 4e2, "cannon_volume_out_m3": 3e-5,
    "clutch_work_J": 1e7, "wear_m": 1e-3, "cannon_pressure_sensor_Pa": 3e6,
    "rear_tyre_deflection_m": 0.05, "rear_tyre_deflection_rate_m_s": 0.5,
    "end_plate_flux_1_J_m2": 2e7, "end_plate_flux_2_J_m2": 1e7, "end_plate_flux_3_J_m2": 1.5e6,
    "end_plate_flux_4_J_m2": 1.5e5, "end_plate_flux_5_J_m2": 1.5e4,
    "tyre_slip_patch": 0.1,
}
STATES = tuple(STATE_SCALES)
N_KERNEL = 5
ENERGY = ("engine_work_J", "tyre_slip_loss_J", "aero_work_J", "rolling_work_J",
          "damping_loss_J", "final_drive_loss_J", "fuel_kinetic_J", "pitch_loads_work_J")
FINGER_KEYS = ("base_mass_kg", "pivot_radius_m", "L_g_m", "theta_d_rad", "L_e_m", "theta_r_rad",
               "y_f_m", "L_f_base_m", "dL_f_45deg_m", "weight_L_m", "weight_theta_d_rad")
@dataclass(eq=False)
class TopFuel:
    """CasADi functions of one structure and formulation (built once, cached)."""

    formulation: str
    layout_names: tuple
    f: ca.Function  # (x, p, t[, u]) -> xdot
    y: ca.Function  # (x, p, t[, u]) -> outputs
    q: ca.Function  # (x, p, t[, u]) -> energy rates
    x0: ca.Function  # p -> initial state
    margin: ca.Function  # (x, p) -> per-finger release margin (rad); > 0 means released
    outputs: tuple
    n_fingers: int
    n_timers: int

    @property
    def nx(self) -> int:
        return len(STATES)

    @property
    def nu(self) -> int:
        return self.n_fingers + self.n_timers if self.formulation == "switched" else 0


# [ours] the starting finger's tip angle at the hit, this far short of its release, and the
# switched latch's re-catch band: a physical setting of the starting finger (and of the latch),
# fixed whatever the smooth formulation's widths, so that a sharper smooth model converges to
# the same switched run. Equal to the default finger width, where the smooth release, centred
# on the switched one, starts at the hit too.
START_MARGIN_RAD = 4e-4
# the switched latch re-catches a finger that wear hands back to the bearing once its margin
# is this far below zero: the default smooth release's half-width (model.layout.Sharpness)
LATCH_BAND_RAD = Sharpness().finger_width_rad


def start_position_m(fp: dict, prm: dict):
    """Bearing position at the hit: the starting finger ``START_MARGIN_RAD`` before its
    release (eq 7 = eq 8 less the margin), so that it is "released as soon as the cannon
    moves" [seed]."""
    onehot = prm["setup.clutch.start_onehot"]
    L_e = ca.dot(onehot, fp["L_e_m"])
    th_r = ca.dot(onehot, fp["theta_r_rad"])
    return L_e * ca.sin(th_r - START_MARGIN_RAD)


def _slices(p: ca.SX, lay: Layout) -> dict:
    out = {}
    for name, sl in lay.offsets().items():
        out[name] = p[sl] if sl.stop - sl.start > 1 else p[sl.start]
    return out


def _physics(x, prm, t, struct, ops, latch=None, timer_flags=None):
    """Shared equations. Returns (xdot, outputs dict, energy-rate dict)."""
    n = struct["n_fingers"]
    w_e, w_c, tw_s, w_w, tw_t, w_t, v, _dist, v_out, work, wear, p_sens, z_r, zd_r = (
        x[i] for i in range(14))
    kernel = [x[14 + k] for k in range(N_KERNEL)]
    kappa = x[14 + N_KERNEL]
    fp = {k: prm[f"car.clutch.finger.{k}"] for k in FINGER_KEYS}
    if n == 1:
        fp = {k: ca.SX(v_) for k, v_ in fp.items()}
    added = prm["setup.fingers.added_mass_kg"]

    # cannon and bearing (eqs 16, 17), start position from the starting finger
    x_c0 = start_position_m(fp, prm)
    x_c = cannon.bearing_position_m(v_out, x_c0, prm["car.cannon.chamber_area_m2"])

    # fingers (eqs 1-12): status by sigmoid (smooth) or one-way latch (switched)
    margin = fingers.release_margin_rad(x_c, wear, fp)
    if ops.smooth:
        # half released at the switched model's release point (margin 0), over +- one width:
        # symmetric, so the smooth clamp arrives on average when the switched one does (a
        # one-sided step delays every release by a width: ~30 ms at the first timer's bleed)
        w_f = prm["smooth.finger_width_rad"]
        status = Smooth.step_from_zero(margin + w_f, 2.0 * w_f)
    else:
        status = latch
    clamp_i, cannon_i, _ = fingers.finger_loads(x_c, wear, w_e, fp, added, status)
    clamp_sum = ca.sum1(clamp_i)
    preload = fingers.preload_N(prm)
    if ops.smooth:
        clamp_N = Smooth.relu(clamp_sum - preload, prm["smooth.clamp_width_N"])
    else:
        clamp_N = ca.fmax(clamp_sum - preload, 0.0)
    cannon_force = ca.sum1(cannon_i)

    # cannon pressure and jets (eqs 13-15)
    c = "car.cannon."
    pressure = cannon.pressure_Pa(cannon_force, prm[c + "piston_area_m2"])
    jets = prm["setup.timers.jet_diameter_m"]
    fire = prm["setup.timers.fire_s"]
    if ops.smooth:
        active = Smooth.step(t - fire, prm["smooth.timer_width_s"])
        w_v = prm["smooth.volume_width_m3"]
        fluid_left = Smooth.step(prm[c + "fluid_volume_m3"] - v_out - 2 * w_v, w_v)
    else:
        active = timer_flags
        fluid_left = ca.if_else(v_out < prm[c + "fluid_volume_m3"], 1.0, 0.0)
    q_jet = cannon.jet_flow_m3_s(pressure, jets, prm[c + "discharge_coefficient"],
                                 prm[c + "fluid_density_kg_m3"], ops,
                                 prm["smooth.pressure_width_Pa"] if ops.smooth else None)
    flow = (ca.dot(active, q_jet) if struct["n_timers"] > 1 else active * q_jet) * fluid_left

    # clutch pack (eqs 18-21)
    discs = prm["setup.clutch.discs"]
    surfaces, floaters = 2.0 * discs, discs - 1.0
    slip = w_e - w_c
    t_floater = clutch.floater_temperature_K(work, surfaces, prm)
    t_end = clutch.end_plate_temperature_K(kernel, prm)
    t_clutch = clutch.mean_temperature_K(t_floater, t_end, floaters)
    abs_slip = ops.abs(slip, prm["smooth.slip_abs_width_rad_s"] if ops.smooth else None)
    mu_c = clutch.friction_coefficient(t_clutch, abs_slip, struct, prm, ops)
    radius = clutch.effective_radius_m(prm["car.clutch.r_outer_m"], prm["car.clutch.r_inner_m"],
                                       struct["clutch.radius_model"])
    capacity = clutch.capacity_Nm(surfaces, mu_c, clamp_N, radius)
    t_c = clutch.torque_Nm(capacity, slip, prm, ops)
    heat = t_c * slip  # eq 18 as a rate
    wear_rate = clutch.wear_rate_m_s(heat, t_clutch, struct, prm, ops)
    kernel_dot = clutch.end_plate_kernel_rates(clutch.heat_flux_W_m2(heat, surfaces, prm), kernel)

    # engine and blower
    thr = engine.throttle(t, prm, ops)
    t_e = engine.torque_Nm(w_e, thr, t, prm, struct, ops)
    rho = prm["track.air_density_kg_m3"]
    drive = prm["setup.engine.blower_drive_ratio"]
    boost = engine.boost_Pa(w_e, thr, prm["track.air_pressure_Pa"], drive, prm)

    # driveline shafts
    d = "car.driveline."
    ratio = prm["setup.driveline.rear_gear_ratio"]
    eta = prm[d + "final_drive_efficiency"]
    t_s = shafts.driveshaft_torque_Nm(tw_s, w_c, w_w, ratio, prm[d + "driveshaft_stiffness_Nm_rad"],
                                      prm[d + "driveshaft_damping_Nm_s_rad"])
    ty = "car.tyre."
    t_side = shafts.sidewall_torque_Nm(tw_t, w_w, w_t, prm[ty + "sidewall_stiffness_Nm_rad"],
                                       prm[ty + "sidewall_damping_Nm_s_rad"])

    # chassis, aero, loads, tyre
    veh = "car.vehicle."
    mass = chassis.mass_kg(t, prm, ops)
    mdot = ca.jacobian(mass, t) if isinstance(t, ca.SX) else 0.0
    weight = mass * chassis.G_M_S2
    a = "car.aero."
    a_m, wb, h = prm[veh + "cg_to_front_m"], prm[veh + "wheelbase_m"], prm[veh + "cg_height_m"]
    f_down = chassis.downforce_N(v, rho, prm[a + "wing_plan_area_m2"], struct, prm, ops)
    f_drag = chassis.drag_N(v, rho, prm[a + "drag_coefficient"], prm[a + "frontal_area_m2"])
    k_z = 2.0 * prm[ty + "vertical_stiffness_N_m"]
    c_z = 2.0 * prm[ty + "vertical_damping_N_s_m"]
    w_rear = chassis.tyre_load_N(z_r, zd_r, k_z, c_z)  # dynamic, both tyres
    squat = tyre.squat_m(tw_t, prm[ty + "squat_m_per_rad"])
    r_static = prm[ty + "static_radius_m"]
    w_static = prm[veh + "mass_kg"] * chassis.G_M_S2 * a_m / wb
    floor = prm[ty + "slip_speed_floor_m_s"]
    growth = tyre.growth_m(w_t, r_static, prm[ty + "growth_mass_kg"], 0.5 * (w_rear - w_static),
                           prm[ty + "radial_stiffness_N_m"])
    r_roll = tyre.rolling_radius_m(r_static, growth, squat)
    w_v = prm["smooth.speed_width_m_s"] if ops.smooth else None
    s_ratio = tyre.slip_ratio(w_t * r_roll, v, floor, ops, w_v)  # the wheel's
    kappa_dot = tyre.slip_rate_per_s(kappa, w_t * r_roll, v, prm[ty + "relaxation_length_m"],
                                     floor, ops, w_v)
    mu_t = prm["track.grip_factor"] * tyre.pacejka(
        kappa, prm[ty + "pacejka_B"], prm[ty + "pacejka_C"], prm[ty + "pacejka_D"],
        prm[ty + "pacejka_E"])
    f_x = mu_t * w_rear
    f_roll = tyre.rolling_drag_N(weight, v, prm[ty + "rolling_A"], prm[ty + "rolling_B_s_m"],
                                 floor, ops, w_v)
    w_qs = chassis.quasi_static_rear_load_N(weight, a_m, wb, h, f_down, f_x)
    m_pitch = chassis.pitch_mass_kg(mass, prm[veh + "pitch_inertia_kgm2"], a_m, wb)

    # dynamics
    j_e = prm["car.engine.inertia_kgm2"]
    j_c = prm[d + "clutch_output_inertia_kgm2"]
    j_w = prm[d + "axle_inertia_kgm2"]
    j_t = prm[ty + "tread_inertia_kgm2"]
    accel = (f_x - f_drag - f_roll) / mass
    tau = prm[c + "sensor_lag_s"]
    xdot = ca.vertcat(
        (t_e - t_c) / j_e,
        (t_c - t_s) / j_c,
        w_c - ratio * w_w,
        (eta * ratio * t_s - t_side) / j_w,
        w_w - w_t,
        (t_side - f_x * r_roll) / j_t,
        accel,
        v,
        flow,
        heat,
        wear_rate,
        (pressure - p_sens) / tau,
        zd_r,
        (w_qs - w_rear) / m_pitch,
        *kernel_dot,
        kappa_dot,
    )
    damping = (prm[d + "driveshaft_damping_Nm_s_rad"] * (w_c - ratio * w_w) ** 2
               + prm[ty + "sidewall_damping_Nm_s_rad"] * (w_w - w_t) ** 2 + c_z * zd_r**2)
    energy = {
        "engine_work_J": t_e * w_e,
        "tyre_slip_loss_J": f_x * (w_t * r_roll - v),
        "aero_work_J": f_drag * v,
        "rolling_work_J": f_roll * v,
        "damping_loss_J": damping,
        "final_drive_loss_J": (1.0 - eta) * ratio * t_s * w_w,
        "fuel_kinetic_J": -0.5 * mdot * v**2,
        # the eq-24 loads (weight, load transfer, wing) drive the pitch: an input, with the
        # sign of a loss; the pitch is driven by the longitudinal run, not fed back into it
        "pitch_loads_work_J": -w_qs * zd_r - 0.5 * (
            ca.jacobian(m_pitch, t) if isinstance(t, ca.SX) else 0.0) * zd_r**2,
    }
    kinetic = 0.5 * (j_e * w_e**2 + j_c * w_c**2 + j_w * w_w**2 + j_t * w_t**2 + mass * v**2
                     + m_pitch * zd_r**2)
    spring = 0.5 * (prm[d + "driveshaft_stiffness_Nm_rad"] * tw_s**2
                    + prm[ty + "sidewall_stiffness_Nm_rad"] * tw_t**2 + k_z * z_r**2)
    out = {
        "engine_speed_rad_s": w_e,
        "driveshaft_speed_rad_s": w_c,
        "axle_speed_rad_s": w_w,
        "wheel_speed_m_s": w_t * r_roll,
        "vehicle_speed_m_s": v,
        "distance_m": x[7],
        "accel_m_s2": accel,
        "cannon_pressure_Pa": p_sens,
        "cannon_pressure_true_Pa": pressure,
        "throttle": thr,
        "engine_torque_Nm": t_e,
        "boost_Pa": boost,
        "air_factor": engine.air_factor(w_e, rho, drive, prm),
        "clutch_torque_Nm": t_c,
        "clamp_load_N": clamp_N,
        "clutch_slip": slip / ca.fmax(w_e, 1.0),  # an output only: not in the dynamics
        "clutch_temp_K": t_clutch,
        "floater_temp_K": t_floater,
        "end_plate_temp_K": t_end,
        "clutch_mu": mu_c,
        "clutch_heat_J": work,
        "wear_m": wear,
        "bearing_position_m": x_c,
        "fingers_free": ca.sum1(status),
        "tyre_slip": kappa,
        "wheel_slip": s_ratio,
        "tyre_mu": mu_t,
        "drive_force_N": f_x,
        "rear_load_N": w_rear,
        "rear_load_eq24_N": w_qs,
        "rear_tyre_deflection_m": z_r,
        "downforce_N": f_down,
        "drag_N": f_drag,
        "rolling_radius_m": r_roll,
        "squat_m": squat,
        "growth_m": growth,
        "mass_kg": mass,
        "driveshaft_torque_Nm": t_s,
        "kinetic_J": kinetic,
        "spring_J": spring,
    }
    return xdot, out, energy, margin


@lru_cache(maxsize=16)
def _build_cached(struct_key: tuple, names: tuple, sizes: tuple, formulation: str) -> TopFuel:
    struct = {k: (list(v) if isinstance(v, tuple) else v) for k, v in struct_key}
    lay = Layout(list(names), list(sizes), struct)
    ops = Smooth if formulation == "smooth" else Exact
    x = ca.SX.sym("x", len(STATES))
    p = ca.SX.sym("p", lay.size)
    t = ca.SX.sym("t")
    prm = _slices(p, lay)
    n, nt = struct["n_fingers"], struct["n_timers"]
    args, names_in = [x, p, t], ["x", "p", "t"]
    latch = flags = None
    if formulation == "switched":
        u = ca.SX.sym("u", n + nt)
        latch, flags = u[:n], u[n:]
        args.append(u)
        names_in.append("u")
    xdot, out, energy, margin = _physics(x, prm, t, struct, ops, latch, flags)
    outputs = tuple(out)
    opts = {}
    f = ca.Function("f", args, [xdot], names_in, ["xdot"], opts)
    y = ca.Function("y", args, [ca.vertcat(*out.values())], names_in, ["y"], opts)
    q = ca.Function("q", args, [ca.vertcat(*energy.values())], names_in, ["qdot"], opts)
    margin_f = ca.Function("margin", [x, p], [margin], ["x", "p"], ["margin"])
    # initial state: engine at launch speed, everything else at rest, the sensor settled, the
    # rear tyres deflected under the static rear weight
    x_init = ca.vertcat(prm["setup.engine.launch_rad_s"], ca.SX.zeros(len(STATES) - 1))
    v_ = "car.vehicle."
    x_init[12] = (prm[v_ + "mass_kg"] * chassis.G_M_S2 * prm[v_ + "cg_to_front_m"]
                  / prm[v_ + "wheelbase_m"] / (2.0 * prm["car.tyre.vertical_stiffness_N_m"]))
    k_p = outputs.index("cannon_pressure_true_Pa")
    if formulation == "switched":
        x_rel = fingers.release_position_m(prm["car.clutch.finger.L_e_m"],
                                           prm["car.clutch.finger.theta_r_rad"])
        x_c0 = start_position_m({k: prm[f"car.clutch.finger.{k}"] for k in FINGER_KEYS}, prm)
        latch0 = ca.if_else(x_rel < x_c0 - 1e-12, 1.0, 0.0)
        p0 = y(x_init, p, 0.0, ca.vertcat(latch0, ca.SX.zeros(nt)))[k_p]
    else:
        p0 = y(x_init, p, 0.0)[k_p]
    x_init[11] = p0
    x0 = ca.Function("x0", [p], [x_init], ["p"], ["x0"])
    return TopFuel(formulation, names, f, y, q, x0, margin_f, outputs, n, nt)


def build(lay: Layout, formulation: str = "smooth") -> TopFuel:
    """The model functions for a layout (cached on structure and formulation)."""
    if formulation not in ("smooth", "switched"):
        raise ValueError(f"formulation must be 'smooth' or 'switched', not {formulation!r}")
    return _build_cached(lay.struct_key(), tuple(lay.names), tuple(lay.sizes), formulation)


def initial_latch(lay: Layout, p: np.ndarray) -> np.ndarray:
    """Fingers free at the hit: those released before the starting finger (switched)."""
    off = lay.offsets()
    L_e = p[off["car.clutch.finger.L_e_m"]]
    th_r = p[off["car.clutch.finger.theta_r_rad"]]
    onehot = p[off["setup.clutch.start_onehot"]]
    x_rel = L_e * np.sin(th_r)
    x_c0 = float(np.dot(onehot, L_e) * np.sin(np.dot(onehot, th_r) - START_MARGIN_RAD))
    return (x_rel < x_c0 - 1e-12).astype(float)
