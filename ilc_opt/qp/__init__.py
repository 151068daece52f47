"""Constrained ILC updates as sparse QPs: builder, solver backends, diagnosis.

The mathematics is in docs/theory/qp.rst.
"""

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
    "OSQPBackend",
    "ClarabelBackend",
    "PIQPBackend",
    "HPIPMBackend",
    "QpsolversBackend",
    "available_solvers",
    "choose_solvers",
    "make_backend",
    "max_violation",
    "Diagnosis",
    "diagnose_infeasibility",
    "raise_infeasible",
]
