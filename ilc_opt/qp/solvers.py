"""The QP solver front end: solver choice, fallback chain and KKT acceptance
(docs/theory/qp.rst).

:class:`QPSolver` solves the OSQP-form QP ``min 1/2 z'Pz + q'z, l <= Az <= u`` with a
primary backend and an automatic fallback chain (backends in
:mod:`ilc_opt.qp.backends`). Every solution a backend returns is checked by its scaled KKT
residuals (:mod:`ilc_opt.qp.kkt`) before it is accepted: a "solved" status above tolerance
is rejected and the next backend tried. Which backends exist, which are available, their
order in ``solver="auto"`` and which infeasibility verdicts end the chain all come from
the backend registry (:data:`~ilc_opt.qp.backends.BACKENDS`). Persistent backends (OSQP,
HPIPM) are set up once per sparsity pattern and afterwards only updated. A backend that
stops unsolved is checked the other way too: when its multipliers prove that no point within
:data:`CERTIFIED_RADIUS` ``(1 + ||z||_inf)`` meets the rows (Farkas' lemma,
:func:`~ilc_opt.qp.kkt.infeasibility_radius`; ``z`` its last iterate, 0 without one), the QP
is infeasible whichever backend it was, and the chain stops there: an interior point
without infeasibility detection (``riccati_ipm``, HPIPM) stalls on an infeasible QP with
its multipliers grown along such a direction. Every solve returns a :class:`SolveRecord`
saying which backend produced the result, its residuals, and why the earlier ones in the
chain were rejected.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from .backends import (
    BACKENDS,
    Backend,
    ClarabelBackend,
    HPIPMBackend,
    OSQPBackend,
    PIQPBackend,
    QPData,
    QpsolversBackend,
    Solution,
    available_solvers,
    make_backend,
)
from .kkt import accept, infeasibility_radius, kkt_residuals, objective

__all__ = [
    "CERTIFIED_RADIUS",
    "SolveRecord",
    "QPResult",
    "QPData",
    "Backend",
    "Solution",
    "OSQPBackend",
    "ClarabelBackend",
    "PIQPBackend",
    "HPIPMBackend",
    "QpsolversBackend",
    "QPSolver",
    "available_solvers",
    "choose_solvers",
    "has_inequalities",
    "has_stage_layout",
    "make_backend",
    "max_violation",
]

#: an unsolved attempt's multipliers certify infeasibility when no point within this many
#: times ``1 + ||z||_inf`` of the origin (``z`` the attempt's last iterate) meets the rows;
#: on the PX4 binding study's infeasible updates the radius was 1e38-1e45 (``||z||_inf``
#: 5-9), after 7-15 iterations of ``riccati_ipm``, where HPIPM and PIQP took another 4-20 s
#: to reach the same verdict
CERTIFIED_RADIUS = 1e6


@dataclass
class SolveRecord:
    """Account of one QP solve.

    ``solver`` produced the accepted solution (or the last attempt if none), ``status``
    is its status string, times are wall-clock seconds measured here, ``objective`` is
    ``1/2 z'Pz + q'z``, ``max_violation`` the largest row violation of the returned ``z`` in
    the unscaled data and ``rel_violation`` the same relative to ``1 + |bound|``;
    ``dual_res`` and ``compl_res`` are the scaled stationarity and complementarity
    residuals (:mod:`ilc_opt.qp.kkt`). ``certificate`` is, for an attempt whose
    multipliers certify infeasibility (then ``infeasible``), the radius ``R`` within which
    they prove that no point meets the rows (0: none). ``chain`` is the fallback order that
    was planned, ``attempts`` the earlier backends that were rejected, each with its status
    and ``reason``; ``extra`` holds backend details.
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
    dual_res: float = float("inf")
    compl_res: float = float("inf")
    accepted: bool = False
    infeasible: bool = False
    certificate: float = 0.0
    reason: str = ""
    chain: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    attempts: list[SolveRecord] = field(default_factory=list)


