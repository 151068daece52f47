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
from typing import Any, cast

import numpy as np

from ..constraints import ConstraintGroup, LinearRows, group_violation
from ..errors import SolverError, ValueRangeError
from ..ltv import LTV
from ..qp.builder import NormOptimalQP, QPSplit, is_target
from ..qp.diagnose import diagnose_infeasibility, raise_infeasible
from ..qp.solvers import QPResult, QPSolver
from ..reference import Reference
from ..safety import BackOff, Guard, TrustRegion
from ..weights import expand_weight
from .base import LawUpdate, LearningLaw
from .checks import check_model_trial, input_weight, output_weight
from .norm_optimal import check_weights

__all__ = ["ConstrainedNormOptimal"]

#: the safeguards a constrained law has unless told otherwise (immutable)
_DEFAULT_TRUST_REGION = TrustRegion()
_DEFAULT_BACKOFF = BackOff()


class ConstrainedNormOptimal(LearningLaw):
    """Norm-optimal ILC with constraints, solved as a sparse QP.

    Parameters
    ----------
    Q, R, S : weights
        Output, input-change and input weights (scalar, vector, matrix or ``(N, n, n)``);
        Q is masked by the reference each trial (point-to-point), ``S=0`` is plain NOILC.
    constraints : sequence of ConstraintGroup
        Groups on the predicted next trial (see :mod:`ilc_opt.constraints`).
    solver : str
        Primary QP solver: ``'auto'`` (HPIPM on this stage-ordered QP, see
        :func:`~ilc_opt.qp.solvers.choose_solvers`), ``'hpipm'``, ``'osqp'``, ``'clarabel'``,
        ``'piqp'`` or ``'qpsolvers:<name>'``.
    fallback : bool or sequence of str
        Interior-point fallback when the primary fails, is inaccurate (KKT residuals above
        tolerance) or claims infeasibility.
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
    trust_region : TrustRegion or None
        The adaptive bound on the step that the runner imposes (:mod:`ilc_opt.safety`);
        None: no bound.
    backoff : BackOff or None
        How the runner tightens each group by its learned prediction error; None: none.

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
    >>> sorted(update.violation_pred)
    ['u_box', 'u_rate']
    """

    name = "constrained"
    needs_model = True
    accepts_guard = True

    def __init__(
        self,
        Q: object = 1.0,
        R: object = 1e-3,
        S: object = 0.0,
        constraints: Sequence[ConstraintGroup] = (),
        solver: str = "auto",
        fallback: bool | Sequence[str] = True,
        eps_abs: float = 1e-5,
        eps_rel: float = 1e-5,
        violation_tol: float | None = None,
        soft_l1: float = 1.0,
        soft_l2: float = 1.0,
        diagnose: bool = True,
        osqp_settings: dict[str, Any] | None = None,
        trust_region: TrustRegion | None = _DEFAULT_TRUST_REGION,
        backoff: BackOff | None = _DEFAULT_BACKOFF,
    ) -> None:
        check_weights(Q, R, S)
        for nm, v in (("eps_abs", eps_abs), ("eps_rel", eps_rel)):
            if not (np.isfinite(v) and v > 0):
                raise ValueRangeError(f"{nm}: must be finite and > 0, got {v!r}")
        self.Q, self.R, self.S = Q, R, S
        self.constraints = tuple(constraints)
        self.diagnose = bool(diagnose)
        self.soft_l1, self.soft_l2 = soft_l1, soft_l2
        self.solver = QPSolver(solver, fallback=fallback, eps_abs=eps_abs, eps_rel=eps_rel,
                               violation_tol=violation_tol, osqp_settings=osqp_settings)
        self.trust_region = trust_region
        self.backoff = backoff
        self._qp: NormOptimalQP | None = None
        self._qp_soft: NormOptimalQP | None = None
        self._qp_relax: NormOptimalQP | None = None
        self.builds = 0

    def reset(self) -> None:
        """Drop the QP and the solver state (next update rebuilds)."""
        self._qp = None
        self._qp_soft = None
        self._qp_relax = None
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
        *,
        guard: Guard | None = None,
    ) -> LawUpdate:
        """Solve the constrained NOILC QP and return ``u + du``.

        Parameters
        ----------
        u, e, reference, ltv :
            As for every model-based law (``ltv`` carries the *measured* nominal signals,
            so each group's prediction is ``z_meas + G_z du``).
        guard : Guard, optional
            Trust-region radius and back-off margins imposed by the runner
            (:mod:`ilc_opt.safety`). With a guard, hard groups that cannot be met from the
            current trial (or whose solve fails) are relaxed to exact penalties (a recovery
            step, listed in ``relaxed``) instead of raising
            :class:`~ilc_opt.errors.InfeasibleError`.

        Returns
        -------
        LawUpdate
            With the solve record, the predicted error, output and group signals, the
            predicted violation per group (in each group's units) and the active rows.
        """
        u, e, ltv = check_model_trial(u, e, reference, ltv)
        N = ltv.N
        Qm = output_weight("Q", self.Q, reference)
        input_weight("R + S", expand_weight("R", self.R, N, ltv.nu)
                     + expand_weight("S", self.S, N, ltv.nu), N, ltv.nu, strict=True)
        tracked = np.any(Qm != 0, axis=(1, 2))
        groups = list(self.constraints)
        if guard is not None and self.trust_region is not None:
            # a target (equality rows) may lie beyond the region's reach from this trial:
            # as an exact penalty it is still met exactly whenever it can be, and the QP
            # stays feasible (interior-point solvers without an infeasibility certificate,
            # HPIPM, would otherwise stall on it)
            groups = [g.softened() if not g.soft and is_target(g, N) else g for g in groups]
            groups.append(_step_bounds(ltv, u, guard.radius))
        margins = dict(guard.margins) if guard is not None else {}
        cap = self.backoff.max_fraction if self.backoff is not None else 0.0
        qp, rebuilt = self._live_qp("_qp", ltv, groups, tracked)
        qp.fill(ltv, e, u, Qm, self.R, self.S, groups=None if rebuilt else groups,
                margins=margins, margin_cap=cap)
        res = self.solver.solve(qp)
        softened = False
        if not res.ok and guard is not None:
            # recovery: exact penalties on the violated groups first, then on every group
            first = set(guard.relax)
            tiers = [first, None] if first else [None]
            for tier in tiers:
                soft = [g if g.soft or g.name == _STEP_GROUP or (tier is not None and
                                                                g.name not in tier)
                        else g.softened() for g in groups]
                qp, rebuilt = self._live_qp("_qp_soft" if tier is None else "_qp_relax",
                                            ltv, soft, tracked)
                qp.fill(ltv, e, u, Qm, self.R, self.S, groups=None if rebuilt else soft,
                        margins=margins, margin_cap=cap)
                res = self.solver.solve(qp)
                softened = True
                if res.ok:
                    break
        if not res.ok:
            self._raise_failure(res, ltv, e, u, Qm, tracked, diagnose=not softened)
        split = qp.split(cast(np.ndarray, res.x))  # accepted: x is set
        du = split.du
        signals = _predicted_signals(ltv, split, self.constraints)
        pred = {g.name: group_violation(g, signals.__getitem__, N) for g in self.constraints}
        relaxed = tuple(g.name for g in self.constraints
                        if softened and not g.soft and pred[g.name] > 1e-6)
        # predicted change of the output, C dx + D du
        dy = np.einsum("tij,tj->ti", ltv.C, split.dx[:N]) + np.einsum("tij,tj->ti", ltv.D, du)
        e_pred = np.where(reference.mask, e - dy, 0.0)
        y_pred = None if ltv.y is None else ltv.y + dy
        info: dict[str, Any] = {
            "objective": qp.objective(cast(np.ndarray, res.x)),
            "rebuilt": rebuilt,
            "du_norm": float(np.linalg.norm(du)),
        }
        return LawUpdate(
            u + du, info, solve=res.record, e_pred=e_pred, y_pred=y_pred,
            signals_pred=signals, violation_pred=pred,
            active_rows=qp.group_active(cast(np.ndarray, res.x)), relaxed=relaxed,
        )

    def tracking_cost(self, e: np.ndarray, reference: Reference) -> float:
        """``||e||_Q^2`` with the law's (masked) output weight: the cost whose predicted
        and measured reductions drive the trust region."""
        Qm = output_weight("Q", self.Q, reference)
        return float(np.einsum("ti,tij,tj->", e, Qm, e))

    def _live_qp(
        self, slot: str, ltv: LTV, groups: Sequence[ConstraintGroup], tracked: np.ndarray
    ) -> tuple[NormOptimalQP, bool]:
        """The QP kept in ``slot``, rebuilt only when the structure changes."""
        qp = getattr(self, slot)
        if qp is not None and qp.matches(ltv, groups, tracked):
            return qp, False
        qp = NormOptimalQP(ltv, groups, tracked, soft_l1=self.soft_l1, soft_l2=self.soft_l2)
        setattr(self, slot, qp)
        self.builds += 1
        return qp, True

    def _raise_failure(
        self, res: QPResult, ltv: LTV, e: np.ndarray, u: np.ndarray, Qm: np.ndarray,
        tracked: np.ndarray, *, diagnose: bool,
    ) -> None:
        if res.infeasible and self.diagnose and diagnose:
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


