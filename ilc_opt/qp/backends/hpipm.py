"""HPIPM backend: the stage-ordered QP solved by HPIPM's Riccati-based interior point.

The QP is mapped onto HPIPM's OCP QP by :class:`~ilc_opt.qp.ocp_layout.OcpLayout` (set up
once per pattern, refilled per solve) and solved through the ctypes binding
:mod:`ilc_opt.qp.hpipm_lib`. Each iteration costs one Riccati recursion, ``O(N (nx+nu)^3)``,
instead of a sparse factorisation of the whole KKT matrix.
"""

from __future__ import annotations

import time
from typing import Any, cast

import numpy as np

from ...errors import SolverError
from ..hpipm_lib import HPIPM_STATUS
from ..ocp_layout import OcpLayout
from .base import QPData, Solution, finite_or_none

__all__ = ["HPIPMBackend"]


class HPIPMBackend:
    """HPIPM (``d_ocp_qp_ipm``) on a QP with stage layout (``N``, ``nx``, ``nu``).

    Parameters
    ----------
    mode : {'robust', 'balance', 'speed', 'speed_abs'}
        HPIPM's preset. ROBUST (relative formulation, all safeguards) is the default:
        on the bench QPs after the first trial BALANCE stalled in stationarity (60
        iterations at N = 200, 37 at N = 500) where ROBUST took 12 and 14, and at
        N = 2000 ROBUST took the same 5 iterations in 25 % less time.
    tol : float
        Tolerance on HPIPM's equality and inequality residuals (infinity norms, absolute)
        and, times ``max(1, ||q||_inf, max |P_ij|)``, on its stationarity residual (HPIPM's
        residuals are absolute; a fixed 1e-10 could not be reached on QPs with ``|q| ~ 70``
        and stalled at 8e-9 to the iteration cap).
    tol_comp : float
        Tolerance on the complementarity (absolute, ``max t_i lam_i``). It is tighter than
        ``tol`` because it decides how close an active bound is approached: on the
        ill-conditioned NOILC QPs (R ~ 1e-4) 1e-10 left active inputs ~1e-5 relative off
        the optimum, 1e-12 reached 1e-8.
    mu0 : float
        Initial barrier parameter. Measured with ``tol_comp = 1e-12``: on the N = 2000
        bench QP HPIPM's default took 11 iterations, ``mu0`` = 1e-2..1 took 6; on the
        small random QPs of the tests 1e-2 took 16-60, 1 took 11-13. None: HPIPM's
        preset.
    iter_max : int
        Iteration cap. HPIPM has no infeasibility detection: an infeasible or badly
        posed QP ends at this cap or at HPIPM's minimum step, reported as not solved,
        and the solver chain falls back to a solver with a certificate.
    args : dict
        Further ``d_ocp_qp_ipm_arg_set`` fields (``reg_prim``, ``pred_corr``,
        ``warm_start``...). Warm starting from the previous trial's solution (which stays
        in the solution struct) gave no gain on the bench trials at N = 2000 (iterations
        6, 6, 5, 5, 5 cold; the same with ``warm_start=1``; 7, 6, 4, 4, 4 with 2 and no
        faster), so solves start cold by default.
    """

    name = "hpipm"

    def __init__(self, mode: str = "robust", tol: float = 1e-10, tol_comp: float = 1e-12,
                 mu0: float | None = 1.0, iter_max: int = 60, **args: Any) -> None:
        self.mode = mode
        self.tol = float(tol)
        self.args = {"iter_max": int(iter_max), "tol_eq": tol, "tol_ineq": tol,
                     "tol_comp": tol_comp, **({} if mu0 is None else {"mu0": mu0}), **args}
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
        self._set_tol_stat(qp)
        return time.perf_counter() - t0

    def update(self, qp: QPData) -> float:
        if self._layout is None or self._pattern is not qp.pattern:
            raise SolverError("HPIPM backend: update() needs setup() on the same pattern first",
                              solver=self.name)
        t0 = time.perf_counter()
        self._layout.fill(self._ocp, qp)
        self._qp = qp
        self._set_tol_stat(qp)
        return time.perf_counter() - t0

    def _set_tol_stat(self, qp: QPData) -> None:
        if "tol_stat" in self.args:
            return
        scale = max(1.0, float(np.abs(qp.q).max(initial=0.0)),
                    float(np.abs(qp.P.data).max(initial=0.0)))
        self._ocp.set_arg(reset_workspace=False, tol_stat=self.tol * scale)

    def solve(self) -> Solution:
        t0 = time.perf_counter()
        layout = cast(OcpLayout, self._layout)  # after setup()
        code, it, res = self._ocp.solve()
        x, y = layout.extract(self._ocp, self._qp)
        dt = time.perf_counter() - t0
        status = HPIPM_STATUS.get(code, f"status {code}")
        solved = code == 0
        info = {f"res_{k}": v for k, v in res.items()}
        info["augmented_states"] = int(layout.nw.sum())
        return Solution(finite_or_none(x) if solved or code == 1 else None, finite_or_none(y),
                        status, it, dt, solved, False, info)
