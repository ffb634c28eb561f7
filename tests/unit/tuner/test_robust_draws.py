"""The draws of a robust study: the same for every trial (one seed), the day's spread as
written (a normal sd, a uniform +- range), and applied to the car and the day of a run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tuner.search import robust
from tuner.search.conditions import baseline
from tuner.search.study_file import load_study

ROOT = Path(__file__).resolve().parents[3]
FITTED = ROOT / "datasets" / "fitted" / "ref01_fitted.toml"
pytestmark = pytest.mark.skipif(not FITTED.is_file(), reason="no fitted reference car")
STUDY = f"""
[study]
name = "t"
[conditions]
grip_factor = 0.97
[conditions.air]
temperature_F = 85.0
pressure_inHg = 29.8
relative_humidity = 0.45
[conditions.spread]
temperature_F_sd = 9.0
grip_factor_pm = 0.03
[robust]
posterior = "{FITTED}"
samples = 4000
seed = 5
[space]
primary_added_mass_g = {{ low = 10.0, high = 20.0, step = 0.5 }}
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    p = tmp_path_factory.mktemp("draws") / "s.toml"
    p.write_text(STUDY)
    return load_study(p)


def test_the_spread_is_drawn_as_written(study):
    post = robust.load_posterior(study)
    d = robust.draws(study, post)
    grip, temp = d.conditions["grip_factor"], d.conditions["temperature_K"]
    assert np.abs(grip).max() <= 0.03 and grip.std() == pytest.approx(0.03 / np.sqrt(3),
                                                                        rel=0.05)
    assert temp.std() == pytest.approx(5.0, rel=0.05)  # 9 degF is 5 K
    np.testing.assert_allclose(d.dz.std(axis=0), np.sqrt(np.diag(post.cov_z)), rtol=0.1)
    again = robust.draws(study, post)  # every trial sees the same draws
    np.testing.assert_array_equal(again.dz, d.dz)
    other = robust.draws(study, post, seed=6)  # control: another seed, other draws
    assert not np.allclose(other.dz, d.dz)


def test_a_draw_moves_the_day_and_the_car(study):
    post = robust.load_posterior(study)
    d = robust.draws(study, post, n=3)
    ps = baseline(study)
    ps1 = robust.on_draw(ps, post, d, 1)
    assert ps1.track["grip_factor"] == pytest.approx(0.97 + d.conditions["grip_factor"][1])
    assert ps1.track["air"]["temperature_K"] == pytest.approx(
        ps.track["air"]["temperature_K"] + d.conditions["temperature_K"][1])
    k = post.names.index("car.aero.drag_coefficient")
    assert ps1.car["aero"]["drag_coefficient"] == pytest.approx(
        ps.car["aero"]["drag_coefficient"] * np.exp(d.dz[1, k]))
    assert ps1.setup == ps.setup  # the setup is the trial's, not drawn
