"""A run whose window ladder ends off the noise floor (or unconverged) is fitted again over
the ladder in halves, from the first window's point (tuner/identify/fit.py
``_shooting_first``), when a window after the first ran out of Jacobians before it arrived
or as a second opinion on a fit that follows the launch; the better of the two goes on, and
two that end at the same cost off the floor are kept without the collocation. SYNTHETIC
campaign run camp11 (seed 2026) ends at 378.18, at the floor, in 26 s, where the ladder
1.0, 2.5 s crawled to 942 and the collocation took 69 s."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from tuner.identify import fit, shooting


def test_the_ladder_in_halves():
    stages = [(0.2, 1.0, 15), (0.2, 2.5, 15)]
    assert fit._finer_windows(stages) == [(0.2, 1.0, 15), (0.2, 1.75, 15), (0.2, 2.5, 15)]
    three = [(0.2, 1.0, 9), (0.2, 2.0, 9), (0.2, 3.0, 9)]
    assert [b for _, b, _ in fit._finer_windows(three)] == [1.0, 1.5, 2.0, 2.5, 3.0]
    # a later window keeps its own start and budget; the halfway one takes the earlier's
    assert fit._finer_windows([(0.2, 1.0, 15), (0.0, 2.0, 9)]) == [
        (0.2, 1.0, 15), (0.2, 1.5, 15), (0.0, 2.0, 9)]
    assert fit._finer_windows(stages[:1]) == stages[:1]  # one window: nothing to halve
    assert fit._finer_windows([]) == []


def test_a_ladder_goes_on_from_a_window_point(joint):
    """``points`` holds each window stage's end and whether it arrived; started there
    (``z0``), the rest of the ladder takes the same path to the bit. Control: from the prior
    it does not."""
    prob, sharp, _ = joint
    stages = [(0.2, 0.5, 3), (0.2, 0.8, 1)]
    pts: list[tuple[np.ndarray, bool]] = []
    whole = shooting.windowed(prob, sharp, stages, coarse_max_iter=2, max_iter=3, points=pts)
    assert len(pts) == 2 and not np.array_equal(pts[0][0], pts[1][0])
    assert pts[1][1] is False  # one Jacobian: not arrived
    rest = shooting.windowed(prob, sharp, stages[1:], max_iter=3, z0=pts[0][0])
    np.testing.assert_array_equal(rest.z, whole.z)
    assert rest.cost == whole.cost
    # the windows alone (``max_iter`` 0: the whole run neither fitted nor simulated), then
    # the whole run from the last window's end: the same fit to the bit as in one call
    pts2: list[tuple[np.ndarray, bool]] = []
    only = shooting.windowed(prob, sharp, stages, coarse_max_iter=2, max_iter=0, points=pts2)
    assert np.isnan(only.cost) and not only.converged and len(pts2) == 2
    np.testing.assert_array_equal(only.z, pts[1][0])
    on = shooting.windowed(prob, sharp, [], max_iter=3, z0=pts2[-1][0])
    np.testing.assert_array_equal(on.z, whole.z)
    assert on.cost == whole.cost and on.iterations + only.iterations == whole.iterations
    cold = shooting.windowed(prob, sharp, stages[1:], coarse_max_iter=2, max_iter=3)
    assert not np.array_equal(cold.z, whole.z)


@dataclass
class _Shot:
    cost: float
    z: np.ndarray = field(default_factory=lambda: np.zeros(2))
    converged: bool = True
    label: str = ""
    iterations: int = 0
    wall_s: float = 0.0


class _Calls(list):
    """The ladders (window ends, start) the windowed fits got, and ``whole_from``: the
    starts of the whole runs fitted on from a ladder's last window."""

    def __init__(self):
        super().__init__()
        self.whole_from: list[np.ndarray | None] = []


