"""The parameter-only parts of a model function, evaluated once per run.

A run's right-hand side is evaluated thousands of times with the same parameters; the parts
of its graph that depend on them alone (the fingers' geometric factors, the tables' steps,
the mass sums) need computing once. ``lift`` splits an expression in two with CasADi's
``extract_parametric``: the expression in terms of an extended parameter vector, and that
vector as a function of the parameters.
"""

from __future__ import annotations

import casadi as ca


def lift(exprs: list[ca.SX], p: ca.SX) -> tuple[list[ca.SX], ca.SX, ca.SX]:
    """``exprs`` (functions of ``p`` and other symbols) rewritten as functions of
    ``pe = [p; e]``, where ``e`` are the parameter-only subexpressions: returns (the rewritten
    expressions, the symbol ``pe``, and ``pe`` as an expression of ``p``). Substituting the
    third for the second gives ``exprs`` back, operation for operation."""
    ret, symbols, parametric = ca.extract_parametric(list(exprs), p)
    return list(ret), ca.vertcat(p, *symbols), ca.vertcat(p, *parametric)
