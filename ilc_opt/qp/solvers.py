"""QP solver backends (OSQP, Clarabel, PIQP) and the fallback chain (docs/theory/qp.rst).

All backends solve the OSQP-form problem

    minimise 1/2 z'Pz + q'z   subject to   l <= A z <= u,

with ``P`` the upper triangle (CSC). :class:`OSQPBackend` is set up once per sparsity
pattern and afterwards only ``update(q=, l=, u=, Px=, Ax=)`` is called, keeping the
factorisation's symbolic analysis alive and warm-starting from the previous iterate.
The interior-point backends (:class:`ClarabelBackend`, :class:`PIQPBackend`) are set up
for each solve (they cannot warm start); Clarabel receives ``A z + s = b, s in K`` with
equality rows in the zero cone and finite one-sided bounds in the non-negative cone.

:class:`QPSolver` combines a primary backend with an automatic fallback: when the primary
fails, is inaccurate (e.g. "solved inaccurate", max iterations), reports a (possibly false)
primal infeasibility, or returns a solution whose constraint violation exceeds
``violation_tol``, the next backend in the chain solves the same data. Every solve returns
a :class:`SolveRecord` saying which solver produced the result.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError

__all__ = [
    "SolveRecord",
    "QPResult",
    "QPData",
    "Backend",
    "OSQPBackend",
    "ClarabelBackend",
    "PIQPBackend",
    "QPSolver",
    "available_solvers",
    "make_backend",
    "max_violation",
]

_INTERIOR = ("clarabel", "piqp")


def available_solvers() -> tuple[str, ...]:
    """Names of the installed backends, in the default fallback order."""
    return tuple(
        n for n in ("osqp", *_INTERIOR) if importlib.util.find_spec(n) is not None
    )


class QPData(Protocol):
    """What a backend needs: P (upper CSC), q, A (CSC), l, u and a pattern token."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    pattern: object


