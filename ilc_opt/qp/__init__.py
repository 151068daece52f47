"""Constrained ILC updates as sparse QPs: builder, solver backends, diagnosis.

The mathematics is in docs/theory/qp.rst.
"""

from .builder import CondensedQP, NormOptimalQP, QPSplit, build_condensed, structure_key
from .diagnose import Diagnosis, diagnose_infeasibility, raise_infeasible
from .solvers import (
    ClarabelBackend,
    OSQPBackend,
    PIQPBackend,
    QPResult,
    QPSolver,
    SolveRecord,
    available_solvers,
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
    "SolveRecord",
    "OSQPBackend",
    "ClarabelBackend",
    "PIQPBackend",
    "available_solvers",
    "make_backend",
    "max_violation",
    "Diagnosis",
    "diagnose_infeasibility",
    "raise_infeasible",
]
