"""The fitting problem: free-parameter groups, priors, channel weights and the collocation NLP.

Free parameters are scaled decision variables ``z``: positive parameters in log space
(``p = p_prior * exp(z)``), timers in linear space (``p = p_prior + 0.1 s * z``). ``z = 0`` is
the car (and setup, track) file, which is also the Gaussian prior mean; a prior standard
deviation is given in ``z`` units. A group can tie several entries of ``p`` to one ``z`` (a
finger group's counterweights, both wear tables). Several runs share the car parameters; setup
and track parameters are per run.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

import model
from tuner.errors import UserError

from .transcription import (
    STATE_SCALE_FLOOR,
    Mesh,
    interval_function,
    output_function,
    simulate_states,
)

RPM = math.pi / 30.0
MPH = 0.44704
G = 9.80665
PSI = 6894.757

# Logger noise (facts.md, "typical residual scales used when fitting drag runs"): 125 engine
# rpm, 80 driveshaft rpm, 1.5 mph, 0.05 g. Cannon pressure: 5 psi, i.e. 0.5 % of a 1000 psi
# transducer on a 10-bit analog channel (1 psi steps) plus mounting noise [ours]; the axle
# speed sensor as the driveshaft one; throttle as a 2 % position signal [ours].
DEFAULT_SIGMA = {
    "engine_speed_rad_s": 125.0 * RPM,
    "driveshaft_speed_rad_s": 80.0 * RPM,
    "axle_speed_rad_s": 80.0 * RPM,
    "wheel_speed_m_s": 1.5 * MPH,
    "vehicle_speed_m_s": 1.5 * MPH,
    "accel_m_s2": 0.05 * G,
    "cannon_pressure_Pa": 5.0 * PSI,
}

TIMER_SCALE_S = 0.1
TIMER_GAP_S = 0.02
# prior sd of a timer in z units (x 0.1 s): the setup sheet's timers are set to 10 ms, but a
# timer whose jet opens off its setting by a pneumatic lag or a typo [ours]: 15 ms
TIMER_PRIOR_SD = 0.15
# prior sd (log) of the counterweights: washers and nuts weighed in grams [facts], but the
# sheet may be a washer off [ours]: 10 %
WEIGHT_PRIOR_SD = 0.1

# prior sd of the hit offset (the true hit's log time against the one the loader found or the
# sidecar gave) in z units (x 0.1 s): the loader's hit is within 2.5 ms of the truth on the
# bundled runs (README, "the hit"), a hand-typed hit_s or a marker may be tens of ms off [ours]
HIT_PRIOR_SD = 0.1
HIT_MAX_Z = 1.0  # at most 100 ms either way

GROUPS = ("finger_weights", "finger_weights_each", "finger_mass", "timers", "clutch_mu", "aero",
          "tyre", "engine_multiplier", "sensor_lag", "wear", "track", "hit")
SCOPE = {"finger_weights": "setup", "finger_weights_each": "setup", "timers": "setup",
         "track": "track", "hit": "setup"}  # the rest: car (shared between runs)


@dataclass
class FreeParam:
    """One scalar decision variable and the entries of ``p`` it sets."""

    name: str
    group: str
    kind: str  # "log" or "lin"
    targets: list[tuple[str, int]]  # (layout name, index inside the slice)
    prior_sd: float  # in z units
    lo: float = -math.log(5.0)
    hi: float = math.log(5.0)
    scope: str = "car"
    run: str | None = None
    unit: str = ""

    @property
    def is_factor(self) -> bool:
        """Reported as a factor on the prior (it sets several entries)."""
        return len(self.targets) > 1

    @property
    def is_hit(self) -> bool:
        """The run's hit offset: no entry of p, a shift of its sample times (the model runs
        at t - offset; ``Problem.model_times``)."""
        return self.group == "hit"

    def value(self, z: float, prior: float) -> float:
        """Physical value (or factor) at ``z`` given the prior value of the first target."""
        if self.is_factor:
            return math.exp(z)
        return prior * math.exp(z) if self.kind == "log" else prior + TIMER_SCALE_S * z

    def stderr(self, z: float, sd_z: float, prior: float) -> float:
        """Delta-method standard error in the unit of ``value``."""
        if self.kind == "lin":
            return TIMER_SCALE_S * sd_z
        return self.value(z, prior) * sd_z


def make_free(groups: list[str], ps: model.ParameterSet, lay: model.Layout,
              run: str | None = None, scopes: tuple[str, ...] = ("car", "setup", "track"),
              prior_scale: float = 1.0) -> list[FreeParam]:
    """Free parameters of the named groups (only those of ``scopes``)."""
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise UserError(f"unknown free group {unknown[0]!r} (groups: {', '.join(GROUPS)})")
    out: list[FreeParam] = []
    tag = f"{run}:" if run else ""
    sizes = dict(zip(lay.names, lay.sizes, strict=True))

    def add(name, group, kind, targets, sd, **kw):
        scope = SCOPE.get(group, "car")
        if scope in scopes:
            r = run if scope != "car" else None
            label = f"{tag}{name}" if scope != "car" else name
            out.append(FreeParam(label, group, kind, targets, sd * prior_scale, scope=scope,
                                 run=r, **kw))

    for g in groups:
        if g == "finger_weights":
            fing = ps.car["clutch"]["finger"]
            for grp in ("primary", "secondary"):
                t = [("setup.fingers.added_mass_kg", i) for i, f in enumerate(fing)
                     if f["group"] == grp]
                if t:
                    add(f"finger_weights.{grp}", g, "log", t, WEIGHT_PRIOR_SD, unit="x")
        elif g == "finger_mass":  # the levers themselves: car hardware, shared between runs
            fing = ps.car["clutch"]["finger"]
            for grp in ("primary", "secondary"):
                t = [("car.clutch.finger.base_mass_kg", i) for i, f in enumerate(fing)
                     if f["group"] == grp]
                if t:
                    add(f"finger_mass.{grp}", g, "log", t, 0.2, unit="x")
        elif g == "finger_weights_each":
            for i in range(ps.n_fingers):
                add(f"setup.fingers.added_mass_kg[{i + 1}]", g, "log",
                    [("setup.fingers.added_mass_kg", i)], WEIGHT_PRIOR_SD, unit="kg")
        elif g == "timers":
            for i in range(ps.n_timers):
                add(f"setup.timers.fire_s[{i + 1}]", g, "lin", [("setup.timers.fire_s", i)],
                    TIMER_PRIOR_SD, lo=-20.0, hi=20.0, unit="s")
        elif g == "clutch_mu":
            nt = len(lay.struct["clutch.mu.temp_K"])
            nv = len(lay.struct["clutch.mu.slip_rad_s"])
            for i in range(nt):
                for j in range(nv):
                    add(f"car.clutch.mu.value[{i + 1},{j + 1}]", g, "log",
                        [("car.clutch.mu.value", i * nv + j)], 0.25, lo=-math.log(4.0),
                        hi=math.log(4.0))
        elif g == "aero":
            add("car.aero.drag_coefficient", g, "log", [("car.aero.drag_coefficient", 0)], 0.3)
            for i in range(sizes["car.aero.downforce.coefficient"]):
                add(f"car.aero.downforce.coefficient[{i + 1}]", g, "log",
                    [("car.aero.downforce.coefficient", i)], 0.3)
        elif g == "tyre":
            for k in ("pacejka_B", "pacejka_C", "pacejka_D"):
                add(f"car.tyre.{k}", g, "log", [(f"car.tyre.{k}", 0)], 0.2,
                    lo=-math.log(2.0), hi=math.log(2.0))
        elif g == "engine_multiplier":
            for i in range(sizes["car.engine.multiplier.factor"]):
                add(f"car.engine.multiplier.factor[{i + 1}]", g, "log",
                    [("car.engine.multiplier.factor", i)], 0.1, lo=-math.log(2.0),
                    hi=math.log(2.0))
        elif g == "sensor_lag":
            add("car.cannon.sensor_lag_s", g, "log", [("car.cannon.sensor_lag_s", 0)], 1.0,
                lo=-math.log(20.0), hi=math.log(20.0), unit="s")
        elif g == "wear":
            n = sizes["car.clutch.wear.disc_m_per_J"]
            t = [("car.clutch.wear.disc_m_per_J", i) for i in range(n)]
            t += [("car.clutch.wear.floater_m_per_J", i) for i in range(n)]
            add("wear.level", g, "log", t, 1.0, lo=-math.log(50.0), hi=math.log(50.0),
                unit="x")
        elif g == "hit":
            add("hit_offset_s", g, "lin", [], HIT_PRIOR_SD, lo=-HIT_MAX_Z, hi=HIT_MAX_Z,
                unit="s")
        elif g == "track":
            add("track.grip_factor", g, "log", [("track.grip_factor", 0)], 0.1,
                lo=-math.log(2.0), hi=math.log(2.0))
            add("track.air_density_kg_m3", g, "log", [("track.air_density_kg_m3", 0)], 0.03,
                lo=-math.log(1.3), hi=math.log(1.3), unit="kg/m3")
    return out


# Of a friction-table node's prior sd, this share is the table's common level: the nodes are
# known to +-25 % each, and so is the clutch's overall level (disc material, conditioning, the
# day), which independent nodes would pin to 25 % / 5 over 25 nodes. With that, the campaign's
# priors 16-19 % off in level left the fitted table 2 standard errors short of the truth in
# 9-15 of 25 nodes (camp04, camp07) [ours]
MU_LEVEL_SHARE = 0.8


def prior_rows(free: list[FreeParam]) -> np.ndarray:
    """The priors as residual rows W z (W' W their precision): 1 / sd, except the friction
    table's nodes, whose prior covariance is sd^2 ((1 - s^2) I + s^2 1 1') with s =
    ``MU_LEVEL_SHARE``: a common level and a shape, each node's sd unchanged."""
    W = np.diag([1.0 / f.prior_sd for f in free])
    idx = [k for k, f in enumerate(free) if f.group == "clutch_mu"]
    n = len(idx)
    if n > 1:
        sd = free[idx[0]].prior_sd
        s_level, s_node = MU_LEVEL_SHARE * sd, math.sqrt(1.0 - MU_LEVEL_SHARE**2) * sd
        a = s_level**2 / (s_node**2 + n * s_level**2)
        c = (1.0 - math.sqrt(1.0 - n * a)) / n  # (I - c 11')^2 = I - a 11'
        W[np.ix_(idx, idx)] = (np.eye(n) - c) / s_node
    return W


