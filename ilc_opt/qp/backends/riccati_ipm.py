"""Riccati-IPM backend: the stage-ordered QP solved by the project's own compiled interior
point (:mod:`ilc_opt.qp.riccati_ipm`).

The QP is mapped onto stages by :class:`~ilc_opt.qp.ocp_layout.OcpLayout` exactly as for
HPIPM (set up once per pattern, refilled per solve); the solver reads those buffers in
place. Each iteration costs one Riccati factorisation and two substitutions,
``O(N (nx + nu)^3)``; a solve on the last active set (tried first) one factorisation in
all.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from ..riccati_ipm import RIPM_STATUS, RiccatiIpm, ripm_available
from .base import BackendEntry, Certifies, QPData
from .stage import StageBackend, stationarity_scale

__all__ = ["ENTRY", "RiccatiIpmBackend"]


class RiccatiIpmBackend(StageBackend):
    """The compiled Riccati interior point on a QP with stage layout (``N``, ``nx``, ``nu``).

    Parameters
    ----------
    tol : float
        Tolerance on the dynamics and inequality residuals (infinity norms, absolute) and,
        times ``max(1, ||q||_inf, max |P_ij|)``, on the stationarity residual.
    tol_comp : float
        Tolerance on the complementarity ``max lambda_i t_i`` (absolute): it decides how
        closely an active bound is approached. On the ill-conditioned NOILC QP of the tests
        (R ~ 1e-4, every input boxed, optimal cost 2.3e-4) 1e-12 left the cost 6e-8 above
        the optimum, 1e-14 reached 3e-10 at one more iteration; on the bench QPs 1e-14
        costs 0-1 iteration.
    mu0 : float
        Initial barrier parameter (``lambda = mu0 / t`` at the start). Measured on the bench
        QPs (trials 0-2 at N = 120, 240, 500, 2000 and 8000): 1 took 17/12/11, 14/15/13,
        13/14/16, 6/6/6 and 6/5/5 iterations, 0.01 took 15/11/9, 12/13/12, 11/12/14, 5/5/4
        and 4/4/4 (1e-3: 3-4 at N = 8000 but 18 at N = 120).
    iter_max : int
        Iteration cap (there is no infeasibility certificate: an infeasible QP ends here or
        at the minimum step, reported as not solved, and the chain falls back).
    guess : bool
        First solve on the active set of this pattern's last solution
        (:meth:`~ilc_opt.qp.riccati_ipm.RiccatiIpm.solve_on`; on a new pattern: no row
        active), accepted only if it is the QP's optimum, else the interior point. The
        record's ``extra["path"]`` says which (``"active_set"`` or ``"interior_point"``,
        with ``guess_status`` when a guess was refused). On the bench QP (only the
        docking equalities bind) an update then costs one factorisation and one or two
        substitutions; where the binding rows change every trial the refused guess costs
        about one interior-point iteration per round.
    corrections : int
        Refused guesses corrected and solved again, at most this many times (an
        active-set step each: one factorisation).
    **args
        Further arguments of :meth:`~ilc_opt.qp.riccati_ipm.RiccatiIpm.solve` (``thr``,
        ``tau``, ``alpha_min``, ``delta``).
    """

    name = "riccati_ipm"

    def __init__(self, tol: float = 1e-10, tol_comp: float = 1e-14, mu0: float = 1e-2,
                 iter_max: int = 60, guess: bool = True, corrections: int = 2,
                 **args: Any) -> None:
        super().__init__()
        self.tol, self.tol_comp = float(tol), float(tol_comp)
        self.guess, self.corrections = bool(guess), int(corrections)
        self.args = {"mu0": float(mu0), "iter_max": int(iter_max), **args}
        self._ipm: RiccatiIpm | None = None
        self._active: np.ndarray | None = None

    def _filled(self, qp: QPData, new: bool) -> None:
        if new:
            self._ipm = RiccatiIpm(self._ocp)
            self._active = np.zeros(self._ipm.n_rows, dtype=np.int8)

    def _run(self) -> tuple[int, str, int, dict[str, Any]]:
        ipm = cast(RiccatiIpm, self._ipm)  # after setup()
        tols: dict[str, Any] = {"tol_stat": self.tol * stationarity_scale(self._qp),
                                "tol_eq": self.tol, "tol_ineq": self.tol}
        guessed: dict[str, Any] = {}
        if self.guess and self._active is not None:
            code, it, info = ipm.solve_on(self._active, delta=self.args.get("delta", 1e-8),
                                          rounds=self.corrections, **tols)
            if code == 0:
                self._active = ipm.last_guess
                info["path"] = "active_set"
                info["active_rows"] = int(np.count_nonzero(self._active))
                return code, RIPM_STATUS[0], it, info
            guessed = {"guess_status": RIPM_STATUS.get(code, f"status {code}"),
                       "guess_iterations": it, "guess_rows_failed": info.get("rows", 0),
                       "guess_corrections": info["corrections"]}
        code, it, info = ipm.solve(tol_comp=self.tol_comp, **tols, **self.args)
        if code == 0:
            self._active = ipm.active_set()
        info.update(path="interior_point", **guessed)
        return code, RIPM_STATUS.get(code, f"status {code}"), it, info


def unavailable() -> str | None:
    """None when the solver compiles and loads here and compiling is allowed
    (:func:`~ilc_opt.qp.riccati_ipm.ripm_available`), else why not."""
    if ripm_available():
        return None
    return "QP solver 'riccati_ipm' needs a C compiler (and ILC_OPT_CODEGEN not 0)"


#: first in ``solver="auto"`` for a QP with stage layout; no infeasibility certificate
ENTRY = BackendEntry("riccati_ipm", RiccatiIpmBackend, unavailable,
                     Certifies(structure="stage", tolerance=1e-8), rank=0)
