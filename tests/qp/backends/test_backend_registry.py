"""The backend registry: the built-in entries give the solver front end its old orders, and a
new backend is one class plus one registry entry, with no edit elsewhere.

The new backend here, :class:`DenseEnumerationBackend`, is a tiny dense active-set method:
it tries the active sets in order of size and returns the first KKT point. Registering its
:data:`ENTRY` makes ``solver="dense_enum"`` build it and puts it in the conformance suite
(``test_backends_conformance.py``), in this process and in a fresh pytest run that loads
this module as a plugin (``-p test_backend_registry``: :func:`pytest_configure` registers
it before the suite is collected). The registry is restored after each test.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_backends_conformance import CASES, _params, check_conformance, conformance_names, handles

from ilc_opt.errors import SolverError, ValueRangeError
from ilc_opt.qp import (
    BACKENDS,
    BackendEntry,
    Certifies,
    QPData,
    QPSolver,
    RiccatiIpmBackend,
    Solution,
    available_solvers,
    choose_solvers,
    make_backend,
    register_backend,
    unregister_backend,
)
from ilc_opt.qp.backends import split_rows

HERE = Path(__file__).resolve().parent
TESTS = HERE.parents[1]  # tests/ (conftest.py; the helpers on sys.path)
STAGE_QP = CASES[1].qp  # binding boxes, with stage layout
FLAT_QP = CASES[4].qp  # general rows, no stage layout


class DenseEnumerationBackend:
    """Every active set (each inequality row inactive, at its lower or at its upper bound)
    in order of size: the dense KKT system on it is solved and the first point that is
    feasible with multipliers of the right signs is returned -- the optimum of a convex QP.
    For QPs with at most ``max_rows`` inequality rows."""

    name = "dense_enum"

    def __init__(self, tol: float = 1e-9, max_rows: int = 10) -> None:
        self.tol, self.max_rows = float(tol), int(max_rows)
        self._data: tuple[np.ndarray, ...] = ()

    def setup(self, qp: QPData) -> float:
        t0 = time.perf_counter()
        P = qp.P.toarray()
        self._data = (P + np.triu(P, 1).T, np.array(qp.q, float), qp.A.toarray(),
                      np.array(qp.l, float), np.array(qp.u, float))
        return time.perf_counter() - t0

    update = setup

    def solve(self) -> Solution:
        t0 = time.perf_counter()
        P, q, A, l, u = self._data
        n, m = P.shape[0], A.shape[0]
        eq, up, lo = split_rows(l, u)
        free = sorted({*up.tolist(), *lo.tolist()})
        if len(free) > self.max_rows:
            return Solution(None, None, "too many inequality rows", 0,
                            time.perf_counter() - t0)
        sides = [[None, *(["lo"] if i in lo else []), *(["up"] if i in up else [])]
                 for i in free]
        combos = sorted(itertools.product(*sides), key=lambda c: sum(s is not None for s in c))
        scale = 1.0 + np.maximum(np.where(np.isfinite(l), np.abs(l), 0.0),
                                 np.where(np.isfinite(u), np.abs(u), 0.0))
        for k, combo in enumerate(combos, 1):
            act = [(i, s) for i, s in zip(free, combo, strict=True) if s is not None]
            rows = [*eq.tolist(), *(i for i, _ in act)]
            b = np.array([u[i] for i in eq] + [l[i] if s == "lo" else u[i] for i, s in act])
            K = np.block([[P, A[rows].T], [A[rows], np.zeros((len(rows), len(rows)))]])
            try:
                sol = np.linalg.solve(K, np.concatenate([-q, b]))
            except np.linalg.LinAlgError:
                continue
            x, y = sol[:n], np.zeros(m)
            y[rows] = sol[n:]
            Ax = A @ x
            ytol = self.tol * max(1.0, float(np.abs(y).max(initial=0.0)))
            if (np.all(np.isfinite(sol)) and np.all(Ax >= l - self.tol * scale)
                    and np.all(Ax <= u + self.tol * scale)
                    and all(y[i] >= -ytol if s == "up" else y[i] <= ytol for i, s in act)):
                return Solution(x, y, "solved", k, time.perf_counter() - t0, True, False,
                                {"active_rows": len(rows)})
        return Solution(None, None, "infeasible (no active set has a KKT point)", len(combos),
                        time.perf_counter() - t0, False, True)


#: the registry entry: the whole of what the package needs to know about the backend
ENTRY = BackendEntry("dense_enum", DenseEnumerationBackend,
                     certifies=Certifies(tolerance=1e-9))


def pytest_configure(config: pytest.Config) -> None:
    """As a plugin (``pytest -p test_backend_registry``): register the backend before the
    conformance suite is collected."""
    if "dense_enum" not in BACKENDS:
        register_backend(ENTRY)


@pytest.fixture
def dense_enum() -> Iterator[BackendEntry]:
    with BACKENDS.registered(ENTRY) as entry:
        yield entry
    assert "dense_enum" not in BACKENDS and "dense_enum" not in conformance_names()


# ----------------------------------------------------------------- the built-in entries
def test_the_builtin_entries_give_the_old_orders():
    """The orders and sets that solvers.py had as constants, now derived from the registry
    (riccati_ipm, hpipm for stage layout; PIQP then Clarabel; OSQP only when alone)."""
    every = ("riccati_ipm", "hpipm", "osqp", "clarabel", "piqp")
    assert BACKENDS.names()[:6] == (*every, "qpsolvers")
    assert choose_solvers(STAGE_QP, every) == ["riccati_ipm", "hpipm", "piqp", "clarabel"]
    assert choose_solvers(FLAT_QP, every) == ["piqp", "clarabel"]
    assert choose_solvers(STAGE_QP, ("osqp", "hpipm")) == ["hpipm"]
    assert choose_solvers(FLAT_QP, ("osqp", "hpipm")) == ["osqp"]
    assert choose_solvers(FLAT_QP, ()) == []
    assert BACKENDS.certifying() == {"clarabel", "piqp"}
    assert BACKENDS.stage_only() == {"riccati_ipm", "hpipm"}
    assert set(available_solvers()) <= set(every)
    assert [n for n in every if n in available_solvers()] == list(available_solvers())
    # after an explicit primary: the certifying interior points only
    assert QPSolver("osqp").chain(STAGE_QP) == ["osqp", *(
        n for n in ("piqp", "clarabel") if n in available_solvers())]


def test_the_default_backend_is_exported_and_first_for_stage_qps():
    import ilc_opt.qp as qp_pkg

    assert "RiccatiIpmBackend" in qp_pkg.__all__
    assert BACKENDS["riccati_ipm"].factory is RiccatiIpmBackend
    assert BACKENDS["riccati_ipm"].rank == min(e.rank for e in BACKENDS if e.rank is not None)
    if "riccati_ipm" in available_solvers():
        assert choose_solvers(STAGE_QP)[0] == "riccati_ipm"


def test_an_unavailable_backend_says_why(monkeypatch):
    monkeypatch.setenv("ILC_OPT_CODEGEN", "0")
    assert "riccati_ipm" in BACKENDS.unavailable()
    assert "riccati_ipm" not in available_solvers()
    with pytest.raises(SolverError, match="needs a C compiler"):
        make_backend("riccati_ipm")


def test_family_names_resolve_to_their_entry():
    assert BACKENDS.resolve("qpsolvers:Clarabel") == (BACKENDS["qpsolvers"], "clarabel")
    for bad in ("qpsolvers", "osqp:fast", "nonexistent"):
        assert BACKENDS.resolve(bad) is None
        with pytest.raises(SolverError, match=f"unknown QP solver '{bad}'"):
            make_backend(bad)


# ----------------------------------------------------------------- a new backend
def test_a_new_backend_is_one_class_and_one_entry(dense_enum):
    assert "dense_enum" in available_solvers()
    assert isinstance(make_backend("dense_enum"), DenseEnumerationBackend)
    for qp in (STAGE_QP, FLAT_QP):
        res = QPSolver("dense_enum", fallback=False).solve(qp)
        assert res.ok and res.record.solver == "dense_enum" and res.record.iterations > 1
    # its settings through the front end, and the fallback after it (certifying ones)
    solver = QPSolver("Dense_Enum", backend_settings={"dense_enum": {"max_rows": 0}})
    res = solver.solve(STAGE_QP)
    assert res.record.attempts[0].status == "too many inequality rows"
    assert res.record.chain == ["dense_enum", *(n for n in ("piqp", "clarabel")
                                                if n in available_solvers())]
    # not ranked: solver="auto" is unchanged
    assert "dense_enum" not in choose_solvers(STAGE_QP) + choose_solvers(FLAT_QP)
    with pytest.raises(SolverError, match=r"choose from auto, .*dense_enum or qpsolvers"):
        QPSolver("gurobi")


def test_the_registry_is_restored_after_the_test():
    assert "dense_enum" not in BACKENDS
    with pytest.raises(SolverError, match="unknown QP solver 'dense_enum'"):
        QPSolver("dense_enum")


def test_the_conformance_suite_picks_the_new_backend_up(dense_enum):
    assert "dense_enum" in conformance_names()
    ids = [p.id for p in _params()]  # type: ignore[attr-defined]
    assert [i for i in ids if i.startswith("dense_enum-")] == [
        f"dense_enum-{c.name}" for c in CASES]
    for case in CASES:
        assert handles("dense_enum", case)
        check_conformance("dense_enum", case)


def test_the_conformance_run_collects_a_backend_registered_by_a_plugin():
    """A fresh pytest run of the suite with this module as a plugin: the new backend's
    cases are collected and pass."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(TESTS), str(HERE), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "test_backend_registry", "-p", "no:cacheprovider",
         "-o", "addopts=", "-v", str(HERE / "test_backends_conformance.py"), "-k", "dense_enum"],
        capture_output=True, text=True, cwd=TESTS.parent, env=env, timeout=300, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    passed = [c.name for c in CASES
              if f"test_backend_conforms[dense_enum-{c.name}] PASSED" in proc.stdout]
    assert passed == [c.name for c in CASES], proc.stdout


