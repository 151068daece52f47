"""HPIPM backend: the stage-ordered QP solved by HPIPM's Riccati-based interior point.

The QP is mapped onto HPIPM's OCP QP by :class:`~ilc_opt.qp.ocp_layout.OcpLayout` (set up
once per pattern, refilled per solve) and solved through the ctypes binding
:mod:`ilc_opt.qp.hpipm_lib`. Each iteration costs one Riccati recursion, ``O(N (nx+nu)^3)``,
instead of a sparse factorisation of the whole KKT matrix.
"""

from __future__ import annotations

import time
from typing import Any

from ...errors import SolverError
from ..hpipm_lib import HPIPM_STATUS
from ..ocp_layout import OcpLayout
from .base import QPData, Solution, finite_or_none

__all__ = ["HPIPMBackend"]


class HPIPMBackend:
    """HPIPM (``d_ocp_qp_ipm``) on a QP with stage layout (``N``, ``nx``, ``nu``).

    Parameters
    ----------
    mode : {'balance', 'robust', 'speed', 'speed_abs'}
        HPIPM's preset (BALANCE: relative formulation with the safeguards on).
    tol : float
        Tolerance on HPIPM's stationarity, equality, inequality and complementarity
        residuals (infinity norms, HPIPM's own scaling).
    iter_max : int
        Iteration cap. HPIPM has no infeasibility detection: an infeasible or badly
        posed QP ends at this cap or at HPIPM's minimum step, reported as not solved,
        and the solver chain falls back to a solver with a certificate.
    args : dict
        Further ``d_ocp_qp_ipm_arg_set`` fields (``mu0``, ``reg_prim``, ``pred_corr``...).
    """

    name = "hpipm"

    def __init__(self, mode: str = "balance", tol: float = 1e-10, iter_max: int = 60,
                 **args: Any) -> None:
        self.mode = mode
        self.args = {"iter_max": int(iter_max), "tol_stat": tol, "tol_eq": tol,
                     "tol_ineq": tol, "tol_comp": tol, **args}
        self._layout: OcpLayout | None = None
        self._ocp: Any = None
        self._pattern: object = None
        self._qp: Any = None

    @property
    def is_setup(self) -> bool:
        return self._layout is not None

    def setup(self, qp: QPData) -> float:
        t0 = time.perf_counter()
        self._layout = None
        layout = OcpLayout(qp)
        ocp = layout.new_ocp(self.mode)
        ocp.set_arg(**self.args)
        layout.fill(ocp, qp)
        self._layout, self._ocp, self._pattern, self._qp = layout, ocp, qp.pattern, qp
        return time.perf_counter() - t0

    def update(self, qp: QPData) -> float:
        if self._layout is None or self._pattern is not qp.pattern:
            raise SolverError("HPIPM backend: update() needs setup() on the same pattern first",
                              solver=self.name)
        t0 = time.perf_counter()
        self._layout.fill(self._ocp, qp)
        self._qp = qp
        return time.perf_counter() - t0

    def solve(self) -> Solution:
        t0 = time.perf_counter()
        code, it, res = self._ocp.solve()
        x, y = self._layout.extract(self._ocp, self._qp)
        dt = time.perf_counter() - t0
        status = HPIPM_STATUS.get(code, f"status {code}")
        solved = code == 0
        info = {f"res_{k}": v for k, v in res.items()}
        info["augmented_states"] = int(self._layout.nw.sum())
        return Solution(finite_or_none(x) if solved or code == 1 else None, finite_or_none(y),
                        status, it, dt, solved, False, info)
