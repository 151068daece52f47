"""Clarabel interior-point backend (fresh setup per solve)."""

from __future__ import annotations

import time
from typing import Any, cast

import numpy as np
import scipy.sparse as sp

from .base import (
    BackendEntry,
    Certifies,
    QPData,
    Solution,
    finite_or_none,
    needs_module,
    split_rows,
)

__all__ = ["ENTRY", "ClarabelBackend"]


class ClarabelBackend:
    """Clarabel through its own Python API.

    Clarabel solves ``A_k z + s = b, s in K``: equality rows go to the zero cone, finite
    upper bounds as ``a'z + s = u`` and finite lower bounds as ``-a'z + s = -l`` to the
    non-negative cone. Its cone duals ``w`` (``P z + q + A_k'w = 0``) give OSQP's ``y`` as
    ``w_eq``, ``+w_up`` and ``-w_lo`` summed per row. Tolerances are Clarabel's (1e-8);
    ``settings`` overrides any ``clarabel.DefaultSettings`` attribute.
    """

    name = "clarabel"

    def __init__(self, max_iter: int = 200, verbose: bool = False, **settings: Any) -> None:
        self.settings = dict(max_iter=int(max_iter), verbose=bool(verbose), **settings)
        self._data: tuple | None = None

    def setup(self, qp: QPData) -> float:
        import clarabel

        t0 = time.perf_counter()
        A = qp.A.tocsr()
        eq, up, lo = split_rows(qp.l, qp.u)
        Ak = sp.vstack([A[eq], A[up], -A[lo]], format="csc")
        b = np.concatenate([qp.u[eq], qp.u[up], -qp.l[lo]])
        cones = []
        if eq.size:
            cones.append(clarabel.ZeroConeT(int(eq.size)))
        if up.size + lo.size:
            cones.append(clarabel.NonnegativeConeT(int(up.size + lo.size)))
        st = clarabel.DefaultSettings()
        for k, v in self.settings.items():
            setattr(st, k, v)
        self._data = (sp.csc_matrix(qp.P), np.array(qp.q), Ak, b, cones, st,
                      (eq, up, lo, A.shape[0]))
        return time.perf_counter() - t0

    update = setup

    def solve(self) -> Solution:
        import clarabel

        P, q, A, b, cones, st, (eq, up, lo, m) = cast(tuple, self._data)  # after setup()
        t0 = time.perf_counter()
        sol = clarabel.DefaultSolver(P, q, A, b, cones, st).solve()
        dt = time.perf_counter() - t0
        S = clarabel.SolverStatus
        solved = sol.status in (S.Solved, S.AlmostSolved)
        infeasible = sol.status in (S.PrimalInfeasible, S.AlmostPrimalInfeasible)
        x = finite_or_none(sol.x) if solved else None
        y = None
        w = finite_or_none(sol.z)
        if x is not None and w is not None:
            y = np.zeros(m)
            ne, nu_ = eq.size, up.size
            y[eq] += w[:ne]
            y[up] += w[ne:ne + nu_]
            y[lo] -= w[ne + nu_:]
        return Solution(x, y, str(sol.status), int(sol.iterations), dt, solved, infeasible,
                        {"almost": sol.status == S.AlmostSolved})


#: the last interior point of ``solver="auto"``, with an infeasibility certificate
ENTRY = BackendEntry("clarabel", ClarabelBackend, needs_module("clarabel"),
                     Certifies(infeasibility=True, tolerance=1e-7), rank=3)