def test_a_ranked_backend_enters_auto_and_leaves_with_its_entry():
    before = choose_solvers(STAGE_QP), choose_solvers(FLAT_QP)
    first = replace(ENTRY, name="dense_first", rank=-1)
    with BACKENDS.registered(first):
        assert choose_solvers(STAGE_QP) == ["dense_first", *before[0]]
        assert choose_solvers(FLAT_QP) == ["dense_first", *before[1]]
        res = QPSolver().solve(FLAT_QP)
        assert res.record.solver == "dense_first" and res.record.chain[0] == "dense_first"
    assert (choose_solvers(STAGE_QP), choose_solvers(FLAT_QP)) == before


def test_an_equality_only_backend_is_ranked_and_tested_on_equality_qps_only():
    eq_qp = CASES[0].qp  # the dynamics and a terminal equality
    entry = replace(ENTRY, name="dense_eq", rank=-1,
                    certifies=Certifies(inequalities=False, tolerance=1e-9))
    with BACKENDS.registered(entry):
        assert choose_solvers(eq_qp)[0] == "dense_eq"
        assert "dense_eq" not in choose_solvers(STAGE_QP)
        ran = [c.name for c in CASES if handles("dense_eq", c)]
        assert ran == ["stage_equality_only", "general_equality_only"]
        for case in CASES:
            if handles("dense_eq", case):
                check_conformance("dense_eq", case)
    assert "dense_eq" not in choose_solvers(eq_qp)


def test_registration_mistakes_are_errors():
    with pytest.raises(SolverError, match="already registered"):
        register_backend(BACKENDS["osqp"])
    with pytest.raises(SolverError, match="not registered"):
        unregister_backend("dense_enum")
    for bad in ("Dense", "a:b", ""):
        with pytest.raises(ValueRangeError):
            BackendEntry(bad, DenseEnumerationBackend)
    # a replaced entry keeps its place; registered() removes its entry on an error too
    names = BACKENDS.names()
    register_backend(BACKENDS["osqp"], replace=True)
    assert BACKENDS.names() == names
    with pytest.raises(RuntimeError), BACKENDS.registered(ENTRY):
        raise RuntimeError
    assert BACKENDS.names() == names
