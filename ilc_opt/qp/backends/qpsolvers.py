"""Any solver of the ``qpsolvers`` package as a backend: ``solver="qpsolvers:daqp"``."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ...errors import SolverError
from .base import (
    BackendEntry,
    Certifies,
    QPData,
    Solution,
    finite_or_none,
    needs_module,
    split_rows,
)

__all__ = ["ENTRY", "QpsolversBackend", "qpsolvers_installed"]


def qpsolvers_installed() -> tuple[str, ...]:
    """Names of the solvers ``qpsolvers`` finds installed."""
    try:
        import qpsolvers
    except ImportError:
        return ()
    return tuple(qpsolvers.available_solvers)


class QpsolversBackend:
    """A ``qpsolvers`` solver on ``min 1/2 z'Pz + q'z, G z <= h, A_e z = b``.

    ``G = [A_up; -A_lo]``, ``h = [u_up; -l_lo]`` and ``A_e`` the equality rows; ``P`` is
    passed symmetric (dense for qpsolvers' dense solvers). The multipliers ``y`` (equalities)
    and ``z`` (``G`` rows) map to OSQP's ``y`` as ``y_eq``, ``+z_up``, ``-z_lo``.
    qpsolvers has no infeasibility flag, so ``infeasible`` is always False.
    """

    def __init__(self, solver: str, **settings: Any) -> None:
        if solver not in qpsolvers_installed():
            raise SolverError(
                f"qpsolvers solver {solver!r} is not installed; installed: "
                f"{list(qpsolvers_installed())}", solver=f"qpsolvers:{solver}")
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        self.settings = settings
        self._problem: Any = None

    def setup(self, qp: QPData) -> float:
        import qpsolvers

        t0 = time.perf_counter()
        P = sp.csc_matrix(qp.P)
        P = (P + sp.triu(P, 1).T).tocsc()
        A = qp.A.tocsr()
        eq, up, lo = split_rows(qp.l, qp.u)
        G = sp.vstack([A[up], -A[lo]], format="csc")
        h = np.concatenate([qp.u[up], -qp.l[lo]])
        Ae, be = A[eq].tocsc(), np.array(qp.u[eq])
        if self.solver in qpsolvers.dense_solvers:
            P, G, Ae = P.toarray(), G.toarray(), Ae.toarray()
        self._problem = qpsolvers.Problem(P, np.array(qp.q), G if h.size else None,
                                          h if h.size else None, Ae if eq.size else None,
                                          be if eq.size else None)
        self._rows = (eq, up, lo, A.shape[0])
        return time.perf_counter() - t0

    update = setup

    def solve(self) -> Solution:
        import qpsolvers

        eq, up, lo, m = self._rows
        t0 = time.perf_counter()
        sol = qpsolvers.solve_problem(self._problem, solver=self.solver, **self.settings)
        dt = time.perf_counter() - t0
        found = bool(sol.found)
        x = finite_or_none(sol.x) if found else None
        y = None
        if x is not None:
            y = np.zeros(m)
            if eq.size and sol.y is not None:
                y[eq] = sol.y
            if sol.z is not None and (up.size + lo.size):
                y[up] += sol.z[: up.size]
                y[lo] -= sol.z[up.size:]
            y = finite_or_none(y)
        return Solution(x, y, "found" if found else "not found",
                        int(sol.extras.get("iter", 0) or 0) if isinstance(sol.extras, dict) else 0,
                        dt, found, False, {})


#: the family ``'qpsolvers:<solver>'`` (the constructor checks the solver is installed);
#: qpsolvers reports no infeasibility. Its OSQP at qpsolvers' defaults (OSQP's own 1e-3
#: tolerances) returns points the KKT acceptance rejects (residuals 2e-4 to 1e-3 on the
#: conformance QPs).
ENTRY = BackendEntry("qpsolvers", QpsolversBackend, needs_module("qpsolvers"),
                     Certifies(tolerance=1e-4), variants=qpsolvers_installed,
                     variant_certifies={"osqp": Certifies(accepted=False, tolerance=1e-2)})