def smoothness_rows(free: list[FreeParam], sd_z: float = 0.05) -> sp.csr_matrix:
    """Second differences (divided by ``sd_z``) of z over the table-valued groups: the clutch
    friction table along both axes, the downforce table over speed."""
    pos = {f.name: k for k, f in enumerate(free)}
    rows = []

    def d2(names):
        for a, b, c in zip(names, names[1:], names[2:], strict=False):
            if a in pos and b in pos and c in pos:
                r = np.zeros(len(free))
                r[pos[a]], r[pos[b]], r[pos[c]] = 1.0, -2.0, 1.0
                rows.append(r / sd_z)

    mu = [f.name for f in free if f.group == "clutch_mu"]
    if mu:
        idx = [tuple(int(s) for s in n.split("[")[1].rstrip("]").split(",")) for n in mu]
        nt, nv = max(i for i, _ in idx), max(j for _, j in idx)
        for i in range(1, nt + 1):
            d2([f"car.clutch.mu.value[{i},{j}]" for j in range(1, nv + 1)])
        for j in range(1, nv + 1):
            d2([f"car.clutch.mu.value[{i},{j}]" for i in range(1, nt + 1)])
    d2([f"car.aero.downforce.coefficient[{i}]" for i in range(1, 20)])
    d2([f"car.engine.multiplier.factor[{i}]" for i in range(1, 100)])
    if not rows:
        return sp.csr_matrix((0, len(free)))
    return sp.csr_matrix(np.array(rows))


