"""Fixtures shared by the identification tests."""

from __future__ import annotations

import numpy as np
import pytest

import model
from tuner.identify import problem
from tuner.identify.fit import run_params
from tuner.identify.synthetic import synthetic_run


@pytest.fixture(scope="module")
def joint():
    """Three short runs, two timer settings: shared drag, each run its own timers."""
    ps = model.ParameterSet.load()
    runs = []
    for k in range(3):
        fire = [round(t + 0.01 * k, 3) for t in ps.setup["timers"]["fire_s"]]
        r = synthetic_run(ps.set("car.aero.drag_coefficient", 0.72).set("timers.fire_s", fire),
                          t_end_s=1.2, noise_seed=k, name=f"run{k}")
        r.setup = ps.setup
        runs.append(r)
    ds = [problem.run_data(r, run_params(r, None)) for r in runs]
    prob = problem.build(ds, ["timers", "aero"], intervals_per_s=10, start_refine_s=0.0)
    sharp = problem.sharpness_vector(model.Sharpness())
    z = 0.05 * np.sin(np.arange(prob.n_z))  # somewhere off the prior
    return prob, sharp, z
