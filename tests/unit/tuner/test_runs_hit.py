"""The hit from the logs on many fresh draws of the logger noise before it: noise can fake
the driveshaft's first motion tens of ms early (two samples in a row above its threshold);
the engine surge, looked for up to the sure driveshaft motion, still finds the hit."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tuner.runs import align, load_run

ROOT = Path(__file__).resolve().parents[3]
REF01 = ROOT / "datasets" / "runs" / "ref01_santa_pod_baseline.csv"
TRUTH = ROOT / "datasets" / "truth" / "runs.toml"
RPM = np.pi / 30.0
sys.path.insert(0, str(ROOT / "datasets"))
import make_reference_runs as gen  # noqa: E402  (the generator's logger noise)

NOISE_RPM = {c[1]: c[5] for c in gen.COLUMNS}
SHAFT_NOISE_RPM = NOISE_RPM["driveshaft_speed_rad_s"]
ENGINE_NOISE_RPM = NOISE_RPM["engine_speed_rad_s"]


def _draws(n: int):
    """Logger time, driveshaft and engine speed of ref01 with the samples before the hit
    drawn again (clipped at zero like the logger), and the true hit; ``n`` seeds."""
    run = load_run(REF01)
    hit = tomllib.loads(TRUTH.read_text())["runs"][REF01.stem]["hit_logger_time_s"]
    t = run.data["time_s"].to_numpy() + run.provenance["hit_logger_time_s"]
    ds = run.data["driveshaft_speed_rad_s"].to_numpy().copy()
    en = run.data["engine_speed_rad_s"].to_numpy().copy()
    pre = t < hit
    launch = float(np.median(en[pre & np.isfinite(en)]))
    rng = np.random.default_rng(7)
    for _ in range(n):
        d, e = ds.copy(), en.copy()
        d[pre] = np.round(np.maximum(rng.normal(0.0, SHAFT_NOISE_RPM, pre.sum()), 0.0)) * RPM
        e[pre] = np.round(launch / RPM + rng.normal(0.0, ENGINE_NOISE_RPM, pre.sum())) * RPM
        yield t, d, e, hit


@pytest.mark.skipif(not REF01.is_file(), reason="reference runs not generated")
def test_the_hit_survives_noise_that_fakes_the_first_driveshaft_motion():
    err, err_old, faked = [], [], 0
    for t, d, e, hit in _draws(400):
        coarse, _ = align.hit_from_driveshaft(t, d)
        faked += coarse < hit - 0.02
        surge = align.hit_from_engine_surge(t, e, coarse, align.sure_motion_s(t, d))
        err.append(abs((surge if surge is not None else coarse) - hit))
        old = align.hit_from_engine_surge(t, e, coarse)  # the control: near the coarse hit
        err_old.append(abs((old if old is not None else coarse) - hit))
    err, err_old = np.array(err), np.array(err_old)
    assert faked >= 2, "the noise never faked an early first motion: no test"
    assert err.max() < 0.003, f"worst {err.max() * 1e3:.1f} ms"
    assert (err_old > 0.02).sum() >= 2, "control: the old search should miss the faked ones"
