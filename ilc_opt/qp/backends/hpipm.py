"""HPIPM backend: the stage-ordered QP solved by HPIPM's Riccati-based interior point.

The QP is mapped onto HPIPM's OCP QP by :class:`~ilc_opt.qp.ocp_layout.OcpLayout` (set up
once per pattern, refilled per solve) and solved through the ctypes binding
:mod:`ilc_opt.qp.hpipm_lib`. Each iteration costs one Riccati recursion, ``O(N (nx+nu)^3)``,
instead of a sparse factorisation of the whole KKT matrix.
"""

from __future__ import annotations

from typing import Any

from ...errors import SolverError
from ..hpipm_lib import HPIPM_STATUS, OcpQP, load
from ..ocp_data import OcpBuffers
from ..ocp_layout import OcpLayout
from .base import BackendEntry, Certifies, QPData
from .stage import StageBackend, stationarity_scale

__all__ = ["ENTRY", "HPIPMBackend"]


class HPIPMBackend(StageBackend):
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
        posed QP ends at this cap or at HPIPM's minimum step, reported as not solved;
        the solver front end then reads a certificate of infeasibility from the
        multipliers (:class:`~ilc_opt.qp.solvers.QPSolver`) or falls back.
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
        super().__init__()
        self.mode = mode
        self.tol = float(tol)
        self.args = {"iter_max": int(iter_max), "tol_eq": tol, "tol_ineq": tol,
                     "tol_comp": tol_comp, **({} if mu0 is None else {"mu0": mu0}), **args}

    def _new_ocp(self, layout: OcpLayout) -> OcpBuffers:
        ocp = layout.new_ocp(lambda dims: OcpQP(dims, mode=self.mode))
        ocp.set_arg(**self.args)
        return ocp

    def _filled(self, qp: QPData, new: bool) -> None:
        if "tol_stat" not in self.args:
            self._ocp.set_arg(reset_workspace=False,
                              tol_stat=self.tol * stationarity_scale(qp))

    def _run(self) -> tuple[int, str, int, dict[str, Any]]:
        code, it, res = self._ocp.solve()
        info: dict[str, Any] = {f"res_{k}": v for k, v in res.items()}
        return code, HPIPM_STATUS.get(code, f"status {code}"), it, info


def unavailable() -> str | None:
    """None when HPIPM's library loads from the installed casadi, else why not."""
    try:
        load()
    except SolverError as exc:
        return str(exc)
    return None


#: after ``riccati_ipm`` for a QP with stage layout; no infeasibility detection
ENTRY = BackendEntry("hpipm", HPIPMBackend, unavailable,
                     Certifies(structure="stage", tolerance=1e-8), rank=1)
