"""PIQP proximal interior-point backend (sparse, fresh setup per solve)."""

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

__all__ = ["ENTRY", "PIQPBackend"]


class PIQPBackend:
    """PIQP with ``A_e z = b`` for the equality rows and ``h_l <= G z <= h_u`` for the rest.

    PIQP's multipliers ``y`` (equalities) and ``z_u - z_l`` (inequalities) are OSQP's ``y``.
    PIQP's own defaults (1e-8 / 1e-9) stall on the long cable-equality problems (max
    iterations after 250); 1e-7 / 1e-8 converge in a few iterations there."""

    name = "piqp"

    def __init__(
        self,
        eps_abs: float = 1e-7,
        eps_rel: float = 1e-8,
        max_iter: int = 500,
        verbose: bool = False,
        **settings: Any,
    ) -> None:
        self.settings = dict(eps_abs=eps_abs, eps_rel=eps_rel, max_iter=int(max_iter),
                             verbose=bool(verbose), **settings)
        self._data: tuple | None = None

    def setup(self, qp: QPData) -> float:
        t0 = time.perf_counter()
        A = qp.A.tocsr()
        eq, _, _ = split_rows(qp.l, qp.u)
        ineq = np.setdiff1d(np.flatnonzero(np.isfinite(qp.l) | np.isfinite(qp.u)), eq)
        self._data = (
            sp.csc_matrix(qp.P), np.array(qp.q),
            A[eq].tocsc(), np.array(qp.u[eq]),
            A[ineq].tocsc(), np.array(qp.l[ineq]), np.array(qp.u[ineq]),
            (eq, ineq, A.shape[0]),
        )
        return time.perf_counter() - t0

    update = setup

    def solve(self) -> Solution:
        import piqp

        P, c, Ae, be, G, hl, hu, (eq, ineq, m) = cast(tuple, self._data)  # after setup()
        t0 = time.perf_counter()
        s = piqp.SparseSolver()
        for k, v in self.settings.items():
            setattr(s.settings, k, v)
        s.setup(P, c, Ae, be, G, hl, hu)
        st = s.solve()
        dt = time.perf_counter() - t0
        solved = st == piqp.PIQP_SOLVED
        infeasible = st == piqp.PIQP_PRIMAL_INFEASIBLE
        r = s.result
        x = finite_or_none(r.x) if solved else None
        y = None
        if x is not None:
            y = np.zeros(m)
            y[eq] = np.asarray(r.y)
            y[ineq] = np.asarray(r.z_u) - np.asarray(r.z_l)
            y = finite_or_none(y)
        return Solution(x, y, getattr(st, "name", str(st)), int(r.info.iter), dt, solved,
                        infeasible, {})


#: before Clarabel in ``solver="auto"`` (measured: ~4x faster at N = 8000), with an
#: infeasibility certificate
ENTRY = BackendEntry("piqp", PIQPBackend, needs_module("piqp"),
                     Certifies(infeasibility=True, tolerance=1e-6), rank=2)