@dataclass
class RunData:
    """One run's measured samples inside the window, as the NLP sees them."""

    name: str
    ps: model.ParameterSet
    t_s: np.ndarray  # sample times (any channel valid)
    channels: list[str]
    y: np.ndarray  # (n_channels, n_samples), NaN where no sample
    sigma: np.ndarray  # per channel, SI
    window: tuple[float, float]

    @property
    def n_obs(self) -> int:
        return int(np.isfinite(self.y).sum())


def run_data(run, ps: model.ParameterSet, window: tuple[float, float] | None = None,
             sigma: dict[str, float] | None = None, channels: list[str] | None = None,
             max_rate_hz: float | None = None) -> RunData:
    """Measured channels of ``run`` (an object with ``data``, ``window``, ``name``) in a window.

    ``max_rate_hz`` thins each channel to at most one sample in each 1 / max_rate_hz s (its
    first), which keeps small test fits fast."""
    df = run.data
    if "time_s" not in df:
        raise UserError(f"run {run.name}: no time_s column")
    sig = {**DEFAULT_SIGMA, **(sigma or {})}
    t_all = df["time_s"].to_numpy(float)
    if not np.all(np.diff(t_all) > 0):
        raise UserError(f"run {run.name}: time_s is not strictly increasing")
    lo, hi = window if window is not None else run.window
    if not (lo < hi):
        raise UserError(f"window {lo:g},{hi:g} s is empty")
    if lo < t_all[0] - 1e-9 or hi > t_all[-1] + 1e-9 or lo < 0.0:
        raise UserError(f"window {lo:g},{hi:g} s is outside the data of run {run.name} "
                        f"({t_all[0]:g} to {t_all[-1]:g} s)")
    chans = [c for c in (channels or list(sig)) if c in df.columns and c in sig]
    keep = (t_all >= lo - 1e-9) & (t_all <= hi + 1e-9)
    cols = {c: np.where(keep, df[c].to_numpy(float), np.nan) for c in chans}
    # each channel thinned on its own: its first sample in each 1 / max_rate_hz s bin from
    # t = 0, so at most that rate whatever the channel's rate, phase or clock drift, and
    # channels on one clock share their stamps (a stride over the union's rows missed a
    # slower channel whenever the window began on a row without it)
    if max_rate_hz:
        for c, col in cols.items():
            idx = np.flatnonzero(np.isfinite(col))
            b = np.floor(t_all[idx] * max_rate_hz + 1e-6)
            idx = idx[np.r_[True, b[1:] != b[:-1]]] if idx.size else idx
            thin = np.full_like(col, np.nan)
            thin[idx] = col[idx]
            cols[c] = thin
    chans = [c for c in chans if np.isfinite(cols[c]).sum() >= 3]
    if not chans:
        raise UserError(f"run {run.name}: no measured channel the model can fit in the window "
                        f"(known: {', '.join(sig)})")
    y = np.vstack([cols[c] for c in chans])
    any_valid = np.isfinite(y).any(axis=0)
    t = t_all[any_valid]
    return RunData(run.name, ps, t, chans, y[:, any_valid], np.array([sig[c] for c in chans]),
                   (float(lo), float(hi)))


