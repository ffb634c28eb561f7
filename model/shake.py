"""Shake margin of the dragster: the least damping ratio of the low-frequency tyre-shake
modes of the slipping-phase linearisation.

Tyre shake is a low-frequency oscillation of tyre, chassis and driveline just off the line
(facts.md; a shaking car's rear shock trace turns into a sine wave, dragracingonline.com,
"Tire-shake Correction"). Along a simulated run of the smooth Top Fuel model, while the clutch
slips, the model is linearised about the run's state (``model.linear``): A = df/dx restricted
to the vibrating states (engine, pack, axle and tread speeds, driveshaft and sidewall twists,
vehicle speed, and the chassis pitch on the rear tyres: their deflection and its rate).
Distance, bled volume, friction work, wear, the end plates' heat and the pressure-sensor lag
are held. Only complex pairs below ``SHAKE_BAND_HZ`` count: the chassis bounce on the soft
slicks (a few Hz) and the tyre wrap-up of axle and tread on the sidewalls (~25 Hz); the
driveline's shaft modes (100+ Hz) are not tyre shake.

What moves the margin [ours]: the bounce loads the tyre (F_x = mu F_z), and the drive force
pitches the chassis back onto the tyre (eq 24's F_x h / L). On the rising side of the tyre's
force-slip curve the slip absorbs a load change at once (the force follows the sidewall's
torque, not the load); near the peak the slip slope dmu/ds falls, the slip takes as long to
settle as a bounce period, and the force then lags the load: negative damping of the bounce,
growing with mu h / L. Past the peak dmu/ds < 0: the same negative-slope instability as
Centea's clutch judder (seed 001, appendix A, eq 5), here between tread and track. An
aggressive clutch drives the tyre towards its peak and the margin falls.

``shake_margin(ps)`` runs the simulation; ``shake_margin_of(sim)`` reuses one (the cost is then
one batched Jacobian and a batch of 7 x 7 eigenvalue problems, a few milliseconds).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from . import hoist, jit_cache
from .buffered import Buffered
from .simulate import Simulation, simulate
from .topfuel import STATES
from .topfuel import build as build_model

VIBRATING = (0, 1, 2, 3, 4, 5, 6, 12, 13, 19)  # engine .. vehicle speed, pitch, patch slip
SHAKE_BAND_HZ = 40.0  # modes above this are the driveline's shaft modes, not tyre shake
SLIPPING_MIN = 0.01  # clutch slip (fraction of engine speed) above which the clutch slips
SKIP_S = 0.05  # the first instants of the hit (everything at rest) are left out
MOVING_FLOORS = 3.0  # ... and the instants below 3 slip-speed floors: there the floor, a
# regularisation of the slip at standstill, not the tyre, would set the patch's damping


@dataclass
class ShakeMargin:
    margin: float  # least damping ratio of the shake-band modes while slipping
    time_s: float  # when it occurs
    frequency_hz: float  # natural frequency of that mode
    times_s: np.ndarray  # the instants examined
    least_damping: np.ndarray  # least damping ratio at each instant
    frequencies_hz: np.ndarray  # its natural frequency at each instant


def states_of(sim: Simulation) -> np.ndarray:
    """The states along the run (one column per sample), as the simulator kept them."""
    if sim.states is None:
        raise ValueError("this simulation kept no states")
    return np.asarray(sim.states, dtype=float)


@lru_cache(maxsize=4)
def _point_jacobian(f: ca.Function) -> tuple[ca.Function, ca.Function]:
    """df/dx restricted to the vibrating states at one instant, as a function of
    (x, lift(p), t), and ``lift`` (its parameter-only part, model/hoist.py); built once per
    model (a sweep's runs differ in their number of slipping instants, and a map built per
    count rebuilt it for 64 of 150 trials, 4 ms each) and compiled once per machine
    (model/jit_cache.py: 250 instants take 0.6 ms against 8 ms interpreted)."""
    x = ca.SX.sym("x", f.size1_in(0))
    p = ca.SX.sym("p", f.size1_in(1))
    t = ca.SX.sym("t")
    keep = list(VIBRATING)
    J = ca.reshape(ca.jacobian(f(x, p, t)[keep], x)[:, keep], -1, 1)
    (J,), pe, pe_of_p = hoist.lift([ca.cse(J)], p)
    jac = ca.Function("shake_jac", [x, pe, t], [J])
    lift = ca.Function("shake_lift", [p], [pe_of_p])
    try:
        return jit_cache.load([jac], tag="shake")[0], lift
    except jit_cache.JitError:  # interpreted, the same numbers, without a warning of its
        return jac, lift  # own: where no compiler works, a compiled run already gave one


@lru_cache(maxsize=8)
def _reduced_jacobian(f: ca.Function, n: int) -> Buffered:
    """The vibrating states' Jacobian mapped over n instants, of (X, lift(p), t)."""
    return Buffered(_point_jacobian(f)[0].map(n, [False, True, False], [False]))


