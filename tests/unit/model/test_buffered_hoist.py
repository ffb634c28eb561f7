"""model/buffered.py and model/hoist.py: the same numbers as a plain CasADi call."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from model.buffered import Buffered
from model.hoist import lift


def test_buffered_gives_a_plain_calls_dense_and_sparse_outputs():
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    dense = ca.vertcat(x[0] * y[1], ca.sin(x[2]))
    sparse = ca.jacobian(ca.vertcat(x[0] ** 2, x[1] * y[0], 0), x)  # structural zeros
    f = ca.Function("f", [x, y], [dense, sparse], ["x", "y"], ["d", "s"])
    b = Buffered(f)
    for xv, yv in [([1.0, 2.0, 3.0], [4.0, 5.0]), ([-0.5, 0.1, 7.0], [0.0, 2.0])]:
        b.evaluate(xv, yv)
        want = f(x=xv, y=yv)
        np.testing.assert_array_equal(b.out("d"), np.asarray(want["d"]))
        np.testing.assert_array_equal(b.out("s"), np.asarray(want["s"]))
        assert b.out(1).shape == (3, 3)
    b.evaluate(y=[1.0, 1.0])  # by name; x keeps its last value
    np.testing.assert_array_equal(b.out("d"), np.asarray(f([-0.5, 0.1, 7.0], [1.0, 1.0])[0]))


def test_buffered_raises_where_the_call_fails():
    x = ca.SX.sym("x")
    integ = ca.integrator("blowup", "cvodes", {"x": x, "ode": 1.0 / (1.0 - x)}, 0.0, [0.5, 2.0])
    with pytest.raises(RuntimeError, match="CV_"):
        Buffered(integ).evaluate(x0=0.0)


def test_lift_moves_the_parameter_only_work_out_and_keeps_the_values():
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 3)
    e = x[0] * ca.sin(p[0]) * ca.cos(p[1]) + x[1] / ca.sqrt(p[2]) + ca.exp(p[0] * p[1])
    (g,), pe, pe_of_p = lift([e], p)
    f0 = ca.Function("f0", [x, p], [e])
    f1 = ca.Function("f1", [x, pe], [g])
    up = ca.Function("up", [p], [pe_of_p])
    rng = np.random.default_rng(3)
    for _ in range(5):
        xv, pv = rng.normal(size=2), rng.uniform(0.5, 2.0, size=3)
        assert float(f1(xv, up(pv))) == pytest.approx(float(f0(xv, pv)), rel=1e-14)
    unary = {ca.OP_SIN, ca.OP_COS, ca.OP_SQRT, ca.OP_EXP}

    def transcendental(f):
        return sum(f.instruction_id(k) in unary for k in range(f.n_instructions()))

    assert transcendental(f0) == 4 and transcendental(f1) == 0  # all of them once per run
    # control: an expression with no parameter-only part comes back as it was
    (h,), pe2, _ = lift([x[0] * p[0] + x[1]], p)
    assert pe2.numel() == p.numel() and ca.is_equal(h, x[0] * p[0] + x[1], 10)


def test_the_runs_lifted_right_hand_side_is_the_models():
    import importlib

    import model

    sim = importlib.import_module("model.simulate")
    ps = model.ParameterSet.load()
    lay, p = model.build_layout(ps)
    m = model.build_model(lay, "smooth")
    dae, _, up = sim._smooth_functions(m, lay.size, False, True)
    x = sim.simulate(ps, t_end_s=1.0).states
    for k in (0, 30, 60, 100):
        xs, t = x[:, k] / sim.STATE_SCALE, 0.01 * k
        got = dae(t=t, x=xs, p=up(p))
        want = np.asarray(m.f(x[:, k], p, t)).ravel() / sim.STATE_SCALE
        np.testing.assert_allclose(np.asarray(got["ode"]).ravel(), want, rtol=1e-12,
                                   atol=1e-12 * np.abs(want).max())
        want_q = np.asarray(m.q(x[:, k], p, t)).ravel() / sim.ENERGY_SCALE
        np.testing.assert_allclose(np.asarray(got["quad"]).ravel(), want_q, rtol=1e-12,
                                   atol=1e-12 * np.abs(want_q).max())


def test_buffered_refuses_inputs_of_the_wrong_count_or_size():
    x = ca.SX.sym("x", 3)
    b = Buffered(ca.Function("f", [x], [2 * x]))
    with pytest.raises(ValueError, match="2 values for 3"):
        b.evaluate([1.0, 2.0])
    with pytest.raises(TypeError, match="2 inputs for 1"):
        b.evaluate([1.0, 2.0, 3.0], [4.0])
    b.evaluate([1.0, 2.0, 3.0])  # control: the right size goes through
    np.testing.assert_array_equal(b.out(0).ravel(), [2.0, 4.0, 6.0])