@dataclass
class SolveRecord:
    """Account of one QP solve.

    ``solver`` produced the accepted solution (or the last attempt if none), ``status``
    is its status string, times are wall-clock seconds measured here, ``objective`` is
    ``1/2 z'Pz + q'z``, ``max_violation`` the largest row violation of the returned
    ``z`` in the unscaled data and ``rel_violation`` the same relative to ``1 + |bound|``
    (the acceptance test). ``attempts`` lists earlier backends of the fallback chain
    that were rejected, with their status and the reason; ``extra`` holds backend details
    (for OSQP ``polish``: 1 polished, 0 not run, -1 failed).
    """

    solver: str
    status: str
    iterations: int = 0
    setup_time: float = 0.0
    update_time: float = 0.0
    solve_time: float = 0.0
    objective: float = float("nan")
    max_violation: float = float("inf")
    rel_violation: float = float("inf")
    accepted: bool = False
    infeasible: bool = False
    reason: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    attempts: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dictionary (JSON-serialisable)."""
        return asdict(self)


@dataclass
class QPResult:
    """Solution ``x`` (None if no backend produced one) and the record."""

    x: np.ndarray | None
    record: SolveRecord

    @property
    def ok(self) -> bool:
        return self.record.accepted

    @property
    def infeasible(self) -> bool:
        return self.record.infeasible


def max_violation(
    A: sp.spmatrix, l: np.ndarray, u: np.ndarray, z: np.ndarray, relative: bool = False
) -> float:
    """``max(0, max_i max(l_i - (Az)_i, (Az)_i - u_i))``; with ``relative`` each row's
    violation is divided by ``1 + |b_i|`` (b_i its finite bound of largest magnitude)."""
    if A.shape[0] == 0:
        return 0.0
    Az = A @ z
    v = np.maximum(l - Az, Az - u)
    if relative:
        scale = 1.0 + np.maximum(np.where(np.isfinite(l), np.abs(l), 0.0),
                                 np.where(np.isfinite(u), np.abs(u), 0.0))
        v = v / scale
    return float(max(0.0, np.max(v)))


def _objective(P: sp.csc_matrix, q: np.ndarray, z: np.ndarray) -> float:
    Pz = P @ z + P.T @ z - P.diagonal() * z
    return float(0.5 * z @ Pz + q @ z)


class Backend(Protocol):
    """Common interface of the solver backends."""

    name: str

    def setup(self, qp: QPData) -> float: ...  # returns seconds

    def update(self, qp: QPData) -> float: ...

    def solve(self) -> tuple[np.ndarray | None, str, int, float, bool, bool, dict]:
        """Return (x, status, iterations, seconds, solved, infeasible, extra info)."""
        ...


# -------------------------------------------------------------------- OSQP
class OSQPBackend:
    """OSQP 1.x, set up once per pattern and updated in place.

    Parameters
    ----------
    eps_abs, eps_rel : float
        Termination tolerances (default 1e-5: OSQP's 1e-3 leaves violations ~5e-3).
    max_iter : int
        Iteration limit (generous by default).
    polish : bool
        Solution polishing (an active-set refinement; on by default).
    warm_start : bool
        Start each solve from the previous iterate.
    settings : dict
        Further OSQP settings passed through (e.g. ``adaptive_rho_interval``); they
        override :attr:`DEFAULTS` (and ``polish``/``warm_start`` given as ``polishing``/
        ``warm_starting``).

    Notes
    -----
    :attr:`DEFAULTS` differ from OSQP's own for speed on the stage-ordered NOILC QPs
    (measured with ``ilc-opt bench`` and ``bench/bench_qp.py``, see docs/performance.md):
    ``scaling=6`` Ruiz passes instead of 10 (the builder already normalises every constraint
    row, and every ``update(Px=, Ax=)`` re-runs the scaling: on the warm-started inspection
    QP at N = 8000, 10 passes took 65-135 ADMM iterations and 3.4-4.5 s per update, 6 passes
    30-40 iterations and ~0.96 s, 3 passes 15-25 iterations and ~0.77 s; but on the heavy
    stress case of ``bench/bench_qp.py`` (rotor polytope and altitude floor at every sample,
    dt = 0.01) 3 passes needed 1750 cold iterations at N = 8000 (31 s) against 445 (8.2 s)
    with 6, so 6 is the balance), and ``check_termination=5`` (the
    residual check costs a fraction of an iteration; checking every 25th stopped up to 20
    iterations late).
    """

    name = "osqp"
    #: solver settings used unless overridden (see Notes)
    DEFAULTS: dict[str, Any] = {"polish_refine_iter": 10, "scaling": 6, "check_termination": 5}

    def __init__(
        self,
        eps_abs: float = 1e-5,
        eps_rel: float = 1e-5,
        max_iter: int = 100_000,
        polish: bool = True,
        warm_start: bool = True,
        verbose: bool = False,
        time_limit: float | None = None,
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
        self._solver: Any = None
        self._pattern: object = None

    @property
    def is_setup(self) -> bool:
        return self._solver is not None

    def setup(self, qp: QPData) -> float:
        import osqp

        t0 = time.perf_counter()
        s = osqp.OSQP()
        s.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **self.settings)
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

    def solve(self) -> tuple[np.ndarray | None, str, int, float, bool, bool, dict]:
        import osqp

        t0 = time.perf_counter()
        res = self._solver.solve(raise_error=False)
        dt = time.perf_counter() - t0
        st = res.info.status_val
        solved = st == osqp.SolverStatus.OSQP_SOLVED
        infeasible = st in (
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
            osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
        )
        x = None if res.x is None or not np.all(np.isfinite(res.x)) else np.array(res.x)
        # status_polish: 1 polished, 0 not tried, -1 failed (e.g. ambiguous active set)
        extra = {"polish": int(res.info.status_polish), "rho_updates": int(res.info.rho_updates),
                 "osqp_run_time": float(res.info.run_time)}
        return x, str(res.info.status), int(res.info.iter), dt, solved, infeasible, extra


# ---------------------------------------------------------------- Clarabel
def _split_rows(A: sp.csc_matrix, l: np.ndarray, u: np.ndarray):
    """Rows of ``l <= Az <= u`` as equalities and one-sided ``<=`` rows."""
    eq = np.flatnonzero(np.isfinite(l) & np.isfinite(u) & (l == u))
    up = np.flatnonzero(np.isfinite(u) & ~(np.isfinite(l) & (l == u)))
    lo = np.flatnonzero(np.isfinite(l) & ~(np.isfinite(u) & (l == u)))
    return eq, up, lo


class ClarabelBackend:
    """Clarabel interior-point solver through its own Python API (fresh setup per solve).

    Tolerances are Clarabel's (1e-8 gap/feasibility by default); ``settings`` overrides
    any ``clarabel.DefaultSettings`` attribute.
    """

    name = "clarabel"

    def __init__(self, max_iter: int = 200, verbose: bool = False, **settings: Any) -> None:
        self.settings = dict(max_iter=int(max_iter), verbose=bool(verbose), **settings)
        self._data: tuple | None = None

    def setup(self, qp: QPData) -> float:
        import clarabel

        t0 = time.perf_counter()
        A = qp.A.tocsr()
        eq, up, lo = _split_rows(qp.A, qp.l, qp.u)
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
        P = sp.csc_matrix(qp.P)
        self._data = (P, np.array(qp.q), Ak, b, cones, st)
        return time.perf_counter() - t0

    update = setup

    def solve(self) -> tuple[np.ndarray | None, str, int, float, bool, bool, dict]:
        import clarabel

        P, q, A, b, cones, st = self._data
        t0 = time.perf_counter()
        solver = clarabel.DefaultSolver(P, q, A, b, cones, st)
        sol = solver.solve()
        dt = time.perf_counter() - t0
        status = str(sol.status)
        S = clarabel.SolverStatus
        solved = sol.status in (S.Solved, S.AlmostSolved)
        infeasible = sol.status in (S.PrimalInfeasible, S.AlmostPrimalInfeasible)
        x = np.array(sol.x) if solved else None
        return x, status, int(sol.iterations), dt, solved, infeasible, {}


# -------------------------------------------------------------------- PIQP
class PIQPBackend:
    """PIQP proximal interior-point solver (sparse), ``h_l <= G z <= h_u`` with the
    equality rows as ``A z = b``; fresh setup per solve.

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
        eq = np.flatnonzero(np.isfinite(qp.l) & (qp.l == qp.u))
        ineq = np.flatnonzero(~(np.isfinite(qp.l) & (qp.l == qp.u))
                              & (np.isfinite(qp.l) | np.isfinite(qp.u)))
        self._data = (
            sp.csc_matrix(qp.P), np.array(qp.q),
            A[eq].tocsc(), np.array(qp.u[eq]),
            A[ineq].tocsc(), np.array(qp.l[ineq]), np.array(qp.u[ineq]),
        )
        return time.perf_counter() - t0

    update = setup

    def solve(self) -> tuple[np.ndarray | None, str, int, float, bool, bool, dict]:
        import piqp

        P, c, Ae, be, G, hl, hu = self._data
        t0 = time.perf_counter()
        s = piqp.SparseSolver()
        for k, v in self.settings.items():
            setattr(s.settings, k, v)
        s.setup(P, c, Ae, be, G, hl, hu)
        st = s.solve()
        dt = time.perf_counter() - t0
        solved = st == piqp.PIQP_SOLVED
        infeasible = st == piqp.PIQP_PRIMAL_INFEASIBLE
        x = np.array(s.result.x) if solved else None
        status = getattr(st, "name", str(st))
        return x, status, int(s.result.info.iter), dt, solved, infeasible, {}


def make_backend(
    name: str, *, eps_abs: float = 1e-5, eps_rel: float = 1e-5, **settings: Any
) -> Backend:
    """Backend by name: 'osqp', 'clarabel' or 'piqp'."""
    key = name.lower()
    if key not in ("osqp", *_INTERIOR):
        raise SolverError(f"unknown QP solver {name!r}; choose from osqp, clarabel, piqp",
                          solver=name)
    if importlib.util.find_spec(key) is None:
        raise SolverError(f"QP solver {name!r} is not installed", solver=name)
    if key == "osqp":
        return OSQPBackend(eps_abs=eps_abs, eps_rel=eps_rel, **settings)
    if key == "clarabel":
        return ClarabelBackend(**settings)
    return PIQPBackend(**settings)


# ------------------------------------------------------------ front end
class QPSolver:
    """A primary backend plus an automatic fallback chain.

    Parameters
    ----------
    solver : {'osqp', 'clarabel', 'piqp'}
        Primary backend.
    fallback : bool or sequence of str
        ``True``: the installed interior-point solvers not already primary (Clarabel,
        then PIQP); ``False``: none; or an explicit list of names.
    eps_abs, eps_rel : float
        OSQP tolerances.
    violation_tol : float
        A "solved" result whose largest relative row violation (``violation / (1 + |bound|)``)
        exceeds this is rejected and the next backend tried. Default ``max(1e-4,
        10*eps_abs)``.
    osqp_settings : dict, optional
        Extra OSQP settings (e.g. ``max_iter``, ``polish``).
    """

    def __init__(
        self,
        solver: str = "osqp",
        fallback: bool | Sequence[str] = True,
        eps_abs: float = 1e-5,
        eps_rel: float = 1e-5,
        violation_tol: float | None = None,
        osqp_settings: dict[str, Any] | None = None,
    ) -> None:
        self.primary_name = solver.lower()
        osqp_settings = dict(osqp_settings or {})
        self.primary = (make_backend(self.primary_name, eps_abs=eps_abs, eps_rel=eps_rel,
                                     **osqp_settings)
                        if self.primary_name == "osqp" else make_backend(self.primary_name))
        if fallback is True:
            names = [n for n in available_solvers() if n in _INTERIOR and n != self.primary_name]
        elif fallback is False or fallback is None:
            names = []
        else:
            names = [str(n).lower() for n in fallback if str(n).lower() != self.primary_name]
        self.fallbacks: list[Backend] = [
            make_backend(n, eps_abs=eps_abs, eps_rel=eps_rel, **osqp_settings) if n == "osqp"
            else make_backend(n) for n in names
        ]
        self.eps_abs, self.eps_rel = float(eps_abs), float(eps_rel)
        self.violation_tol = (max(1e-4, 10 * eps_abs) if violation_tol is None
                              else float(violation_tol))
        self._pattern: object = None

    def reset(self) -> None:
        """Forget the set-up primary (the next solve sets it up again)."""
        self._pattern = None

    def _run(
        self, backend: Backend, qp: QPData, fresh: bool
    ) -> tuple[SolveRecord, np.ndarray | None]:
        rec = SolveRecord(solver=backend.name, status="unsolved")
        try:
            if isinstance(backend, OSQPBackend) and not fresh:
                rec.update_time = backend.update(qp)
            else:
                rec.setup_time = backend.setup(qp)
            x, status, it, dt, solved, infeasible, extra = backend.solve()
        except Exception as exc:  # noqa: BLE001 - a backend failure is a failed attempt
            if backend is self.primary:
                self._pattern = None  # set up afresh next time
            rec.status = f"error: {type(exc).__name__}: {exc}"
            rec.reason = "backend raised"
            return rec, None
        rec.status, rec.iterations, rec.solve_time = status, it, dt
        rec.extra = extra
        rec.infeasible = infeasible
        if x is not None:
            rec.objective = _objective(qp.P, qp.q, x)
            rec.max_violation = max_violation(qp.A, qp.l, qp.u, x)
            rec.rel_violation = max_violation(qp.A, qp.l, qp.u, x, relative=True)
        if solved and x is not None and rec.rel_violation <= self.violation_tol:
            rec.accepted = True
        elif solved and x is not None:
            rec.reason = (f"relative violation {rec.rel_violation:.2e} > violation_tol "
                          f"{self.violation_tol:.1e}")
        elif infeasible:
            rec.reason = "reported primal infeasible"
        else:
            rec.reason = f"not solved ({status})"
        return rec, x

    def solve(self, qp: QPData, *, use_fallback: bool = True) -> QPResult:
        """Solve ``qp``; set up the primary on a new pattern, else update it in place.

        Returns a :class:`QPResult`; ``result.ok`` is False when no backend produced an
        acceptable solution, and ``result.infeasible`` when every backend tried reported
        primal infeasibility (the caller diagnoses the groups).
        """
        fresh = self._pattern is not qp.pattern or not getattr(self.primary, "is_setup", True)
        chain = [self.primary, *(self.fallbacks if use_fallback else [])]
        attempts: list[SolveRecord] = []
        for i, backend in enumerate(chain):
            if i == 0:
                self._pattern = qp.pattern
            rec, x = self._run(backend, qp, fresh if i == 0 else True)
            if rec.accepted:
                rec.attempts = [a.to_dict() for a in attempts]
                return QPResult(x, rec)
            attempts.append(rec)
            if rec.infeasible and backend.name in _INTERIOR:
                break  # an interior-point infeasibility certificate is trusted
        last = attempts[-1]
        last.attempts = [a.to_dict() for a in attempts[:-1]]
        last.infeasible = all(a.infeasible for a in attempts) or (
            # an interior-point certificate is trusted over an ADMM non-convergence
            attempts[-1].infeasible and attempts[-1].solver in _INTERIOR
        )
        return QPResult(None, last)
