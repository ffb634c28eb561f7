"""The posterior file a fit writes beside its car: read by pandas alone, the fit's own
covariance, draws that move the car's entries as the transform says and scatter as the
standard errors say; a damaged file is refused in one line."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import model
from tuner.errors import UserError
from tuner.identify import posterior
from tuner.identify.fit import fit
from tuner.identify.synthetic import synthetic_run


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    ps = model.ParameterSet.load()
    run = synthetic_run(ps.set("car.aero.drag_coefficient", 0.74), t_end_s=1.5, noise_seed=4)
    run.setup = ps.setup
    res = fit([run], "aero,timers,finger_mass", log=None, max_rate_hz=50, polish=False)
    assert res.success, res.status
    car = tmp_path_factory.mktemp("post") / "fitted.toml"
    res.write_car(car)
    return res, car, posterior.write(res, car), run


def test_the_file_reads_with_pandas_alone(fitted):
    res, car, path, _ = fitted
    assert path == car.with_name("fitted.posterior.parquet") and path.is_file()
    df = pd.read_parquet(path)
    assert list(df.name) == [n for n, f in zip(res.names, res.problem.free, strict=True)
                             if f.scope == "car"]  # the car's: not the run's timers
    assert not any(n.startswith("setup.") for n in df.name)
    cov = df[list(df.name)].to_numpy()
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), df.sd_z, rtol=1e-12)
    k = res.names.index("car.aero.drag_coefficient")
    row = df.set_index("name").loc["car.aero.drag_coefficient"]
    assert row.value == pytest.approx(res.values[k]) and row.stderr == pytest.approx(
        res.stderr[k])
    assert row.targets == "car.aero.drag_coefficient[0]" and row.kind == "log"


def test_draws_scatter_as_the_standard_errors(fitted):
    res, car, path, run = fitted
    post = posterior.Posterior.load(path)
    base = model.ParameterSet.load(car=car)
    ps = model.ParameterSet.from_docs(base.car, run.setup, base.track)
    dz = post.draws_z(4000, np.random.default_rng(1))
    np.testing.assert_allclose(dz.std(axis=0), np.sqrt(np.diag(post.cov_z)), rtol=0.05)
    k = post.names.index("car.aero.drag_coefficient")
    drag = [post.apply(ps, d).car["aero"]["drag_coefficient"] for d in dz[:200]]
    cd0 = ps.car["aero"]["drag_coefficient"]
    np.testing.assert_allclose(drag, cd0 * np.exp(dz[:200, k]), rtol=1e-12)
    # a finger-lever factor moves every lever of its group by the same factor
    j = post.names.index("finger_mass.primary")
    moved = post.apply(ps, np.where(np.arange(len(post.names)) == j, 0.1, 0.0))
    before = [f["base_mass_kg"] for f in ps.car["clutch"]["finger"]]
    after = [f["base_mass_kg"] for f in moved.car["clutch"]["finger"]]
    ratio = np.array(after) / np.array(before)
    prim = [f["group"] == "primary" for f in ps.car["clutch"]["finger"]]
    np.testing.assert_allclose(ratio[prim], np.exp(0.1), rtol=1e-12)
    np.testing.assert_allclose(ratio[~np.array(prim)], 1.0)  # control: the others stay


def test_a_damaged_file_is_refused_in_one_line(fitted, tmp_path):
    _, _, path, _ = fitted
    df = pd.read_parquet(path)
    n = df.name.iloc[0]
    bad = df.copy()
    bad.loc[0, n] = -1.0  # a negative variance
    bad.to_parquet(tmp_path / "neg.posterior.parquet")
    with pytest.raises(UserError, match="neg.posterior.parquet: the covariance is not"):
        posterior.Posterior.load(tmp_path / "neg.posterior.parquet")
    df.drop(columns=[n]).to_parquet(tmp_path / "cut.posterior.parquet")
    with pytest.raises(UserError, match=f"column '{n}' missing"):
        posterior.Posterior.load(tmp_path / "cut.posterior.parquet")
    (tmp_path / "junk.posterior.parquet").write_text("not parquet")
    with pytest.raises(UserError, match="junk.posterior.parquet: not a posterior file"):
        posterior.Posterior.load(tmp_path / "junk.posterior.parquet")
    with pytest.raises(UserError, match="no such posterior file"):
        posterior.Posterior.load(tmp_path / "none.posterior.parquet")