@dataclass
class QPResult:
    """Solution ``x`` and multipliers ``y`` (None if no backend produced an acceptable
    one) and the record. ``y`` follows OSQP's convention: ``P x + q + A'y = 0``, ``y_i > 0``
    where row i is at its upper bound, ``y_i < 0`` at its lower bound."""

    x: np.ndarray | None
    record: SolveRecord
    y: np.ndarray | None = None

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


def has_stage_layout(qp: object) -> bool:
    """Whether ``qp`` carries the stage layout (``N``, ``nx``, ``nu``) the Riccati interior
    points (ours and HPIPM) need."""
    return all(hasattr(qp, a) for a in ("N", "nx", "nu"))


def has_inequalities(qp: object) -> bool:
    """Whether ``qp`` has a row with ``l < u`` and a finite bound (an object without
    ``l``/``u`` counts as having them)."""
    l, u = getattr(qp, "l", None), getattr(qp, "u", None)
    if l is None or u is None:
        return True
    l, u = np.asarray(l), np.asarray(u)
    return bool(np.any((np.isfinite(l) | np.isfinite(u)) & (l != u)))


def choose_solvers(qp: object, installed: Sequence[str] | None = None) -> list[str]:
    """The ``solver="auto"`` order for ``qp``: the ranked backends of the registry
    (:meth:`~ilc_opt.qp.backends.BackendRegistry.auto_order`) that are installed (or in
    ``installed``), the stage-only ones only for a QP with stage layout, the
    equality-only ones only for a QP without inequality rows.

    With the built-in backends: a QP with stage layout goes to the Riccati interior points
    first, linear in N: the compiled ``riccati_ipm`` (where a C compiler is available; it
    first tries the last solution's active set, one factorisation), then HPIPM (on the
    N = 8000 bench QP both take 4-5 iterations as interior points, HPIPM ~0.3 s with the
    casadi wheel's generic BLASFEO, against 1.1 s for PIQP, 4.2 s for Clarabel and 2-4.6 s
    for OSQP); then PIQP, then Clarabel (interior points with infeasibility certificates,
    accurate on ill-conditioned QPs where ADMM is not); an infeasible QP ends the chain
    earlier when the multipliers of a failed attempt certify it (:class:`QPSolver`; on
    the PX4 binding study's updates, at ``riccati_ipm``). A QP without stage layout starts
    at PIQP. OSQP is not ranked
    (``last_resort``: only when nothing ranked is installed): on the ill-conditioned NOILC
    QPs it reported "solved" 2e-3 away from the optimum; choose it explicitly
    (``solver="osqp"``) for its warm-started re-solves.
    """
    inst = available_solvers() if installed is None else tuple(installed)
    ineq = True
    if BACKENDS.equality_only():  # only then is the QP's row kind looked at
        ineq = has_inequalities(qp)
    return BACKENDS.auto_order(has_stage_layout(qp), inst, ineq)