@dataclass
class RunNLP:
    """One run's part of the NLP."""

    data: RunData
    lay: model.Layout
    m: model.TopFuel
    mesh: Mesh
    p_base: np.ndarray
    M_lin: sp.csr_matrix
    M_log: sp.csr_matrix
    smooth_idx: np.ndarray
    x_scale: np.ndarray
    X_guess: np.ndarray  # scaled, nx x n_points
    w_slice: slice = field(default_factory=lambda: slice(0, 0))
    obs_idx: np.ndarray = field(default=None, repr=False)
    ymeas: np.ndarray = field(default=None, repr=False)
    sig_vec: np.ndarray = field(default=None, repr=False)
    colloc: ca.Function | None = field(default=None, repr=False)  # one interval's defects
    g_colloc: int = 0  # first row of this run's collocation equations in g
    g_init: int = 0  # first row of its initial-state equations
    yfun: ca.Function | None = field(default=None, repr=False)  # fitted outputs at a state
    W: sp.csc_matrix | None = field(default=None, repr=False)  # sample interpolation
    r_start: int = 0  # first row of its data residuals in R
    hit_k: int | None = None  # its hit offset's entry in z (the hit group free)

    @property
    def data_rows(self) -> slice:
        """Its data residual rows in R."""
        return slice(self.r_start, self.r_start + len(self.obs_idx))


