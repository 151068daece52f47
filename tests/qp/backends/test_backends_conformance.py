"""Conformance of every registered QP backend (:data:`ilc_opt.qp.BACKENDS`).

The suite is parametrised over the registry when it is collected, so a backend added by
:func:`~ilc_opt.qp.register_backend` (or to the built-in list) is tested without an edit
here; an unavailable one is skipped with its entry's reason. Each backend runs the small
QPs below that its :class:`~ilc_opt.qp.Certifies` says it handles (a stage-only backend only
those with stage layout, an equality-only one only those without inequality rows) through
``QPSolver(name, fallback=False)``, and must

* on a feasible QP: not raise, be accepted (KKT-checked by the front end), reach the known
  optimum within its stated ``tolerance``, and say so in the typed
  :class:`~ilc_opt.qp.SolveRecord` (its name, a status string, an integer iteration
  count, the residuals); a backend that states ``accepted=False`` may instead be rejected,
  with the front end's reason in the record;
* on an infeasible QP: return no solution and a named status; one that certifies
  infeasibility must not raise and must set ``record.infeasible`` (for the others the front
  end turns an exception into the status ``"error: ..."``).

The optimum of every feasible case is known: the case states its active set, the
equality-constrained KKT system on it is solved densely and the point is checked to be
feasible with multipliers of the right signs (which proves it optimal for a convex QP).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest
import scipy.sparse as sp

from ilc_opt.qp import BACKENDS, QPSolver, SolveRecord, backend_entry, has_stage_layout

__all__ = ["CASES", "Case", "check_conformance", "conformance_names", "known_optimum"]

INF = np.inf


@dataclass
class FlatQP:
    """An OSQP-form QP (``P`` upper triangle, CSC) without stage layout."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    pattern: object = field(default_factory=object)


@dataclass
class StageQP(FlatQP):
    """The same with the stage layout ``z = (du_0, dx_1, du_1, ..., dx_N)`` of
    :class:`~ilc_opt.qp.NormOptimalQP`, which the stage-only backends map onto stages."""

    N: int = 0
    nx: int = 0
    nu: int = 0


@dataclass(frozen=True)
class Case:
    """A conformance QP: ``active`` maps the binding rows to ``'eq'``, ``'lo'`` or ``'up'``
    (None: the QP is infeasible)."""

    name: str
    qp: FlatQP
    active: dict[int, str] | None

    @property
    def equality_only(self) -> bool:
        fl, fu = np.isfinite(self.qp.l), np.isfinite(self.qp.u)
        return bool(np.all(~(fl | fu) | (fl & fu & (self.qp.l == self.qp.u))))


def _stage(rows: list[tuple[list[float], float, float]]) -> StageQP:
    """N = 2, nx = nu = 1, ``z = (u0, x1, u1, x2)``, ``x1 = u0``, ``x2 = x1 + u1``, cost
    ``1/2 (u0^2 + u1^2 + (x1 - 1)^2 + (x2 - 2)^2)`` (unconstrained optimum u = (0.8, 0.6)),
    then ``rows`` as ``(coefficients on z, lower, upper)``."""
    dyn = [([-1.0, 1.0, 0.0, 0.0], 0.0, 0.0), ([0.0, -1.0, -1.0, 1.0], 0.0, 0.0)]
    every = dyn + rows
    A = sp.csc_matrix(np.array([r[0] for r in every]))
    return StageQP(sp.csc_matrix(sp.diags([1.0, 1.0, 1.0, 1.0])), np.array([0.0, -1.0, 0.0, -2.0]),
                   A, np.array([r[1] for r in every]), np.array([r[2] for r in every]),
                   N=2, nx=1, nu=1)


def _flat(P: list[list[float]], q: list[float],
          rows: list[tuple[list[float], float, float]]) -> FlatQP:
    return FlatQP(sp.csc_matrix(np.triu(np.array(P))), np.array(q),
                  sp.csc_matrix(np.array([r[0] for r in rows])),
                  np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))