#: name of the trust-region rows ``u_t - Delta <= u_t + du_t <= u_t + Delta``
_STEP_GROUP = "trust_region"


def _step_bounds(ltv: LTV, u: np.ndarray, radius: np.ndarray | None) -> LinearRows:
    """The trust region as rows on the inputs: ``|du_{t,i}| <= radius_i`` (none if None)."""
    N, nu = u.shape
    r = np.full(nu, np.inf) if radius is None else np.broadcast_to(
        np.asarray(radius, dtype=float), (nu,))
    return LinearRows(name=_STEP_GROUP, labels=ltv.input_labels, H=np.eye(nu),
                      lower=u - r, upper=u + r, samples=tuple(range(N)))


def _predicted_signals(
    ltv: LTV, split: QPSplit, groups: Sequence[ConstraintGroup]
) -> dict[str, np.ndarray]:
    """``s + Cx dx + Du du`` for every label the groups use."""
    N = ltv.N
    out: dict[str, np.ndarray] = {}
    for g in groups:
        for lab in getattr(g, "labels", ()):
            if lab not in out:
                sig = ltv.signal(lab)
                out[lab] = (np.asarray(sig.value, float)
                            + np.einsum("ti,ti->t", sig.Cx, split.dx[:N])
                            + np.einsum("ti,ti->t", sig.Du, split.du))
    return out
