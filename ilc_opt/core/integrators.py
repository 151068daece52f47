"""Fixed-step discretisation of continuous dynamics as CasADi SX expressions.

Given continuous dynamics ``dx/dt = f(x, u, w, p)`` with inputs held constant over a
sample (zero-order hold), return the symbolic expression of ``x_{k+1} = F(x_k, u_k, w_k, p)``.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca

from ..errors import ValueRangeError

__all__ = ["METHODS", "discretize"]

METHODS = ("rk4", "euler")


def discretize(
    f: Callable[[ca.SX], ca.SX],
    x: ca.SX,
    dt: float,
    method: str = "rk4",
    substeps: int = 1,
) -> ca.SX:
    """Symbolic one-sample map of ``dx/dt = f(x)`` (inputs are free symbols inside ``f``).

    Parameters
    ----------
    f : callable
        Maps a state expression to its time derivative (closure over u, w, p).
    x : SX
        State symbol.
    dt : float
        Sample time [s]; split into ``substeps`` equal steps of length h = dt/substeps.
    method : {"rk4", "euler"}
        Classical 4th-order Runge–Kutta, x+ = x + h/6 (k1 + 2k2 + 2k3 + k4), or explicit
        Euler, x+ = x + h f(x) (thesis 5.4).
    """
    if method not in METHODS:
        raise ValueRangeError(f"method: expected one of {METHODS}, got {method!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueRangeError(f"substeps: expected a positive integer, got {substeps!r}")
    h = dt / int(substeps)
    xk = x
    for _ in range(int(substeps)):
        if method == "euler":
            xk = xk + h * f(xk)
        else:
            k1 = f(xk)
            k2 = f(xk + h / 2 * k1)
            k3 = f(xk + h / 2 * k2)
            k4 = f(xk + h * k3)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return xk