_P3 = [[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]]

CASES: tuple[Case, ...] = (
    # the dynamics and a terminal equality x2 = 2
    Case("stage_equality_only", _stage([([0, 0, 0, 1.0], 2.0, 2.0)]),
         {0: "eq", 1: "eq", 2: "eq"}),
    # u0 <= 0.5 binds above, u1 >= 0.9 below, x2 in [-10, 10] does not bind
    Case("stage_binding_boxes", _stage([([1.0, 0, 0, 0], -0.5, 0.5),
                                        ([0, 0, 1.0, 0], 0.9, 2.0),
                                        ([0, 0, 0, 1.0], -10.0, 10.0)]),
         {0: "eq", 1: "eq", 2: "up", 3: "lo"}),
    # stage-1 rows: u1 + x1 <= 1.2 binds, -1 <= u1 - x1 <= 1 does not
    Case("stage_general_rows", _stage([([0, 1.0, 1.0, 0], -INF, 1.2),
                                       ([0, -1.0, 1.0, 0], -1.0, 1.0)]),
         {0: "eq", 1: "eq", 2: "up"}),
    # u0 <= 0.5 but x1 = u0 >= 1
    Case("stage_infeasible", _stage([([1.0, 0, 0, 0], -1.0, 0.5),
                                     ([0, 1.0, 0, 0], 1.0, 3.0)]), None),
    # coupled cost, no stage layout: one equality row, x >= 0 (x0 binds), x0 - x2 <= -0.1
    # (binds)
    Case("general_rows_and_boxes", _flat(_P3, [3.0, -4.0, -1.0],
                                         [([1.0, 1.0, 1.0], 1.0, 1.0),
                                          ([1.0, 0, 0], 0.0, INF),
                                          ([0, 1.0, 0], 0.0, INF),
                                          ([0, 0, 1.0], 0.0, INF),
                                          ([1.0, 0, -1.0], -INF, -0.1)]),
         {0: "eq", 1: "lo", 4: "up"}),
    Case("general_equality_only", _flat(_P3, [1.0, -2.0, -3.0],
                                        [([1.0, 1.0, 1.0], 1.0, 1.0),
                                         ([1.0, -1.0, 0], 0.5, 0.5)]),
         {0: "eq", 1: "eq"}),
    # x0 + x1 = 1 and x0 + x1 >= 2
    Case("general_infeasible", _flat(_P3, [1.0, -2.0, -3.0],
                                     [([1.0, 1.0, 0], 1.0, 1.0),
                                      ([1.0, 1.0, 0], 2.0, INF)]), None),
)


