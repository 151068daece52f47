"""OSQP 1.x backend: set up once per pattern, updated in place, warm-started, with a
progress test that stops a stalled ADMM early."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ...errors import SolverError
from .base import BackendEntry, Certifies, QPData, Solution, finite_or_none, needs_module

__all__ = ["ENTRY", "OSQPBackend"]


class OSQPBackend:
    """OSQP, set up once per pattern and updated in place.

    Parameters
    ----------
    eps_abs, eps_rel : float
        Termination tolerances (default 1e-5: OSQP's 1e-3 leaves violations ~5e-3).
    max_iter : int
        Total iteration cap (default 20 000).
    polish : bool
        Solution polishing (an active-set refinement; on by default).
    warm_start : bool
        Start each solve from the previous iterate.
    progress_chunk : int
        The solve runs in chunks of this many iterations (0: one call); after each chunk
        that ended at the chunk's limit the largest of OSQP's primal and dual residuals
        must have fallen to ``stall_ratio`` times the best earlier value, else the solve
        stops with status ``"stalled"``. ADMM converges linearly, so a chunk of 1000
        iterations that does not halve the residual means tens of thousands more would be
        needed — this is how a stalled solve ends in seconds instead of 100 000 iterations.
    stall_ratio : float
        See ``progress_chunk``.
    settings : dict
        Further OSQP settings passed through; they override :attr:`DEFAULTS`.

    Notes
    -----
    :attr:`DEFAULTS` differ from OSQP's own for speed on the stage-ordered NOILC QPs
    (docs/performance.md): ``scaling=6`` Ruiz passes (every ``update(Px=, Ax=)`` re-runs the
    scaling; 10 passes took 65-135 warm iterations on the inspection QP at N = 8000, 6
    passes 30-40, 3 passes stalled on a stress case) and ``check_termination=5``.
    """

    name = "osqp"
    #: solver settings used unless overridden (see Notes)
    DEFAULTS: dict[str, Any] = {"polish_refine_iter": 10, "scaling": 6, "check_termination": 5}

    def __init__(
        self,
        eps_abs: float = 1e-5,
        eps_rel: float = 1e-5,
        max_iter: int = 20_000,
        polish: bool = True,
        warm_start: bool = True,
        verbose: bool = False,
        time_limit: float | None = None,
        progress_chunk: int = 1000,
        stall_ratio: float = 0.5,
        **settings: Any,
    ) -> None:
        if time_limit is not None:
            settings["time_limit"] = float(time_limit)
        self.settings = {
            **self.DEFAULTS,
            "eps_abs": float(eps_abs),
            "eps_rel": float(eps_rel),
            "max_iter": int(max_iter),
            "polishing": bool(polish),
            "warm_starting": bool(warm_start),
            "verbose": bool(verbose),
            **settings,
        }
        self.max_iter = int(self.settings["max_iter"])
        self.progress_chunk = int(progress_chunk)
        self.stall_ratio = float(stall_ratio)
        self._solver: Any = None
        self._pattern: object = None

    @property
    def is_setup(self) -> bool:
        return self._solver is not None

    def _chunked(self) -> bool:
        return (0 < self.progress_chunk < self.max_iter
                and bool(self.settings.get("warm_starting", True)))

    def setup(self, qp: QPData) -> float:
        import osqp

        t0 = time.perf_counter()
        s = osqp.OSQP()
        st = dict(self.settings)
        if self._chunked():
            st["max_iter"] = self.progress_chunk
        s.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **st)
        self._solver = s
        self._pattern = qp.pattern
        return time.perf_counter() - t0

    def update(self, qp: QPData) -> float:
        if self._solver is None or self._pattern is not qp.pattern:
            raise SolverError(
                "OSQP backend: update() needs setup() on the same pattern first",
                solver=self.name,
            )
        t0 = time.perf_counter()
        self._solver.update(q=qp.q, l=qp.l, u=qp.u, Px=qp.P.data, Ax=qp.A.data)
        return time.perf_counter() - t0

    def warm_start(self, x: np.ndarray | None = None, y: np.ndarray | None = None) -> None:
        """Set the initial iterate of the next solve (e.g. zeros)."""
        if self._solver is not None:
            self._solver.warm_start(x=x, y=y)

    def solve(self) -> Solution:
        import osqp

        S = osqp.SolverStatus
        t0 = time.perf_counter()
        total, best, chunks, stalled = 0, np.inf, 0, False
        while True:
            remaining = self.max_iter - total
            last = True
            if self._chunked():
                last = remaining <= self.progress_chunk
                self._solver.update_settings(max_iter=min(self.progress_chunk, remaining))
            res = self._solver.solve(raise_error=False)
            total += int(res.info.iter)
            chunks += 1
            st = res.info.status_val
            if st == S.OSQP_SIGINT:  # OSQP caught the Ctrl-C: pass it on
                raise KeyboardInterrupt
            if not self._chunked() or st != S.OSQP_MAX_ITER_REACHED or last:
                break
            r = max(float(res.info.prim_res), float(res.info.dual_res))
            if np.isfinite(best) and r > self.stall_ratio * best:
                stalled = True
                break
            best = min(best, r)
        dt = time.perf_counter() - t0
        solved = st == S.OSQP_SOLVED
        infeasible = st in (S.OSQP_PRIMAL_INFEASIBLE, S.OSQP_PRIMAL_INFEASIBLE_INACCURATE)
        status = "stalled (no progress over a chunk; " + str(res.info.status) + ")" \
            if stalled else str(res.info.status)
        info = {"polish": int(res.info.status_polish), "rho_updates": int(res.info.rho_updates),
                "osqp_run_time": float(res.info.run_time), "chunks": chunks,
                "prim_res": float(res.info.prim_res), "dual_res": float(res.info.dual_res)}
        return Solution(finite_or_none(res.x), finite_or_none(res.y), status, total, dt,
                        solved, infeasible, info)


#: not ranked in ``solver="auto"`` (on the ill-conditioned NOILC QPs it reported "solved"
#: 2e-3 away from the optimum): only when named, or when nothing ranked is installed
ENTRY = BackendEntry("osqp", OSQPBackend, needs_module("osqp"),
                     Certifies(tolerance=1e-4), last_resort=True, tolerances=True)
