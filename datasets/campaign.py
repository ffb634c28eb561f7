"""SYNTHETIC campaigns of unseen runs: random true cars, setups and days, logged like the
reference runs, with the crew's written-down setup (not the true one) in each sidecar.

For benchmarks and tests of identification (benchmarks/identify_campaign.py). The truth is
generated here and kept apart: the fit gets only the log and its sidecar (loaded with
``tuner.runs.load_run``), exactly as a logged run; the campaign returns the truth beside it
for scoring.

Each run: a true car drawn around the bundled one in ways a fit must find (the clutch friction
level x0.8-1.25 of the prior, so the prior is on both sides of the truth, and its slope with
slip; drag; the sensor's lag) and in ways the smooth model does not represent (the fuel burn
rate, a fuel tune with nodes between the fit's, switched finger latches); a setup over a
crew chief's ranges (counterweights, timers, preload, gear, launch rpm); a day (temperature,
pressure, humidity, grip) and a distance (1000 or 1320 ft). The sidecar holds the *nominal*
setup: what the crew wrote down, with a timer off by tens of milliseconds and a washer more or
less. Runs that smoke the tyres are drawn again (a crew would not log those as a baseline).
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import make_reference_runs as ref  # noqa: E402

import model  # noqa: E402
from model.params.io import read_toml, resolve, write_toml  # noqa: E402


@dataclass
class CampaignRun:
    name: str
    path: Path  # the log; its sidecar beside it
    truth_car: dict = field(repr=False)
    truth_setup: dict = field(repr=False)
    nominal_setup: dict = field(repr=False)
    track: dict = field(repr=False)
    hit_logger_time_s: float = 0.0
    mu_level: float = 1.0  # truth / prior friction level
    notes: str = ""


def _f_to_K(f: float) -> float:
    return (f - 32.0) / 1.8 + 273.15


def draw_truth(rng: np.random.Generator, base_car: dict, base_setup: dict) -> tuple:
    """A true car and setup, and the setup the crew wrote down."""
    car = copy.deepcopy(base_car)
    car["name"] = "campaign_truth_SYNTHETIC"
    mu_level = float(np.exp(rng.uniform(np.log(0.8), np.log(1.25))))
    tilt = rng.uniform(-0.04, 0.04)  # a friction table that fades more or less with slip
    nv = len(car["clutch"]["mu"]["slip_rad_s"])
    car["clutch"]["mu"]["value"] = [[round(v * mu_level * (1.0 + tilt * (j / (nv - 1) - 0.5)),
                                           5) for j, v in enumerate(row)]
                                    for row in car["clutch"]["mu"]["value"]]
    car["aero"]["drag_coefficient"] = round(car["aero"]["drag_coefficient"]
                                            * float(np.exp(rng.normal(0.0, 0.06))), 5)
    # what the smooth model does not know: fuel burn, the tune's shape, the sensor's lag
    car["vehicle"]["fuel_burn_kg_per_s"] = round(float(rng.uniform(5.0, 6.5)), 3)
    car["cannon"]["sensor_lag_s"] = round(float(np.exp(rng.uniform(np.log(0.01),
                                                                  np.log(0.04)))), 4)
    mult = car["engine"]["multiplier"]
    # the tune's own nodes, 0.3-0.6 s apart at random times (on no grid a fit's table
    # uses): a shape the fit's table can only approximate
    nodes = np.cumsum(rng.uniform(0.3, 0.6, 16))
    t_true = [0.0, *np.round(nodes[nodes < 4.8], 3).tolist(), 10.0]
    base = np.interp(t_true, mult["time_s"], mult["factor"])
    wobble = np.exp(np.cumsum(rng.normal(0.0, 0.012, len(t_true))))
    wobble *= float(np.exp(rng.normal(0.0, 0.03))) / wobble[0]
    car["engine"]["multiplier"] = {"time_s": t_true,
                                   "factor": [round(float(b * w), 4)
                                              for b, w in zip(base, wobble, strict=True)]}
    setup = copy.deepcopy(base_setup)
    setup["name"] = "campaign_setup"
    add = setup["fingers"]["added_mass_g"]
    groups = [f["group"] for f in car["clutch"]["finger"]]
    prim, sec = rng.uniform(12.0, 19.0), rng.uniform(7.0, 13.0)
    setup["fingers"]["added_mass_g"] = [round(prim if g == "primary" else sec, 1)
                                        for g in groups][: len(add)]
    fire = np.asarray(setup["timers"]["fire_s"], float)
    fire = fire[0] + rng.uniform(-0.08, 0.08) + (fire - fire[0]) * rng.uniform(0.9, 1.1)
    setup["timers"]["fire_s"] = [round(float(t), 3) for t in fire]
    setup["clutch"]["preload_half_turns"] = int(rng.integers(2, 8))
    setup["driveline"]["rear_gear_ratio"] = round(float(rng.uniform(2.95, 3.20)), 2)
    setup["engine"]["launch_rpm"] = round(float(rng.uniform(3900.0, 4600.0)), -1)
    setup["driver"]["lift_s"] = ref.LIFT_S
    # the sheet: one timer off by tens of ms, a washer more or less on one group
    nominal = copy.deepcopy(setup)
    k = int(rng.integers(0, len(fire)))
    nominal["timers"]["fire_s"][k] = round(nominal["timers"]["fire_s"][k]
                                           + float(rng.choice([-1, 1])
                                                   * rng.uniform(0.015, 0.04)), 3)
    grp = "primary" if rng.random() < 0.5 else "secondary"
    washer = float(rng.choice([-1.5, 1.5]))
    nominal["fingers"]["added_mass_g"] = [round(g + washer, 1) if fg == grp else g for g, fg in
                                          zip(nominal["fingers"]["added_mass_g"], groups,
                                              strict=True)]
    return car, setup, nominal, mu_level


def draw_track(rng: np.random.Generator) -> dict:
    return {"name": "campaign_day", "distance_ft": float(rng.choice([1000.0, 1320.0])),
            "rollout_m": 0.30, "grip_factor": round(float(rng.uniform(0.96, 1.04)), 3),
            "air": {"temperature_K": round(_f_to_K(float(rng.uniform(50.0, 100.0))), 2),
                    "pressure_Pa": round(float(rng.uniform(29.5, 30.4)) * 3386.389, 1),
                    "relative_humidity": round(float(rng.uniform(0.2, 0.8)), 2)}}


def make_campaign(n: int, out: Path, seed: int = 2026, max_slip: float = 0.3
                  ) -> list[CampaignRun]:
    """``n`` hooked-up SYNTHETIC runs written as logger CSVs with sidecars into ``out``."""
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    write_toml(ref.channel_map_doc(), out / "runs" / "logger.channels.toml",
               "Channel map of the SYNTHETIC campaign logs (datasets/campaign.py).")
    rng = np.random.default_rng(seed)
    base_car = read_toml(resolve("car", "lex_joon_top_fuel"))
    base_setup = read_toml(resolve("setup", "lex_joon_top_fuel"))
    runs: list[CampaignRun] = []
    while len(runs) < n:
        car, setup, nominal, mu_level = draw_truth(rng, base_car, base_setup)
        track = draw_track(rng)
        ps = model.ParameterSet.from_docs(car, setup, track)
        try:
            # at 1 kHz: the logger samples the signal, not a 100 Hz interpolation of it
            # (which misses the accelerometer's sharp events by up to the noise itself)
            sim = model.simulate(ps, "switched", t_end_s=ref.SIM_S, rate_hz=1000.0)
        except model.SimulationError:
            continue
        d = sim.data
        moving = d[d.vehicle_speed_m_s > 2.0]
        if moving.tyre_slip.max() > max_slip:
            continue  # smoked: drawn again
        name = f"camp{len(runs) + 1:02d}"
        spec = ref.Spec(name, int(rng.integers(1 << 30)), track, {}, "csv",
                        notes="campaign run")
        hit_s, t_log, cols = ref._log(d, setup, np.random.default_rng(spec.seed))
        ref._write_csv(out / "runs" / f"{name}.csv", spec, t_log, cols)
        side = {"name": name, "synthetic": True,
                "source": "datasets/campaign.py (SYNTHETIC campaign; switched model)",
                "notes": "SYNTHETIC campaign run: the setup is the crew's sheet, not the "
                         "truth", "channel_map": "logger.channels.toml",
                "setup": nominal, "track": track}
        write_toml(side, out / "runs" / f"{name}.toml", "SYNTHETIC campaign run sidecar.")
        runs.append(CampaignRun(name, out / "runs" / f"{name}.csv", car, setup, nominal, track,
                                hit_s, mu_level,
                                f"{track['distance_ft']:.0f} ft, mu x{mu_level:.2f}"))
    return runs


_TRUE_RUNS: dict[tuple, object] = {}  # per campaign run: its true simulation (done once)


def true_run_data(run: CampaignRun):
    """The true run (switched model, 1 kHz), simulated once per campaign run (keyed by its
    file and its truth: another campaign written to the same folder is simulated anew)."""
    key = (str(run.path), tuple(run.truth_setup["timers"]["fire_s"]), run.mu_level,
           run.hit_logger_time_s)
    if key not in _TRUE_RUNS:
        ps = model.ParameterSet.from_docs(run.truth_car, run.truth_setup, run.track)
        _TRUE_RUNS[key] = model.simulate(ps, "switched", t_end_s=ref.SIM_S,
                                         rate_hz=1000.0).data
    return _TRUE_RUNS[key]


def true_releases_s(run: CampaignRun, merge_s: float | None = None) -> list[float]:
    """The finger releases of the true run (switched model): the only moments at which the
    log shows the cannon's bleed, hence what its timers can be fitted from. ``merge_s``:
    releases closer than this are one event (default: as the fit's own timer groups)."""
    from tuner.identify.timers_seen import EVENT_MERGE_S, release_times_s

    d = true_run_data(run)
    return release_times_s(d["time_s"].to_numpy(), d["fingers_free"].to_numpy(),
                           EVENT_MERGE_S if merge_s is None else merge_s)


def timer_split_bound_s(run: CampaignRun) -> np.ndarray:
    """Per timer, the error left by the best split of the crew's sheet a log of this run
    allows, even to a fit that knew every other parameter exactly.

    A release shows only the bled volume (seed 000 eqs 13-17), in which a timer fired before
    it counts with the flow its jet opens at (eqs 14-15: Q ~ d^2 sqrt(P)). Timers fired
    between the same two releases (every finger on its own here, not merged) are therefore
    seen as one flow-weighted mean; a timer after the last release not at all. The log
    fixes each such mean at the truth; the split inside a group, and an unseen timer, can
    come only from the sheet. This returns the error of the split that changes the sheet
    least, which is what the fit's equal timer priors choose given exact data (with equal
    jets it is also the split with the smallest worst error when nothing says which of the
    group's timers the sheet has wrong)."""
    return least_change_split_error_s(
        np.asarray(run.truth_setup["timers"]["fire_s"], float),
        np.asarray(run.nominal_setup["timers"]["fire_s"], float), true_jet_flows(run),
        true_releases_s(run, merge_s=0.0))


def true_jet_flows(run: CampaignRun) -> np.ndarray:
    """Per timer, the flow its jet opens at in the true run (``timers_seen.jet_flows``)."""
    from tuner.identify.timers_seen import jet_flows

    d = true_run_data(run)
    return jet_flows(run.truth_setup["timers"]["fire_s"],
                     np.asarray(run.truth_setup["timers"]["jet_diameter_mm"], float) * 1e-3,
                     d["time_s"].to_numpy(), d["cannon_pressure_true_Pa"].to_numpy())


def least_change_split_error_s(true_s: np.ndarray, sheet_s: np.ndarray, flow: np.ndarray,
                               releases_s: list[float]) -> np.ndarray:
    """Per timer, |best - true| where ``best`` is the sheet moved so that each group's
    ``flow``-weighted mean (timers fired between the same two releases) is the truth's, with
    the least change (min ||best - sheet||); a group after the last release keeps the
    sheet's values. ``flow``: each jet's flow when it opens (any common unit)."""
    best = np.array(sheet_s, float)
    edges = [-np.inf, *releases_s]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        k = np.flatnonzero((true_s >= lo) & (true_s < hi))
        if k.size == 0 or not np.any(flow[k] > 0):
            continue
        w = flow[k] / flow[k].sum()
        shift = w @ (true_s[k] - sheet_s[k])  # what the log fixes: the weighted mean
        best[k] = sheet_s[k] + shift * w / (w @ w)  # the least change that gives it
    return np.abs(best - true_s)


def true_value(run: CampaignRun, prior: model.ParameterSet, free) -> float:
    """The truth of one fitted parameter (``tuner.identify.problem.FreeParam``) in the unit
    of ``FitResult.values``: factors (grouped parameters) against the fit's prior (the car
    file and the crew's sheet), values otherwise. ``prior`` is the fit's own parameter set
    (``FitResult.problem.runs[k].data.ps``)."""
    truth = model.ParameterSet.from_docs(run.truth_car, run.truth_setup, run.track)
    lay_t, p_t = model.build_layout(truth)
    lay_p, p_p = model.build_layout(prior)
    name, i = free.targets[0]
    vp = p_p[lay_p.offsets()[name]][i]
    if name == "car.engine.multiplier.factor":  # the truth's own nodes: interpolate
        nodes = prior.car["engine"]["multiplier"]["time_s"]
        m = run.truth_car["engine"]["multiplier"]
        return float(np.interp(nodes[i], m["time_s"], m["factor"]))
    vt = p_t[lay_t.offsets()[name]][i]
    return float(vt / vp) if free.is_factor else float(vt)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=2026)
    a = ap.parse_args()
    for r in make_campaign(a.n, a.out, a.seed):
        print(r.name, r.notes)
    _ = math
