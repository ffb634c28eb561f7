"""Runs simulated by the smooth model from known parameters (tests, benchmark, notebook):
the same attributes as ``tuner.runs.Run`` (``name``, ``data``, ``window``, ``setup``, ``track``,
``timeslip``), logger noise optional."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

import model

from .problem import DEFAULT_SIGMA


@dataclass
class SyntheticRun:
    name: str
    data: pd.DataFrame
    window: tuple[float, float]
    setup: dict | None = None
    track: dict | None = None
    timeslip: dict | None = None
    car: str | None = None


def synthetic_run(ps: model.ParameterSet, t_end_s: float = 4.4, rate_hz: float = 100.0,
                  noise_seed: int | None = None, noise_factor: float = 1.0,
                  name: str = "synthetic", channels: tuple[str, ...] = tuple(DEFAULT_SIGMA),
                  ) -> SyntheticRun:
    """Simulate ``ps`` (smooth model) and sample the logger channels; with ``noise_seed``
    add white noise of ``noise_factor`` x the default sigma of each channel."""
    sim = model.simulate(ps, "smooth", t_end_s=t_end_s, rate_hz=rate_hz)
    df = sim.data[["time_s", *channels]].copy()
    if noise_seed is not None:
        rng = np.random.default_rng(noise_seed)
        for c in channels:
            df[c] = df[c] + rng.normal(0.0, noise_factor * DEFAULT_SIGMA[c], len(df))
    return SyntheticRun(name, df, (0.0, t_end_s), ps.setup, ps.track, None)


def perturbed_truth(ps: model.ParameterSet | None = None) -> model.ParameterSet:
    """A 'true' car and setup a few per cent from the default (mild enough not to smoke the
    tyres): friction table x0.95, drag 0.75, primary counterweights x0.95, timers 1, 3 and 5
    moved by 20 ms, the fuel tune x1.02."""
    ps = ps or model.ParameterSet.load()
    mu = [[v * 0.95 for v in row] for row in ps.car["clutch"]["mu"]["value"]]
    fing = ps.car["clutch"]["finger"]
    am = [g * 0.95 if f["group"] == "primary" else g
          for g, f in zip(ps.setup["fingers"]["added_mass_g"], fing, strict=True)]
    fire = list(ps.setup["timers"]["fire_s"])
    for i, dt in ((0, 0.02), (2, 0.02), (4, -0.02)):
        if i < len(fire):
            fire[i] += dt
    mult = [1.02 * f for f in ps.car["engine"]["multiplier"]["factor"]]
    return (ps.set("car.aero.drag_coefficient", 0.75).set("car.clutch.mu.value", mu)
            .set("fingers.added_mass_g", am).set("timers.fire_s", fire)
            .set("car.engine.multiplier.factor", mult))


def true_values(res, truth: model.ParameterSet, prior: model.ParameterSet,
                hit_offset_s: float = 0.0) -> np.ndarray:
    """The true value of each fitted parameter of ``res`` (in the unit of ``res.values``:
    factors for grouped parameters; ``hit_offset_s`` for a hit offset)."""

    lay_t, p_t = model.build_layout(truth)
    lay_p, p_p = model.build_layout(prior)
    off_t, off_p = lay_t.offsets(), lay_p.offsets()
    out = []
    for f in res.problem.free:
        if f.is_hit:
            out.append(hit_offset_s)
            continue
        name, i = f.targets[0]
        vt, vp = p_t[off_t[name]][i], p_p[off_p[name]][i]
        out.append(vt / vp if f.is_factor else vt)
    return np.array(out)