def _least_damping(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per matrix of the batch (k, n, n): least damping ratio of the modes in the shake band
    and its natural frequency."""
    lam = np.linalg.eigvals(A)
    wn = np.abs(lam)
    osc = (lam.imag > 1e-6) & (wn < 2 * np.pi * SHAKE_BAND_HZ)
    zeta = np.where(osc, -lam.real / np.where(wn > 0, wn, 1.0), np.inf)
    j = np.argmin(zeta, axis=1)
    rows = np.arange(len(A))
    return zeta[rows, j], wn[rows, j] / (2 * np.pi)


def shake_margin_of(sim: Simulation, every: int = 1) -> ShakeMargin:
    """The shake margin along an existing smooth simulation."""
    model = build_model(sim.layout, "smooth")
    d = sim.columns
    t = d["time_s"]
    floor = float(sim.params.car["tyre"]["slip_speed_floor_m_s"])
    slipping = ((d["clutch_slip"] > SLIPPING_MIN) & (t > SKIP_S)
                & (d["vehicle_speed_m_s"] > MOVING_FLOORS * floor))
    idx = np.nonzero(slipping)[0][::every]
    if len(idx) == 0:
        return ShakeMargin(float("inf"), float("nan"), float("nan"), t[:0], t[:0], t[:0])
    X = states_of(sim)[:, idx]
    n = len(VIBRATING)
    jac = _reduced_jacobian(model.f, len(idx))
    jac.evaluate(X, _point_jacobian(model.f)[1](sim.p), t[idx])
    J = jac.out(0)
    A = J.T.reshape(len(idx), n, n).transpose(0, 2, 1)  # column-major reshape per instant
    zeta, f_hz = _least_damping(A)
    k = int(np.argmin(zeta))
    return ShakeMargin(float(zeta[k]), float(t[idx][k]), float(f_hz[k]), t[idx], zeta, f_hz)


def shake_margin_detail(ps, sim: Simulation | None = None) -> ShakeMargin:
    """Simulate (smooth) unless a simulation is given, then the margin along it."""
    if sim is None:
        sim = simulate(ps, "smooth")
    return shake_margin_of(sim)


def shake_margin(ps, sim: Simulation | None = None) -> float:
    """Least damping ratio of the shake-band modes of the slipping-phase linearisation along
    the run (design.md, "Setup search": the shake-margin constraint). Lower is closer to tyre
    shake; below zero a mode is self-excited."""
    return shake_margin_detail(ps, sim).margin


def modes_at(sim: Simulation, time_s: float):
    """All oscillatory modes (``model.linear.Modes``) at the sample nearest ``time_s``."""
    from . import linear

    model = build_model(sim.layout, "smooth")
    t = sim.columns["time_s"]
    k = int(np.argmin(np.abs(t - time_s)))
    x = states_of(sim)[:, k]
    return linear.linearise(model.f, x, sim.p, float(t[k]),
                            keep=VIBRATING, state_names=STATES)
