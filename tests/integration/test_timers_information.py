"""The physics behind the fit's timer warnings (tuner/identify/timers_seen.py): the log shows
the cannon's bleed only when a finger lets go (seed 000 eqs 1-17), so two timers that fire
between the same two releases show only as their combined bleed. Measured on the data-only
information of a bundled run, with the forward sensitivities the fit uses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import model
from tuner.identify import polish, problem
from tuner.identify.fit import run_params
from tuner.identify.timers_seen import groups, release_times_s
from tuner.runs import load_run

RUNS = Path(__file__).resolve().parents[2] / "datasets" / "runs"
T_END_S = 2.6


def test_timers_between_the_same_releases_show_only_as_their_mean():
    run = load_run(RUNS / "ref01_santa_pod_baseline.csv")
    ps = run_params(run)
    d = problem.run_data(run, ps, (0.05, T_END_S), max_rate_hz=200.0)
    prob = problem.build([d], ["timers"])
    sharp = problem.sharpness_vector(model.Sharpness())
    z = np.zeros(prob.n_z)
    _, _, _, trajs = polish.simulate(prob, z, sharp)
    J = polish.simulated_jacobian(prob, z, sharp, trajs)[: prob.n_data]
    C = np.linalg.pinv(J.T @ J) * problem.TIMER_SCALE_S**2  # data only, s^2
    sim = model.simulate(ps, "smooth", t_end_s=T_END_S, rate_hz=1000.0).data
    rel = release_times_s(sim["time_s"].to_numpy(), sim["fingers_free"].to_numpy())
    fire = np.asarray(ps.setup["timers"]["fire_s"], float)
    names = [f.name for f in prob.free]
    gs = [g for g in groups(names, fire, C, {None: rel}) if g.seen]
    pairs = [g for g in gs if len(g.numbers) == 2]
    alone = [g for g in gs if len(g.numbers) == 1]
    assert pairs and alone, (rel, fire)

    def se(v):
        return float(np.sqrt(v @ C @ v))

    for g in pairs:
        a, b = g.params
        diff = np.zeros(len(names))
        diff[a], diff[b] = 1.0, -1.0
        # the mean to about a millisecond, the split hardly at all
        assert g.mean_se_s < 0.005, g
        assert se(diff) > 20.0 * g.mean_se_s, (g, se(diff))
    # control: a timer with a release of its own before the next one is measured by itself
    for g in alone:
        assert g.each_se_s < 0.005, g
