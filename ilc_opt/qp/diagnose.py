"""Infeasibility diagnosis: which constraint groups conflict (docs/theory/qp.rst).

When the hard constraint groups of an update cannot all be met (confirmed by the fallback
chain), the problem is re-solved with *every* group softened (slack ``sigma >= 0`` per row,
penalty ``w (sigma + sigma^2)``). The groups whose rows need a non-zero slack in that
compromise are reported as the conflicting ones, and :func:`raise_infeasible` turns this
into an :class:`~ilc_opt.errors.InfeasibleError` naming them — never a bare solver status.
The quadratic part of the penalty spreads an unavoidable violation over all groups of a
conflict, so each of them shows up (a heuristic, not a minimal infeasible subset).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.constraints import ConstraintGroup
from ..core.ltv import LTV
from ..errors import InfeasibleError, SolverError
from .builder import NormOptimalQP
from .solvers import QPSolver, SolveRecord, available_solvers

__all__ = ["Diagnosis", "diagnose_infeasibility", "raise_infeasible"]


@dataclass
class Diagnosis:
    """Result of the softened re-solve.

    ``violations`` maps every group name to its violation in the compromise solution,
    ``conflicting`` lists (by decreasing violation) the groups above ``tol``, ``record``
    is the solve record of the softened problem.
    """

    conflicting: tuple[str, ...]
    violations: dict[str, float] = field(default_factory=dict)
    record: SolveRecord | None = None


def diagnose_infeasibility(
    ltv: LTV,
    e: np.ndarray,
    u: np.ndarray,
    Q: object,
    R: object,
    S: object | None,
    groups: Sequence[ConstraintGroup],
    tracked: np.ndarray | None = None,
    *,
    weight: float | None = None,
    tol: float = 1e-6,
    solver: str | None = None,
) -> Diagnosis:
    """Re-solve with all groups soft and report those with non-zero slacks.

    Parameters
    ----------
    ltv, e, u, Q, R, S, tracked :
        The update data as given to :meth:`NormOptimalQP.fill`.
    groups : sequence of ConstraintGroup
        The groups of the failed problem (hard and soft).
    weight : float, optional
        Slack weight of the softened hard groups (default: each group's ``weight``).
    tol : float
        A hard group conflicts when its violation in the compromise exceeds ``tol``
        (absolute, in the units of its rows).
    solver : str, optional
        Backend for the re-solve; default an interior-point solver if installed.
    """
    soft = [g if g.soft else g.softened(weight) for g in groups]
    qp = NormOptimalQP(ltv, soft, tracked)
    qp.fill(ltv, e, u, Q, R, S)
    if solver is None:
        ip = [n for n in available_solvers() if n != "osqp"]
        solver = ip[0] if ip else "osqp"
    res = QPSolver(solver, fallback=True).solve(qp)
    if not res.ok or res.x is None:
        raise SolverError(
            "infeasibility diagnosis failed: the softened problem could not be solved "
            f"({res.record.solver}: {res.record.status})",
            solver=res.record.solver, status=res.record.status,
        )
    viol = qp.group_violations(res.x)
    hard = {g.name for g in groups if not g.soft}
    bad = sorted((n for n, v in viol.items() if v > tol and n in hard),
                 key=lambda n: -viol[n])
    return Diagnosis(tuple(bad), viol, res.record)


def raise_infeasible(diagnosis: Diagnosis, record: SolveRecord | None = None) -> None:
    """Raise :class:`InfeasibleError` naming the conflicting groups of ``diagnosis``.

    If no hard group needs a slack the solver's infeasibility verdict was false; a
    :class:`SolverError` says so.
    """
    solver = record.solver if record is not None else ""
    status = record.status if record is not None else ""
    if not diagnosis.conflicting:
        raise SolverError(
            f"solver {solver!r} reported infeasibility ({status}) but the softened problem "
            "meets every group: probably a false infeasibility verdict; enable the "
            "interior-point fallback or sub-sample interval equalities",
            solver=solver, status=status,
        )
    parts = ", ".join(f"{n!r} (violation {diagnosis.violations[n]:.3g})"
                      for n in diagnosis.conflicting)
    verdicts = ""
    if record is not None:
        chain = [*record.attempts, record]
        verdicts = " [solvers: " + ", ".join(f"{a.solver}: {a.status}" for a in chain) + "]"
    raise InfeasibleError(
        f"the hard constraint groups cannot all be met; conflicting: {parts}. "
        f"Relax them or make them soft (group.softened()).{verdicts}",
        solver=solver, status=status, groups=diagnosis.conflicting,
    )