@dataclass
class Problem:
    """Everything needed to solve, re-solve (homotopy) and analyse one fit."""

    free: list[FreeParam]
    runs: list[RunNLP]
    smooth_rows: sp.csr_matrix
    nlp: dict
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    w0: np.ndarray
    n_z: int
    residual_fn: ca.Function  # w, sharp -> R (all residuals)
    n_data: int
    g_eq: np.ndarray  # which g rows are equalities (for covariance)
    extras: dict = field(default_factory=dict)
    prior_W: np.ndarray | None = None  # the prior rows W z (prior_rows)

    def prior_matrix(self) -> np.ndarray:
        return self.prior_W if self.prior_W is not None else prior_rows(self.free)

    def p_of(self, z: np.ndarray, r: int, sharp: np.ndarray | None = None) -> np.ndarray:
        """Numeric full p of run ``r`` at free values ``z``."""
        rn = self.runs[r]
        p = rn.p_base + rn.M_lin @ z + rn.M_log @ (np.exp(z) - 1.0)
        if sharp is not None:
            p = p.copy()
            p[rn.smooth_idx] = sharp
        return p

    def hit_offset_s(self, z: np.ndarray, r: int) -> float:
        """Run ``r``'s hit offset at ``z``: where the true hit lies on its time axis (0 when
        the hit group is not free)."""
        k = self.runs[r].hit_k
        return 0.0 if k is None else TIMER_SCALE_S * float(z[k])

    def model_times(self, z: np.ndarray, r: int) -> np.ndarray:
        """Run ``r``'s sample times on the model's clock (from the true hit): t - offset,
        samples before the hit at the hit (the car at rest)."""
        t = self.runs[r].data.t_s
        k = self.runs[r].hit_k
        return t if k is None else np.maximum(t - self.hit_offset_s(z, r), 0.0)

    def channel_residuals(self, R: np.ndarray
                          ) -> Iterator[tuple[RunData, int, np.ndarray, np.ndarray]]:
        """Per run and channel of the residual rows ``R`` (data rows first, in sigmas):
        (the run's data, the channel's index, its residuals, their sample times)."""
        for rn in self.runs:
            d = rn.data
            nch = len(d.channels)
            r = R[rn.data_rows]
            t = d.t_s[rn.obs_idx // nch]
            ch = rn.obs_idx % nch
            for k in range(nch):
                m = ch == k
                yield d, k, r[m], t[m]

    def prior_values(self) -> np.ndarray:
        """The prior (file) value of each free parameter's first target (0 for a hit
        offset: the hit as found)."""
        out = []
        for f in self.free:
            r = 0 if f.run is None else [rn.data.name for rn in self.runs].index(f.run)
            rn = self.runs[r]
            if not f.targets:
                out.append(0.0)
                continue
            name, i = f.targets[0]
            out.append(rn.p_base[rn.lay.offsets()[name]][i])
        return np.array(out)


def _map_matrices(free: list[FreeParam], lay: model.Layout, p: np.ndarray, run: str):
    off = lay.offsets()
    n_p, n_z = len(p), len(free)
    lin = sp.lil_matrix((n_p, n_z))
    log = sp.lil_matrix((n_p, n_z))
    for k, f in enumerate(free):
        if f.run is not None and f.run != run:
            continue
        for name, i in f.targets:
            j = off[name].start + i
            if f.kind == "log":
                log[j, k] = p[j]
            else:
                lin[j, k] = TIMER_SCALE_S
    return lin.tocsr(), log.tocsr()


# measured channel -> state it initialises (data_guess)
_STATE_OF = {"engine_speed_rad_s": 0, "driveshaft_speed_rad_s": 1, "axle_speed_rad_s": 3,
             "vehicle_speed_m_s": 6, "cannon_pressure_Pa": 11}


def data_guess(d: RunData, t_s: np.ndarray, xs: np.ndarray, p: np.ndarray,
               lay: model.Layout) -> np.ndarray:
    """States at ``t_s`` from the forward simulation ``xs`` with the measured ones replaced
    by the (interpolated) data: speeds, the cannon-pressure sensor, the tread speed from the
    wheel speed, the distance from the vehicle speed. Collocation need not start from a
    trajectory of the model, so when the prior car simulates a different run (smoke where
    the log hooks up) this guess sits much closer to the optimum."""
    out = xs.copy()
    off = lay.offsets()

    def series(c):
        if c not in d.channels:
            return None
        y = d.y[d.channels.index(c)]
        ok = np.isfinite(y)
        if ok.sum() < 2:
            return None
        return d.t_s[ok], y[ok]

    inside = (t_s >= d.t_s[0]) & (t_s <= d.t_s[-1])
    for c, k in _STATE_OF.items():
        sr = series(c)
        if sr is not None:
            out[k, inside] = np.interp(t_s[inside], *sr)
    if "axle_speed_rad_s" not in d.channels and "driveshaft_speed_rad_s" in d.channels:
        ratio = p[off["setup.driveline.rear_gear_ratio"]][0]
        out[3, inside] = out[1, inside] / ratio
    sr = series("wheel_speed_m_s")
    if sr is not None:
        r = p[off["car.tyre.static_radius_m"]][0]
        out[5, inside] = np.interp(t_s[inside], *sr) / r
    sr = series("vehicle_speed_m_s")
    if sr is not None:
        v = np.interp(t_s, *sr)
        v[~inside] = xs[6, ~inside]
        dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t_s))])
        out[7] = xs[7, 0] + dist
    return out


