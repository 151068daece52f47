"""What every QP backend shares: the problem it reads, the solution it returns, row splits.

All backends solve the OSQP-form problem

    minimise 1/2 z'Pz + q'z   subject to   l <= A z <= u,

with ``P`` the upper triangle (CSC), and return a :class:`Solution` whose dual ``y`` follows
OSQP's convention: ``P z + q + A'y = 0`` at the optimum, ``y_i >= 0`` when row i is at its
upper bound, ``y_i <= 0`` at its lower bound, ``y_i = 0`` when inactive (equality rows any
sign). Backends whose solver uses another form convert their multipliers to this one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp

__all__ = ["Backend", "QPData", "Solution", "finite_or_none", "split_rows"]


class QPData(Protocol):
    """What a backend needs: P (upper CSC), q, A (CSC), l, u and a pattern token.

    A stage-ordered QP (:class:`~ilc_opt.qp.builder.NormOptimalQP`) also has ``N``, ``nx``
    and ``nu``, which the HPIPM backend uses to map it onto stages."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    pattern: object


@dataclass
class Solution:
    """What a backend's :meth:`Backend.solve` returns.

    Attributes
    ----------
    x : ndarray or None
        Primal solution (None when the solver produced none or a non-finite one).
    y : ndarray or None
        Row multipliers in OSQP's sign convention (see the module docstring).
    status : str
        The solver's own status text.
    iterations : int
    solve_time : float
        Wall-clock seconds of the solve call(s), measured here.
    solved : bool
        The solver claims success (the caller still checks the KKT residuals).
    infeasible : bool
        The solver claims primal infeasibility.
    info : dict
        Backend-specific details (e.g. OSQP's polish status, HPIPM's own residuals).
    """

    x: np.ndarray | None
    y: np.ndarray | None
    status: str
    iterations: int = 0
    solve_time: float = 0.0
    solved: bool = False
    infeasible: bool = False
    info: dict[str, Any] = field(default_factory=dict)


class Backend(Protocol):
    """Common interface of the solver backends.

    ``setup`` prepares a new pattern, ``update`` refills the values of the same pattern
    (backends without a persistent state simply set up again); both return seconds."""

    name: str

    def setup(self, qp: QPData) -> float: ...

    def update(self, qp: QPData) -> float: ...

    def solve(self) -> Solution: ...


def split_rows(l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row indices of ``l <= Az <= u`` that are equalities, finite upper bounds (non-equality)
    and finite lower bounds (non-equality); a two-sided row is in both of the last two."""
    fl, fu = np.isfinite(l), np.isfinite(u)
    eq_m = fl & fu & (l == u)
    return np.flatnonzero(eq_m), np.flatnonzero(fu & ~eq_m), np.flatnonzero(fl & ~eq_m)


def finite_or_none(x: object) -> np.ndarray | None:
    """``x`` as a float array, or None if missing or not finite."""
    if x is None:
        return None
    a = np.array(x, dtype=float)
    return a if a.size == 0 or np.all(np.isfinite(a)) else None