def known_optimum(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """The optimum ``(x, y)`` of a feasible case (OSQP's sign convention), from the dense
    KKT system on its stated active set, checked to be feasible with multipliers of the
    right signs."""
    assert case.active is not None
    qp = case.qp
    P = qp.P.toarray()
    P = P + np.triu(P, 1).T
    A = qp.A.toarray()
    rows = sorted(case.active)
    b = np.array([qp.l[i] if case.active[i] == "lo" else qp.u[i] for i in rows])
    n, k = P.shape[0], len(rows)
    K = np.block([[P, A[rows].T], [A[rows], np.zeros((k, k))]])
    sol = np.linalg.solve(K, np.concatenate([-qp.q, b]))
    x, y = sol[:n], np.zeros(A.shape[0])
    y[rows] = sol[n:]
    Ax = A @ x
    assert np.all(Ax >= qp.l - 1e-12) and np.all(Ax <= qp.u + 1e-12), case.name
    for i, side in case.active.items():
        assert side == "eq" or (y[i] >= 0 if side == "up" else y[i] <= 0), (case.name, i)
    assert np.abs(P @ x + qp.q + A.T @ y).max() < 1e-12
    return x, y


def conformance_names() -> list[str]:
    """Every registered backend name, each family expanded to its installed variants."""
    return list(BACKENDS.names(variants=True))


def handles(name: str, case: Case) -> bool:
    """Whether the backend's :class:`~ilc_opt.qp.Certifies` covers the case."""
    cert = BACKENDS.certificate(name)
    assert cert is not None, name
    return (not (cert.stage_only and not has_stage_layout(case.qp))
            and (cert.inequalities or case.equality_only))


def check_conformance(name: str, case: Case) -> SolveRecord:
    """Solve ``case`` with the backend ``name`` alone and check it meets its entry's
    certificate (see the module docstring); returns the record."""
    cert = BACKENDS.certificate(name)
    assert cert is not None, name
    res = QPSolver(name, fallback=False).solve(case.qp)
    rec = res.record
    assert isinstance(rec, SolveRecord) and rec.solver == name and rec.chain == [name]
    assert isinstance(rec.status, str) and rec.status and rec.status != "unsolved"
    assert isinstance(rec.iterations, int) and rec.iterations >= 0
    assert rec.solve_time >= 0.0 and rec.setup_time >= 0.0
    raised = rec.status.startswith("error:")
    if case.active is None:
        assert not res.ok and res.x is None, rec
        assert rec.reason, rec
        if cert.infeasibility:
            assert rec.infeasible and not raised, rec
        return rec
    assert not raised, rec
    x_ref, _ = known_optimum(case)
    if not cert.accepted and not res.ok:
        assert rec.reason.startswith("reported") and res.x is None, rec
        return rec
    assert res.ok, rec
    assert res.x is not None and res.y is not None
    tol = cert.tolerance
    err = float(np.abs(res.x - x_ref).max())
    assert err <= tol * (1.0 + np.abs(x_ref).max()), (name, case.name, err, tol)
    P = case.qp.P.toarray()
    J = 0.5 * x_ref @ (P + np.triu(P, 1).T) @ x_ref + case.qp.q @ x_ref
    assert abs(rec.objective - J) <= 10 * tol * (1.0 + abs(J)), (rec.objective, J)
    assert rec.accepted and rec.rel_violation <= 1e-4
    assert rec.dual_res <= 1e-4 and rec.compl_res <= 1e-4
    return rec


def _params() -> list[object]:
    out: list[object] = []
    for name in conformance_names():
        entry = backend_entry(name)
        assert entry is not None, name
        why = entry.why_unavailable()
        marks = [pytest.mark.skip(reason=why)] if why else []
        out += [pytest.param(name, case, id=f"{name}-{case.name}", marks=marks)
                for case in CASES]
    return out


def test_the_cases_have_the_stated_optimum():
    feasible = [c for c in CASES if c.active is not None]
    assert {c.name for c in feasible} >= {"stage_equality_only", "stage_binding_boxes",
                                          "stage_general_rows", "general_rows_and_boxes"}
    for case in feasible:
        known_optimum(case)
    # the binding boxes bind on both sides, the unconstrained optimum violates each case
    x, y = known_optimum(CASES[1])
    assert x[0] == pytest.approx(0.5) and x[2] == pytest.approx(0.9)
    assert y[2] > 0 > y[3]
    assert has_stage_layout(CASES[0].qp) and not has_stage_layout(CASES[4].qp)


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Parametrise over the registry as it is when the test is collected (after every
    plugin has registered its backends)."""
    if metafunc.definition.name == "test_backend_conforms":
        metafunc.parametrize(("name", "case"), _params())


def test_backend_conforms(name: str, case: Case):
    if not handles(name, case):
        pytest.skip(f"{name} does not handle {case.name} (its Certifies)")
    check_conformance(name, case)


def test_every_available_backend_is_in_the_suite():
    names = conformance_names()
    for n in BACKENDS.available():
        assert n in names
    ids = {p.id for p in _params()}  # type: ignore[attr-defined]
    assert all(f"{n}-{c.name}" in ids for n in names for c in CASES)
