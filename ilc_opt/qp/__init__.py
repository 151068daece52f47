"""Constrained ILC updates as sparse QPs: builder, solver backends, diagnosis.

The backends are in one registry (:data:`BACKENDS`): :func:`register_backend` adds one,
:func:`available_solvers` lists those installed here, ``QPSolver(solver="auto")`` takes
them in the registry's order (the compiled Riccati interior point
:class:`RiccatiIpmBackend` first for a QP with stage layout). The mathematics is in
docs/theory/qp.rst.
"""

from .backends import (
    BACKENDS,
    Backend,
    BackendEntry,
    BackendRegistry,
    Certifies,
    QPData,
    RiccatiIpmBackend,
    backend_entry,
    register_backend,
    unregister_backend,
)
from .builder import CondensedQP, NormOptimalQP, QPSplit, build_condensed, structure_key
from .diagnose import Diagnosis, diagnose_infeasibility, raise_infeasible
from .kkt import KKTResiduals, kkt_residuals
from .solvers import (
    ClarabelBackend,
    HPIPMBackend,
    OSQPBackend,
    PIQPBackend,
    QPResult,
    QPSolver,
    QpsolversBackend,
    Solution,
    SolveRecord,
    available_solvers,
    choose_solvers,
    has_stage_layout,
    make_backend,
    max_violation,
)

__all__ = [
    "NormOptimalQP",
    "QPSplit",
    "CondensedQP",
    "build_condensed",
    "structure_key",
    "QPSolver",
    "QPResult",
    "Solution",
    "SolveRecord",
    "KKTResiduals",
    "kkt_residuals",
    "Backend",
    "QPData",
    "RiccatiIpmBackend",
    "OSQPBackend",
    "ClarabelBackend",
    "PIQPBackend",
    "HPIPMBackend",
    "QpsolversBackend",
    "BACKENDS",
    "BackendEntry",
    "BackendRegistry",
    "Certifies",
    "available_solvers",
    "backend_entry",
    "choose_solvers",
    "has_stage_layout",
    "make_backend",
    "max_violation",
    "register_backend",
    "unregister_backend",
    "Diagnosis",
    "diagnose_infeasibility",
    "raise_infeasible",
]