def _first(monkeypatch, script: list[tuple], arrived: tuple[bool, ...] = (False, False),
           window_off: bool = False):
    """``_shooting_first`` on a stand-in problem whose windowed fits end as ``script`` says,
    in the order they end: (cost, why off the floor: "" at it, None unconverged[, follows
    the launch: True]); the first ladder's windows arrived or not as ``arrived`` says
    (window j of ladder k ends at 10 k + j + 1), a window that ran out off its own floor
    or not as ``window_off`` says; returns (its result, the ladders and starts the windowed
    fits got: a ladder's whole run, fitted on from its last window, is not a new one)."""
    calls, fits = _Calls(), []
    prob = SimpleNamespace(runs=[SimpleNamespace(data=SimpleNamespace(window=(0.0, 4.5)))],
                           n_z=2, n_data=10)
    monkeypatch.setattr(fit, "_build", lambda *a, **k: prob)

    def windowed(prob, target, stages, *, z0=None, points=None, max_iter=60, **_):
        if stages:
            k = len(calls)
            calls.append(([b for _, b, _ in stages], None if z0 is None else z0.copy()))
            if points is not None:
                points += [(np.full(2, 10.0 * k + j + 1.0), arrived[j])
                           for j in range(len(stages))]
        elif max_iter > 0:  # the whole run, fitted on from a ladder's last window
            calls.whole_from.append(None if z0 is None else z0.copy())
        if max_iter == 0:
            return _Shot(np.nan, converged=False)
        fits.append(len(calls) - 1)  # the ladder this whole-run fit ends
        return _Shot(script[len(fits) - 1][0])

    monkeypatch.setattr(fit.shooting_mod, "windowed", windowed)
    verdicts = iter(script)

    def settle(prob, sh, target, log, more=""):
        cost, why, *launch = next(verdicts)
        sh.label = f"shooting{more}"
        return sh, (None if why is None else (np.ones(3),)), why, launch[0] if launch else True

    monkeypatch.setattr(fit, "_settle", settle)
    monkeypatch.setattr(fit.noise_mod, "misfit_over_noise", lambda prob, R, w=None: (1.0,
                                                                                   "rpm"))
    monkeypatch.setattr(fit, "_window_off_floor", lambda *a: window_off)
    monkeypatch.setattr(fit, "_from_shooting", lambda prob, sh, *a: SimpleNamespace(
        cost=sh.cost, method="", warnings=[]))
    kw = dict(groups=["aero"], win=lambda r: (0.05, 4.5), sigma=None, channels=None,
              intervals_per_s=50, degree=3, hessian="gn", max_rate_hz=None, max_iter=150,
              prior_scale=1.0, with_covariance=False, smooth_sd=0.02, log=None)
    res = fit._shooting_first([SimpleNamespace(name="r")], [None], **kw)
    return res, calls


def test_off_the_floor_the_ladder_is_halved_from_the_first_window(monkeypatch):
    (res, runner_up), calls = _first(monkeypatch, [(940.0, "accel at 3x"), (378.0, "")])
    assert calls[0] == ([1.0, 2.5], None)
    ladder, z0 = calls[1]
    assert ladder == [1.75, 2.5]  # the first window is not fitted again ...
    np.testing.assert_array_equal(z0, [1.0, 1.0])  # ... its end point is the start (not
    #                                                the prior, nor the first fit's end)
    assert runner_up is None and res.cost == 378.0 and "finer windows" in res.method


def test_unconverged_the_ladder_is_halved_too(monkeypatch):
    (res, _), calls = _first(monkeypatch, [(940.0, None), (378.0, "")])
    assert len(calls) == 2 and res.cost == 378.0


def test_at_the_floor_no_second_ladder(monkeypatch):
    """Control: a fit at the floor is kept as it is."""
    (res, _), calls = _first(monkeypatch, [(380.0, "")])
    assert len(calls) == 1 and res.cost == 380.0 and "finer" not in res.method


def test_a_launch_the_model_misses_goes_to_the_collocation(monkeypatch):
    """Off the floor after windows that all arrived with the launch missed, the ladder is
    not what failed (seed 77's camp01) and the collocation fits: it can leave the launch
    out."""
    missed = (1713.0, "accel at 4.45x", False)
    (res, runner_up), calls = _first(monkeypatch, [missed], arrived=(True, True))
    assert len(calls) == 1 and res is None and runner_up.sh.cost == 1713.0
    # the first window's own arrival does not count: it is where the second ladder starts
    _, calls = _first(monkeypatch, [missed], arrived=(False, True))
    assert len(calls) == 1
    # control: a window after the first ran out: the ladder in halves all the same
    _, calls = _first(monkeypatch, [missed, (400.0, "")], arrived=(True, False))
    assert len(calls) == 2


