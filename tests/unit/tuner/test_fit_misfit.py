"""The fit's goodness-of-fit warnings (tuner/identify/result.py, report.py)."""

from __future__ import annotations

from model import ParameterSet


def test_a_channel_above_one_and_a_half_sigma_is_named_a_misfit():
    """Issue 15 point 3: a channel whose RMS is above 1.5 sigma gets a warning naming the run,
    the channel and the ratio, and its summary line says "misfit"; one at 1.4 sigma gets
    neither (the control)."""
    from types import SimpleNamespace

    from tuner.identify.report import summary_text
    from tuner.identify.result import misfit_warnings

    ps = ParameterSet.load(track="reading_2021")
    run = SimpleNamespace(name="ref", params=ps,
                          rms={"engine_speed_rad_s": 2.0, "cannon_pressure_Pa": 1.4e4},
                          sigma={"engine_speed_rad_s": 1.0, "cannon_pressure_Pa": 1.0e4})
    (w,) = misfit_warnings([run])
    assert w.startswith("misfit on ref: engine_speed_rad_s at 2.00x its sigma")
    assert "cannon" not in w
    res = SimpleNamespace(cost=1.0, polished=False, status="ok", success=True, iterations=3,
                          wall_s=1.0, runs=[run], warnings=[w])
    lines = summary_text(res).splitlines()
    assert next(x for x in lines if "engine_speed" in x and "RMS" in x).endswith("misfit")
    assert not next(x for x in lines if "cannon" in x).endswith("misfit")
    run.rms["engine_speed_rad_s"] = 1.4
    assert misfit_warnings([run]) == []