def sharpness_vector(sh: model.Sharpness) -> np.ndarray:
    from dataclasses import fields
    return np.array([getattr(sh, f.name) for f in fields(sh)])


def build(datas: list[RunData], groups: list[str], *, intervals_per_s: float = 50.0,
          degree: int = 3, hessian: str = "gauss-newton", smooth_sd: float = 0.02,
          prior_scale: float = 1.0, ipopt: dict | None = None,
          start_refine_s: float = 0.1) -> Problem:
    """Assemble the collocation NLP of one or several runs (shared car parameters)."""
    if not datas:
        raise UserError("no runs to fit")
    names = [d.name for d in datas]
    if len(set(names)) != len(names):
        raise UserError("two runs share a name; give each run its own name")
    multi = len(datas) > 1
    # free parameters: the car ones once, the setup and track ones per run
    lay0, _ = model.build_layout(datas[0].ps)
    free = make_free(groups, datas[0].ps, lay0, scopes=("car",), prior_scale=prior_scale)
    for d in datas:
        lay_d, _ = model.build_layout(d.ps)
        free += make_free(groups, d.ps, lay_d, run=d.name if multi else None,
                          scopes=("setup", "track"), prior_scale=prior_scale)
    if multi:
        for f in free:
            if f.scope != "car":
                f.run = f.run or f.name.split(":")[0]
    else:
        for f in free:
            if f.scope != "car":
                f.run = datas[0].name
    if not free:
        raise UserError("no free parameters: name at least one group with --free")
    n_z = len(free)
    z = ca.MX.sym("z", n_z)
    n_sharp = len(sharpness_vector(model.Sharpness()))
    sharp = ca.MX.sym("sharp", n_sharp)
    w_parts, w0_parts, lbw_parts, ubw_parts = [z], [np.zeros(n_z)], [], []
    w0_data_parts = [np.zeros(n_z)]
    lbw_parts.append(np.array([f.lo for f in free]))
    ubw_parts.append(np.array([f.hi for f in free]))
    g_parts, lbg, ubg, eq = [], [], [], []
    g_kinds: list[int | None] = []  # per g part: a run index (collocation) or None
    R_parts = []
    runs: list[RunNLP] = []
    offset = n_z
    ez = ca.exp(z) - 1.0
    for d in datas:
        lay, p = model.build_layout(d.ps)
        m = model.build_model(lay, "smooth")
        off = lay.offsets()
        smooth_idx = np.array([off[n].start for n in lay.names if n.startswith("smooth.")])
        if len(smooth_idx) != n_sharp:
            raise UserError("the model's smooth widths do not match model.Sharpness")
        t_end = d.window[1]
        mesh = Mesh(0.0, t_end, max(2, int(math.ceil(intervals_per_s * t_end))), degree,
                    start_s=start_refine_s)
        M_lin, M_log = _map_matrices(free, lay, p, d.name)
        p_base = p.copy()
        base_dm = p_base.copy()
        base_dm[smooth_idx] = 0.0
        S_s = sp.csr_matrix((np.ones(len(smooth_idx)), (smooth_idx, np.arange(len(smooth_idx)))),
                            shape=(len(p), len(smooth_idx)))
        p_mx = (ca.DM(base_dm) + ca.mtimes(ca.DM(M_lin), z) + ca.mtimes(ca.DM(M_log), ez)
                + ca.mtimes(ca.DM(S_s), sharp))
        # guess: forward simulation with the prior
        tt = mesh.times_s()
        xs = simulate_states(m, p_base, tt)
        x_scale = np.maximum(np.abs(xs).max(axis=1), STATE_SCALE_FLOOR)
        Xg = xs / x_scale[:, None]
        Xd = data_guess(d, tt, xs, p_base, lay) / x_scale[:, None]
        w0_data_parts.append(Xd.ravel(order="F"))
        nx, npts = m.nx, mesh.n_points
        X = ca.MX.sym(f"X_{d.name}", nx, npts)
        w_parts.append(ca.vec(X))
        w0_parts.append(Xg.ravel(order="F"))
        lbw_parts.append(np.full(nx * npts, -np.inf))
        ubw_parts.append(np.full(nx * npts, np.inf))
        sl = slice(offset, offset + nx * npts)
        offset += nx * npts
        # collocation equations, mapped over the intervals
        F = interval_function(m, len(p), mesh, x_scale)
        cols = mesh.interval_columns()
        Xblk = X[:, cols.ravel().tolist()]
        tk = ca.DM(mesh.edges[:-1]).T
        res = F.map(mesh.intervals, "serial")(Xblk, p_mx, tk, ca.DM(mesh.h_s).T)
        g_colloc = sum(int(gp.shape[0]) for gp in g_parts)
        g_parts.append(ca.vec(res))
        g_kinds.append(len(runs))  # collocation block of the run about to be appended
        n_c = nx * mesh.degree * mesh.intervals
        lbg.append(np.zeros(n_c))
        ubg.append(np.zeros(n_c))
        eq.append(np.ones(n_c, bool))
        # initial state at the hit
        g_parts.append(X[:, 0] - m.x0(p_mx) / ca.DM(x_scale))
        g_kinds.append(None)
        lbg.append(np.zeros(nx))
        ubg.append(np.zeros(nx))
        eq.append(np.ones(nx, bool))
        # measurements
        W = mesh.sample_matrix(d.t_s)
        Xs = ca.mtimes(X, ca.DM(W))
        yfun = output_function(m, len(p), d.channels, x_scale)
        Y = yfun.map(len(d.t_s), "serial")(Xs, p_mx, ca.DM(d.t_s).T)
        mask = np.isfinite(d.y)
        obs = np.flatnonzero(mask.ravel(order="F"))
        ymeas = d.y.ravel(order="F")[obs]
        sig = np.tile(d.sigma[:, None], (1, d.y.shape[1])).ravel(order="F")[obs]
        r_start = sum(int(rp.shape[0]) for rp in R_parts)
        R_parts.append((ca.vec(Y)[obs.tolist()] - ca.DM(ymeas)) / ca.DM(sig))
        hit = [k for k, f in enumerate(free) if f.is_hit and f.run == d.name]
        runs.append(RunNLP(d, lay, m, mesh, p_base, M_lin, M_log, smooth_idx, x_scale, Xg, sl,
                           obs, ymeas, sig, F, g_colloc, g_colloc + n_c, yfun, W,
                           r_start, hit[0] if hit else None))
    n_data = sum(int(r.sig_vec.size) for r in runs)
    # priors and smoothness
    W_prior = prior_rows(free)
    R_parts.append(ca.mtimes(ca.DM(W_prior), z))
    smooth = smoothness_rows(free, smooth_sd)
    if smooth.shape[0]:
        R_parts.append(ca.mtimes(ca.DM(smooth), z))
    # timers fire in order, with a gap (per run)
    for d in datas:
        tz = [k for k, f in enumerate(free) if f.group == "timers" and f.run == d.name]
        rn = next(r for r in runs if r.data.name == d.name)
        fire = rn.p_base[rn.lay.offsets()["setup.timers.fire_s"]]
        for a, b in zip(tz, tz[1:], strict=False):
            ia = int(free[a].targets[0][1])
            ib = int(free[b].targets[0][1])
            g_parts.append(TIMER_SCALE_S * (z[b] - z[a]) + (fire[ib] - fire[ia]))
            g_kinds.append(None)
            lbg.append(np.array([TIMER_GAP_S]))
            ubg.append(np.array([np.inf]))
            eq.append(np.zeros(1, bool))
        for a in tz[:1]:
            ia = int(free[a].targets[0][1])
            g_parts.append(TIMER_SCALE_S * z[a] + fire[ia])
            g_kinds.append(None)
            lbg.append(np.array([TIMER_GAP_S]))
            ubg.append(np.array([np.inf]))
            eq.append(np.zeros(1, bool))
    # the collocation fits at the hit as found (its samples sit on fixed mesh positions); the
    # simulated-model LM that ends every fit moves the hit offset (polish.py, shooting.py)
    for k, f in enumerate(free):
        if f.is_hit:
            lbw_parts[0][k] = ubw_parts[0][k] = 0.0
    w = ca.vertcat(*w_parts)
    R = ca.vertcat(*R_parts)
    g = ca.vertcat(*g_parts)
    f_obj = 0.5 * ca.sumsqr(R)
    nlp = {"x": w, "p": sharp, "f": f_obj, "g": g}
    residual_fn = ca.Function("R", [w, sharp], [R], ["w", "sharp"], ["R"])
    extras = {"R": R, "w": w, "sharp": sharp, "g": g, "hessian": hessian, "ipopt": ipopt or {},
              "g_parts": g_parts, "g_kinds": g_kinds,
              "w0_data": np.concatenate(w0_data_parts)}
    return Problem(free, runs, smooth, nlp, np.concatenate(lbw_parts), np.concatenate(ubw_parts),
                   np.concatenate(lbg), np.concatenate(ubg), np.concatenate(w0_parts), n_z,
                   residual_fn, n_data, np.concatenate(eq), extras, W_prior)
