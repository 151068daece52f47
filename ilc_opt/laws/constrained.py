"""Constrained norm-optimal ILC: the NOILC update posed as a sparse QP (docs/theory/qp.rst).

Each trial solves

    min_du  ||e - G du||_Q^2 + ||du||_R^2 + ||u + du||_S^2
    s.t.    the constraint groups on the predicted next trial,

in the stage-ordered sparse form of :class:`~ilc_opt.qp.builder.NormOptimalQP`, and
returns ``u+ = u + du``. Without active constraints this is exactly the Riccati NOILC
update. The QP and its solver are kept alive across trials: the pattern is built once and
only refilled (OSQP ``update``) unless the structure (N, sizes, groups, tracked samples)
changes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..constraints import ConstraintGroup
from ..errors import SolverError, ValueRangeError
from ..ltv import LTV
from ..qp.builder import NormOptimalQP
from ..qp.diagnose import diagnose_infeasibility, raise_infeasible
from ..qp.solvers import QPSolver
from ..reference import Reference
from ..weights import expand_weight
from .base import LawUpdate, LearningLaw
from .checks import check_model_trial, input_weight, output_weight

__all__ = ["ConstrainedNormOptimal"]


class ConstrainedNormOptimal(LearningLaw):
    """Norm-optimal ILC with constraints, solved as a sparse QP.

    Parameters
    ----------
    Q, R, S : weights
        Output, input-change and input weights (scalar, vector, matrix or ``(N, n, n)``);
        Q is masked by the reference each trial (point-to-point), ``S=0`` is plain NOILC.
    constraints : sequence of ConstraintGroup
        Groups on the predicted next trial (see :mod:`ilc_opt.constraints`).
    solver : {'osqp', 'clarabel', 'piqp'}
        Primary QP solver.
    fallback : bool or sequence of str
        Interior-point fallback when the primary fails/is inaccurate/claims infeasibility.
    eps_abs, eps_rel : float
        OSQP tolerances (default 1e-5).
    violation_tol : float, optional
        Largest accepted row violation of a solution (see :class:`QPSolver`).
    soft_l1, soft_l2 : float
        Slack penalty multipliers, penalty ``weight * (l1 s + l2 s^2)`` per soft row.
    diagnose : bool
        On confirmed infeasibility, find the conflicting groups (one extra softened solve)
        and raise :class:`~ilc_opt.errors.InfeasibleError` naming them.
    osqp_settings : dict, optional
        Further OSQP settings (``max_iter``, ``polish``, ...).

    Examples
    --------
    One update of a sampled double integrator with an input box and an input-rate limit
    (per sample); the predicted violations are reported per group:

    >>> import numpy as np
    >>> from ilc_opt import LinearModel, Reference
    >>> from ilc_opt.constraints import InputRate, SignalBounds
    >>> from ilc_opt.laws.constrained import ConstrainedNormOptimal
    >>> ltv = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
    ...                   dt=0.1).ltv(60)
    >>> ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 60))[:, None])
    >>> law = ConstrainedNormOptimal(Q=1.0, R=1e-4, constraints=[
    ...     SignalBounds("u_box", labels=("u0",), lower=-2.0, upper=2.0),
    ...     InputRate("u_rate", labels=("u0",), max_rate=0.2)])
    >>> u = np.zeros((60, 1))
    >>> update = law.update(u, ref.error(ltv.apply(u)), ref, ltv)
    >>> bool(np.abs(update.u_next).max() <= 2.0 + 1e-4)
    True
    >>> bool(np.abs(np.diff(update.u_next[:, 0])).max() <= 0.2 + 1e-4)
    True
    >>> sorted(update.info["violation"])
    ['u_box', 'u_rate']
    """

    name = "constrained_noilc"
    needs_model = True

    def __init__(
        self,
        Q: object = 1.0,
        R: object = 1.0,
        S: object = 0.0,
        constraints: Sequence[ConstraintGroup] = (),
        solver: str = "osqp",
        fallback: bool | Sequence[str] = True,
        eps_abs: float = 1e-5,
        eps_rel: float = 1e-5,
        violation_tol: float | None = None,
        soft_l1: float = 1.0,
        soft_l2: float = 1.0,
        diagnose: bool = True,
        osqp_settings: dict[str, Any] | None = None,
    ) -> None:
        for nm, v in (("eps_abs", eps_abs), ("eps_rel", eps_rel)):
            if not (np.isfinite(v) and v > 0):
                raise ValueRangeError(f"{nm}: must be finite and > 0, got {v!r}")
        self.Q, self.R, self.S = Q, R, S
        self.constraints = tuple(constraints)
        self.diagnose = bool(diagnose)
        self.soft_l1, self.soft_l2 = soft_l1, soft_l2
        self.solver = QPSolver(solver, fallback=fallback, eps_abs=eps_abs, eps_rel=eps_rel,
                               violation_tol=violation_tol, osqp_settings=osqp_settings)
        self._qp: NormOptimalQP | None = None
        self.builds = 0

    def reset(self) -> None:
        """Drop the QP and the solver state (next update rebuilds)."""
        self._qp = None
        self.solver.reset()

    @property
    def qp(self) -> NormOptimalQP | None:
        """The live QP (after the first update)."""
        return self._qp

    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        reference: Reference,
        ltv: LTV | None = None,
    ) -> LawUpdate:
        """Solve the constrained NOILC QP and return ``u + du``.

        ``info`` holds ``solver`` (name of the backend that produced du), ``record`` (the
        :class:`~ilc_opt.qp.solvers.SolveRecord` as a dict), ``violation`` (predicted
        violation per group on the next trial), ``objective`` (J), ``y_pred`` (predicted
        next-trial output ``y + C dx + D du`` when ``ltv.y`` is known) and ``rebuilt``.
        """
        u, e, ltv = check_model_trial(u, e, reference, ltv)
        N = ltv.N
        Qm = output_weight("Q", self.Q, reference)
        input_weight("R + S", expand_weight("R", self.R, N, ltv.nu)
                     + expand_weight("S", self.S, N, ltv.nu), N, ltv.nu, strict=True)
        tracked = np.any(Qm != 0, axis=(1, 2))
        rebuilt = False
        if self._qp is None or not self._qp.matches(ltv, self.constraints, tracked):
            self._qp = NormOptimalQP(ltv, self.constraints, tracked,
                                     soft_l1=self.soft_l1, soft_l2=self.soft_l2)
            self.builds += 1
            rebuilt = True
        qp = self._qp
        qp.fill(ltv, e, u, Qm, self.R, self.S, groups=None if rebuilt else self.constraints)
        res = self.solver.solve(qp)
        if not res.ok:
            if res.infeasible and self.diagnose:
                diag = diagnose_infeasibility(
                    ltv, e, u, Qm, self.R, self.S, self.constraints, tracked,
                )
                raise_infeasible(diag, res.record)
            tried = [res.record.to_dict(), *res.record.attempts]
            desc = "; ".join(f"{a['solver']}: {a['status']} ({a['reason']})" for a in tried)
            raise SolverError(
                f"{self.name}: no QP solver produced an acceptable update ({desc})",
                solver=res.record.solver, status=res.record.status,
                groups=tuple(g.name for g in self.constraints),
            )
        split = qp.split(res.x)
        du = split.du
        info: dict[str, Any] = {
            "solver": res.record.solver,
            "record": res.record.to_dict(),
            "violation": qp.group_violations(res.x),
            "objective": qp.objective(res.x),
            "rebuilt": rebuilt,
            "du_norm": float(np.linalg.norm(du)),
        }
        if ltv.y is not None:
            info["y_pred"] = ltv.y + np.einsum("tij,tj->ti", ltv.C, split.dx[:N]) + np.einsum(
                "tij,tj->ti", ltv.D, du)
        return LawUpdate(u + du, info)