def test_two_ladders_at_the_same_cost_off_the_floor_are_kept(monkeypatch):
    """Windows all arrived, the launch followed, off the floor: the ladder in halves is a
    second opinion; ending at the same cost (within ``BETTER_COST``), the fit is kept off
    the floor and says so, without the collocation (the six bundled runs: 0.00-0.04 apart,
    and the collocation, 19-37 s, ended at the same cost)."""
    (res, runner_up), calls = _first(monkeypatch, [(560.11, "rpm at 1.50x"),
                                                   (560.13, "rpm at 1.50x")],
                                     arrived=(True, True))
    assert len(calls) == 2 and runner_up is None and res.cost == 560.11
    assert "off the noise floor: rpm at 1.50x" in res.method
    assert res.warnings[0].startswith("the fit ends off the noise floor: rpm at 1.50x")
    # control: a second opinion more than BETTER_COST apart: the collocation fits
    (res, runner_up), calls = _first(monkeypatch, [(560.11, "rpm at 1.50x"),
                                                   (561.0, "rpm at 1.52x")],
                                     arrived=(True, True))
    assert len(calls) == 2 and res is None and runner_up.sh.cost == 560.11


def test_two_fits_at_the_same_cost_one_missing_the_launch_are_not_the_same_fit(monkeypatch):
    """Either of the two missing the launch, the collocation fits (it can leave the launch
    out), whichever of them is the better."""
    followed, missed = (560.1, "rpm at 1.50x", True), (560.4, "the launch missed", False)
    (res, runner_up), _ = _first(monkeypatch, [missed, followed], arrived=(True, False))
    assert res is None and runner_up.sh.cost == 560.1 and runner_up.halved
    (res, runner_up), _ = _first(monkeypatch, [followed, (560.3, "the launch missed", False)],
                                 arrived=(True, False))
    assert res is None and runner_up.sh.cost == 560.1 and not runner_up.halved


def test_a_worse_second_ladder_is_not_kept(monkeypatch):
    """Both off the floor, the better one is the collocation's runner-up."""
    (res, runner_up), calls = _first(monkeypatch, [(500.0, "accel at 2x"),
                                                   (900.0, "accel at 4x")])
    assert len(calls) == 2 and res is None
    assert runner_up.sh.cost == 500.0 and runner_up.why == "accel at 2x"
    assert not runner_up.halved
    # a better second fit off the floor is the runner-up, and says it is the halved one
    (res, runner_up), _ = _first(monkeypatch, [(900.0, "accel at 4x"), (500.0, "accel at 2x")])
    assert res is None and runner_up.sh.cost == 500.0 and runner_up.halved


def test_a_second_fit_at_the_floor_beats_a_cheaper_one_off_it(monkeypatch):
    (res, runner_up), _ = _first(monkeypatch, [(377.0, "accel at 1.6x"), (378.0, "")])
    assert runner_up is None and res.cost == 378.0


def test_window_stages_arrive_at_the_window_gain_and_the_whole_run_at_convergence(
        joint, monkeypatch):
    """A window's stage is a warm start (``WINDOW_GAIN``, one sd of that window); the whole
    run's stage converges at ``polish.CONVERGED_GAIN``, the peer's rule."""
    prob, sharp, _ = joint
    seen = []
    real = shooting.lm

    def lm(prob, z0, sharp, B, max_iter, rel_tol, wall_s, log, mask=None, **kw):
        seen.append((mask is not None, B.shape[1] == prob.n_z,
                     kw.get("gain_tol", shooting.CONVERGED_GAIN)))
        return real(prob, z0, sharp, B, 1, rel_tol, wall_s, log, mask, **kw)

    monkeypatch.setattr(shooting, "lm", lm)
    shooting.windowed(prob, sharp, [(0.2, 0.5, 3), (0.2, 0.8, 3)], coarse_max_iter=1)
    full = [(windowed, g) for windowed, every, g in seen if every]
    assert full == [(True, shooting.WINDOW_GAIN), (True, shooting.WINDOW_GAIN),
                    (False, shooting.CONVERGED_GAIN)]
    assert shooting.WINDOW_GAIN > shooting.CONVERGED_GAIN


