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


def test_the_status_line_counts_what_each_method_did():
    """A shooting fit has no IPOPT iteration and no collocation optimum: its status line
    gives its LM steps and no NaN. Control: a collocation fit refined on the simulated
    model gives both its IPOPT iterations and the refinement's steps, and its optimum."""
    from types import SimpleNamespace as Ns

    from tuner.identify.report import summary_text

    shot = Ns(cost=522.85, polished=True, status="Shooting_Converged", success=True,
              iterations=0, wall_s=6.5, runs=[], warnings=[], stages=[],
              cost_collocation=float("nan"), solution=Ns(polish=Ns(iterations=27)))
    line = summary_text(shot).splitlines()[0]
    assert "27 LM steps" in line and "nan" not in line and "IPOPT" not in line
    coll = Ns(cost=377.5, polished=True, status="Solve_Succeeded", success=True,
              iterations=41, wall_s=30.0, runs=[], warnings=[], stages=[object()],
              cost_collocation=377.9, solution=Ns(polish=Ns(iterations=3)))
    line = summary_text(coll).splitlines()[0]
    assert "41 IPOPT iterations + 3 LM steps" in line
    assert "(collocation optimum 377.9)" in line
    # a collocation that failed, its shooting fallback kept (converged or not): no optimum
    # (a failed stage's cost), the fallback's steps
    coll.solution = Ns(polish=None, fallback=Ns(iterations=60))
    line = summary_text(coll).splitlines()[0]
    assert "41 IPOPT iterations + 60 LM steps" in line and "optimum" not in line