class QPSolver:
    """A primary backend plus an automatic fallback chain, with KKT acceptance.

    Parameters
    ----------
    solver : str or Backend
        ``'auto'`` (default, see :func:`choose_solvers`), any registered backend name
        (``'riccati_ipm'``, ``'hpipm'``, ``'osqp'``, ``'clarabel'``, ``'piqp'``, or one
        added by :func:`~ilc_opt.qp.backends.register_backend`) or ``'qpsolvers:<name>'``
        (any installed solver of the ``qpsolvers`` package, e.g. ``'qpsolvers:daqp'``); or
        a backend instance (anything with ``name``, ``setup``, ``update`` and ``solve``
        returning a :class:`Solution`).
    fallback : bool or sequence of str
        ``True``: the rest of the automatic order not already primary (after an explicit
        primary only the backends with an infeasibility certificate, PIQP and Clarabel);
        ``False``: none; or an explicit list of names.
    eps_abs, eps_rel : float
        OSQP tolerances.
    violation_tol : float
        Largest accepted scaled primal residual (``violation / (1 + |bound|)``); default
        ``max(1e-4, 10*eps_abs)``.
    kkt_tol : float
        Largest accepted scaled stationarity and complementarity residuals (default 1e-4).
    osqp_settings : dict, optional
        Extra OSQP settings (e.g. ``max_iter``, ``polish``, ``progress_chunk``).
    hpipm_settings : dict, optional
        Extra HPIPM settings (``mode``, ``tol``, ``iter_max``, ...).
    backend_settings : mapping, optional
        Constructor settings by backend name, for any registered backend
        (``osqp_settings`` and ``hpipm_settings`` take precedence for those two).
    """

    def __init__(
        self,
        solver: str | Backend = "auto",
        fallback: bool | Sequence[str] = True,
        eps_abs: float = 1e-5,
        eps_rel: float = 1e-5,
        violation_tol: float | None = None,
        osqp_settings: dict[str, Any] | None = None,
        kkt_tol: float = 1e-4,
        hpipm_settings: dict[str, Any] | None = None,
        backend_settings: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        self._backends: dict[str, Backend] = {}
        self._sticky: tuple[object, str] | None = None  # (pattern, backend that solved it)
        self._given: frozenset[str] = frozenset()  # backends passed in (not made by name)
        if not isinstance(solver, str):
            self._backends[solver.name.lower()] = solver
            self._given = frozenset({solver.name.lower()})
            solver = solver.name
        self.primary_name = solver.lower()
        self.fallback = fallback
        self.eps_abs, self.eps_rel = float(eps_abs), float(eps_rel)
        self._settings: dict[str, dict[str, Any]] = {
            str(k).lower(): dict(v) for k, v in (backend_settings or {}).items()}
        for key, own in (("osqp", osqp_settings), ("hpipm", hpipm_settings)):
            self._settings[key] = {**self._settings.get(key, {}), **(own or {})}
        self.violation_tol = (max(1e-4, 10 * eps_abs) if violation_tol is None
                              else float(violation_tol))
        self.kkt_tol = float(kkt_tol)
        self._patterns: dict[str, object] = {}
        if self.primary_name != "auto":
            self._backend(self.primary_name)  # a clear error now for an unknown solver

    # --------------------------------------------------------------- chain
    def _backend(self, name: str) -> Backend:
        if name not in self._backends:
            self._backends[name] = make_backend(
                name, eps_abs=self.eps_abs, eps_rel=self.eps_rel,
                **self._settings.get(name, {}))
        return self._backends[name]

    def chain(self, qp: object) -> list[str]:
        """Names of the backends tried for ``qp``, in order."""
        auto = choose_solvers(qp)
        first = auto[:1] if self.primary_name == "auto" else [self.primary_name]
        if self.fallback is True:
            rest = [n for n in auto if n not in first]
            if self.primary_name != "auto":
                certifying = BACKENDS.certifying()
                rest = [n for n in rest if n in certifying]
        elif self.fallback is False or self.fallback is None:
            rest = []
        else:
            rest = [str(n).lower() for n in self.fallback if str(n).lower() not in first]
        return first + rest

    @property
    def primary(self) -> Backend | None:
        """The explicitly chosen primary backend (None for 'auto' before a solve)."""
        if self.primary_name == "auto":
            return next(iter(self._backends.values()), None)
        return self._backend(self.primary_name)

    def reset(self) -> None:
        """Forget every set-up backend (the next solve sets up afresh)."""
        self._patterns.clear()
        self._sticky = None

    def __deepcopy__(self, memo: dict[int, Any]) -> QPSolver:
        """A solver of the same settings that sets its backends up afresh: the backends
        this one made by name are not copied (their native workspaces cannot be; the copy
        makes its own), a backend instance it was given is."""
        new = copy.copy(self)
        memo[id(self)] = new
        new._backends = {k: copy.deepcopy(b, memo) for k, b in self._backends.items()
                         if k in self._given}
        new._settings = copy.deepcopy(self._settings, memo)
        new.fallback = copy.deepcopy(self.fallback, memo)
        new._patterns, new._sticky = {}, None
        return new

    # --------------------------------------------------------------- solve
    def _run(self, name: str, qp: QPData) -> tuple[SolveRecord, Solution | None]:
        rec = SolveRecord(solver=name, status="unsolved")
        try:
            backend = self._backend(name)
            fresh = (self._patterns.get(name) is not qp.pattern
                     or not getattr(backend, "is_setup", True))
            if fresh:
                self._patterns.pop(name, None)
                rec.setup_time = backend.setup(qp)
                self._patterns[name] = qp.pattern
            else:
                rec.update_time = backend.update(qp)
            sol = backend.solve()
        except Exception as exc:  # noqa: BLE001 - a backend failure is a failed attempt
            self._patterns.pop(name, None)  # set up afresh next time
            rec.status = f"error: {type(exc).__name__}: {exc}"
            rec.reason = "backend raised"
            return rec, None
        rec.status, rec.iterations, rec.solve_time = sol.status, sol.iterations, sol.solve_time
        rec.extra = dict(sol.info)
        rec.infeasible = sol.infeasible
        why = ""
        if sol.x is not None:
            res = kkt_residuals(qp.P, qp.q, qp.A, qp.l, qp.u, sol.x, sol.y)
            rec.objective = (res.objective if np.isfinite(res.objective)
                             else objective(qp.P, qp.q, sol.x))
            rec.max_violation, rec.rel_violation = res.max_violation, res.primal
            rec.dual_res, rec.compl_res = res.dual, res.complementarity
            why = accept(res, self.violation_tol, self.kkt_tol, self.kkt_tol)
        if sol.solved and sol.x is not None and not why:
            rec.accepted = True
        elif sol.solved and sol.x is not None:
            rec.reason = f"reported {sol.status!r} but {why}"
        elif sol.infeasible:
            rec.reason = "reported primal infeasible"
        else:
            rec.reason = f"not solved ({sol.status})"
        if not rec.accepted and not sol.infeasible and sol.y is not None:
            radius = infeasibility_radius(qp.A, qp.l, qp.u, sol.y)
            size = 0.0 if sol.x is None else float(np.abs(sol.x).max(initial=0.0))
            if radius >= CERTIFIED_RADIUS * (1.0 + size):
                rec.infeasible, rec.certificate = True, radius
                rec.reason += ("; its multipliers certify primal infeasibility (no point "
                               f"within {radius:.1e} meets the rows)")
        return rec, sol

    def solve(self, qp: QPData, *, use_fallback: bool = True) -> QPResult:
        """Solve ``qp``; backends set up once per pattern are only updated.

        When the first backend of the chain failed on this pattern and a later one was
        accepted, later solves of the same pattern start at the accepted one (the
        ``chain`` of the record shows the order used).

        Returns a :class:`QPResult`; ``result.ok`` is False when no backend produced an
        acceptable solution, and ``result.infeasible`` when the backends tried reported
        primal infeasibility (a certificate, PIQP's or Clarabel's or one read from an
        attempt's multipliers, is trusted over other solvers' failures and ends the chain;
        the caller diagnoses the groups).
        """
        names = self.chain(qp)
        if self._sticky is not None and self._sticky[0] is qp.pattern \
                and self._sticky[1] in names:
            # the primary failed on this pattern before and a fallback solved it: start
            # there (a new pattern, or reset(), tries the primary again)
            names.remove(self._sticky[1])
            names.insert(0, self._sticky[1])
        if not use_fallback:
            names = names[:1]
        if not names:
            raise SolverError("no QP solver is installed", solver=self.primary_name)
        attempts: list[SolveRecord] = []
        certifying = BACKENDS.certifying()
        for name in names:
            t0 = time.perf_counter()
            rec, sol = self._run(name, qp)
            rec.chain = list(names)
            rec.extra.setdefault("wall_time", time.perf_counter() - t0)
            if rec.accepted and sol is not None:
                rec.attempts = list(attempts)
                if attempts:
                    self._sticky = (qp.pattern, name)
                return QPResult(sol.x, rec, sol.y)
            attempts.append(rec)
            if rec.infeasible and (name in certifying or rec.certificate > 0):
                break  # an infeasibility certificate is trusted
        last = attempts[-1]
        last.attempts = attempts[:-1]
        last.infeasible = all(a.infeasible for a in attempts) or (
            last.infeasible and (last.solver in certifying or last.certificate > 0))
        return QPResult(None, last)