def test_a_kept_runner_up_says_whether_it_is_the_halved_fit(monkeypatch):
    """When the collocation ends worse, the shooting fit kept says which ladder it is."""
    monkeypatch.setattr(fit.polish_mod, "simulate", lambda prob, z, sharp: (np.ones(1),))
    monkeypatch.setattr(fit, "_from_shooting", lambda *a: SimpleNamespace(
        method="", warnings=[], launch_fitted=None))
    worse = SimpleNamespace(success=True, problem=object(), cost=900.0)
    for halved in (True, False):  # (False: the control)
        u = fit._RunnerUp(object(), _Shot(1.0), None, None, "accel at 2x", True, 0.0, 0.0,
                          halved)
        best = fit._better_of(worse, u, False, "gn", 0.0, None)
        assert best.method.startswith("single shooting over growing windows")
        assert ("(finer windows)" in best.method) is halved


def test_a_window_that_ran_out_off_its_own_floor_is_halved_before_the_whole_run(
        monkeypatch):
    """The step of the ladder to a window was too long (it ran out of Jacobians, off the
    noise floor on its own samples): the ladder in halves from the first window's point
    comes before the whole run, which is then not fitted from that window when the halved
    ladder ends at the floor (SYNTHETIC seed 4242's camp08: 7.4 s against 16.9 s, seed
    2026's camp11 10.1 s against 24.2 s, at the same costs)."""
    (res, runner_up), calls = _first(monkeypatch, [(378.0, "")], window_off=True)
    assert calls == [([1.0, 2.5], None), ([1.75, 2.5], calls[1][1])]
    np.testing.assert_array_equal(calls[1][1], [1.0, 1.0])  # the first window's end
    assert runner_up is None and res.cost == 378.0 and "finer windows" in res.method
    assert calls.whole_from == []  # the first ladder's whole run is not fitted
    # control: a window that ran out at its own floor: the whole run first, from the first
    # ladder's last window (2.5 s), at the floor
    (res, _), calls = _first(monkeypatch, [(380.0, "")])
    assert calls == [([1.0, 2.5], None)] and res.cost == 380.0
    np.testing.assert_array_equal(calls.whole_from[0], [2.0, 2.0])
    assert "finer" not in res.method


def test_a_halved_ladder_off_the_floor_first_is_not_fitted_twice(monkeypatch):
    """Halved first and off the floor, the first ladder's whole run is fitted, and the
    better of the two goes on as before: the halved ladder is not fitted again."""
    (res, runner_up), calls = _first(monkeypatch, [(900.0, "accel at 4x"),
                                                   (500.0, "accel at 2x")], window_off=True)
    assert [c[0] for c in calls] == [[1.0, 2.5], [1.75, 2.5]]
    assert res is None and runner_up.sh.cost == 500.0 and not runner_up.halved
    (res, runner_up), calls = _first(monkeypatch, [(378.5, "accel at 1.6x"),
                                                   (900.0, "accel at 4x")], window_off=True)
    assert len(calls) == 2 and res is None and runner_up.halved


def test_a_window_is_judged_on_its_own_samples(joint, monkeypatch):
    """``_window_off_floor`` judges each window after the first that ran out (not one that
    arrived, nor the first) on the samples of that window only, against
    ``SHOOT_ACCEPT_NOISE``; ``misfit_over_noise`` with a window counts only its samples.
    Control: the whole run's misfit of the same residuals is far above the window's."""
    prob, _, _ = joint
    R = np.zeros(prob.n_data + 5)
    for rn in prob.runs:  # a misfit after 0.5 s only
        t = rn.data.t_s[rn.obs_idx // len(rn.data.channels)]
        R[np.arange(len(R))[rn.data_rows][t > 0.5]] = 50.0
    inside = fit.noise_mod.misfit_over_noise(prob, R, (0.0, 0.5))[0]
    whole = fit.noise_mod.misfit_over_noise(prob, R)[0]
    assert inside == 0.0 and whole > 10.0
    seen = []
    monkeypatch.setattr(fit.polish_mod, "simulate", lambda prob, z, sharp: (z * 0 + R,))
    monkeypatch.setattr(fit.noise_mod, "misfit_over_noise",
                        lambda prob, R, w: (seen.append(w) or (2.0 if w[1] > 2 else 1.0), "x"))
    z = np.zeros(1)
    stages = [(0.2, 1.0, 15), (0.2, 1.75, 15), (0.2, 2.5, 15)]
    assert fit._window_off_floor(prob, None, stages, [(z, False), (z, False), (z, True)],
                                 None) is False
    assert seen == [(0.2, 1.75)]  # the first window and an arrived one are not judged
    assert fit._window_off_floor(prob, None, stages, [(z, True), (z, True), (z, False)],
                                 None) is True
    assert seen[-1] == (0.2, 2.5)
