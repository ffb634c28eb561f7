"""Ctrl-C inside CasADi: CVODES and IPOPT swallow a KeyboardInterrupt (a solver failure
instead); ``tuner.interrupt`` turns it back into the interrupt, promptly and quietly."""

from __future__ import annotations

import io
import os
import signal
import sys
import threading
import time

import casadi as ca
import pytest

from tuner import interrupt


def _slow_integrator() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.integrator("slow", "cvodes", {"x": x, "ode": ca.vertcat(x[1], -1e3 * x[0])}, 0.0,
                         [float(k) for k in range(1, 3000)],
                         {"max_num_steps": 10**8, "reltol": 1e-12, "abstol": 1e-12})


def _sigint_in(delay_s: float) -> threading.Timer:
    t = threading.Timer(delay_s, lambda: os.kill(os.getpid(), signal.SIGINT))
    t.start()
    return t


def test_control_cvodes_swallows_a_plain_keyboard_interrupt():
    """The upstream behaviour this module exists for (a control: no tuner code involved).
    Whichever of CVODES's calls sees the interrupt fails: the right-hand side's, usually, or
    the Jacobian's (its setup)."""
    F = _slow_integrator()
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    err, sys.stderr = sys.stderr, io.StringIO()
    try:
        _sigint_in(0.2)
        with pytest.raises(RuntimeError, match=r"CV_(RHSFUNC|LSETUP|JACFUNC)_FAIL"):
            F(x0=[1.0, 0.0])
    finally:
        sys.stderr = err
        signal.signal(signal.SIGINT, old)


def test_sigint_in_cvodes_raises_interrupted_quietly(capsys):
    F = _slow_integrator()
    with interrupt.handling():
        _sigint_in(0.2)
        t0 = time.monotonic()
        with pytest.raises(interrupt.Interrupted), interrupt.interruptible():
            try:
                F(x0=[1.0, 0.0])
            except RuntimeError:  # what model.simulate turns into a SimulationError
                raise ValueError("a penalty run, if the interrupt were lost") from None
        assert time.monotonic() - t0 < 1.5
        assert interrupt.requested()
    assert "KeyboardInterrupt" not in capsys.readouterr().err  # CasADi's own lines dropped


def test_sigint_outside_interruptible_waits_for_the_next_check():
    with interrupt.handling():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs: recorded, nothing raised here
        assert interrupt.requested()
        with pytest.raises(interrupt.Interrupted):
            interrupt.check()
        with pytest.raises(interrupt.Interrupted), interrupt.interruptible():
            pass  # entering an interruptible block with the signal pending
    assert signal.getsignal(signal.SIGINT) is not interrupt._handler  # restored
    assert not interrupt.requested()  # the block's signal does not outlive it
    interrupt.check()  # (a later solve in this process is not stopped by it)


def test_deferred_block_finishes_then_raises():
    done = []
    with interrupt.handling(), pytest.raises(interrupt.Interrupted), \
            interrupt.interruptible():
        with interrupt.deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            done.append("written")  # e.g. a journal record: not cut in half
        done.append("not reached")
    assert done == ["written"]
