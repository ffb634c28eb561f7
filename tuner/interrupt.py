"""Ctrl-C that stops the work, whatever CasADi does with it.

CasADi catches a ``KeyboardInterrupt`` raised while it runs: CVODES then fails with
``CV_RHSFUNC_FAIL`` (a ``RuntimeError``, which ``model.simulate`` turns into a
``SimulationError``: a sweep stored the trial as a penalty run), IPOPT ends with
``NonIpopt_Exception_Thrown`` or ``Invalid_Number_Detected`` (a fit tried its fallback), and an
interrupt inside CasADi's argument conversion even returns a symbolic result (a ``TypeError``
later). So the SIGINT handler here records the signal first, and raises only inside an
``interruptible()`` block (the simulations and solves). Code that catches a CasADi failure
calls ``check()`` (or ``reraise_if_interrupted``) to turn it back into the interrupt; outside
``interruptible()`` (journal writes, result files) the signal waits for the next check.
An exception that leaves an ``interruptible()`` block after a SIGINT is the interrupt.
CasADi's own lines about the swallowed interrupt are kept off stderr."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

EXIT_CODE = 130  # 128 + SIGINT, the shell's convention


class Interrupted(KeyboardInterrupt):
    """The user asked to stop; the message says what was kept (printed on one line)."""


_state = {"pending": False, "armed": False}


def requested() -> bool:
    """Whether a SIGINT arrived (since ``install`` or ``reset``)."""
    return _state["pending"]


def reset() -> None:
    _state["pending"] = False


def check(what: str = "") -> None:
    """Raise ``Interrupted`` if a SIGINT arrived."""
    if _state["pending"]:
        raise Interrupted(what)


def reraise_if_interrupted(exc: BaseException) -> None:
    """Call in an ``except`` of a CasADi failure: the interrupt it hid, if that was it."""
    if _state["pending"] and not isinstance(exc, KeyboardInterrupt):
        raise Interrupted("") from None


def _handler(signum: int, frame: Any) -> None:
    _state["pending"] = True
    if _state["armed"]:
        raise Interrupted("")


def install() -> bool:
    """Use this module's SIGINT handler in this process (the main thread only; a forked child
    inherits it). Returns False where signals cannot be handled (another thread)."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, _handler)
    return True


@contextlib.contextmanager
def handling() -> Iterator[None]:
    """This module's SIGINT handler for the block; the previous handler and state restored
    after (a signal the block received does not outlive it: a later ``check`` in the same
    process, e.g. the next test of a test worker, would raise it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old, was = signal.getsignal(signal.SIGINT), dict(_state)
    reset()
    install()
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        _state.update(was)


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """A SIGINT raises ``Interrupted`` at once inside the block (a pending one on entry);
    CasADi's messages about the interrupt it swallowed are kept off stderr."""
    was = _state["armed"]
    check()
    _state["armed"] = True
    err = sys.stderr
    sys.stderr = _QuietAfterInterrupt(err)
    try:
        yield
    except BaseException as exc:
        reraise_if_interrupted(exc)  # a CasADi failure that hid the interrupt
        raise
    finally:
        _state["armed"] = was
        sys.stderr = err
    check()


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A SIGINT waits until the block is done (a file being written, a journal record); then,
    inside ``interruptible()``, it raises."""
    was = _state["armed"]
    _state["armed"] = False
    try:
        yield
    finally:
        _state["armed"] = was
    if was:
        check()


class _QuietAfterInterrupt:
    """stderr, silent once interrupted: CasADi then prints what it caught (``rhs failed:
    KeyboardInterrupt``, the CVODES error, a dump of the function's inputs)."""

    def __init__(self, stream: Any):
        self._stream = stream

    def write(self, text: str) -> int:
        if _state["pending"]:
            return len(text)
        return self._stream.write(text)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)
