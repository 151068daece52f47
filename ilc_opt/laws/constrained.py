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

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from .._vec import norm as vec_norm
from ..core.constraints import ConstraintGroup, LinearRows, group_violation, is_target
from ..core.ltv import LTV
from ..core.reference import Reference
from ..core.safety import BackOff, Guard, KeepBest, TrustRegion
from ..core.weights import expand_weight, weighted_sq_norm
from ..errors import ConstraintError, SolverError, ValueRangeError
from ..qp.builder import NormOptimalQP, QPSplit
from ..qp.diagnose import diagnose_infeasibility, raise_infeasible
from ..qp.introspect import (
    QPIntrospection,
    blocking_warning,
    configuration_warnings,
    introspect,
    update_warnings,
)
from ..qp.kkt import KKTResiduals
from ..qp.solvers import QPResult, QPSolver
from .base import LawUpdate, LearningLaw
from .checks import check_model_trial, input_weight, output_weight
from .norm_optimal import check_weights

__all__ = ["ConstrainedNormOptimal"]

#: the safeguards a constrained law has unless told otherwise (immutable)
_DEFAULT_TRUST_REGION = TrustRegion()
_DEFAULT_BACKOFF = BackOff()
_DEFAULT_KEEP_BEST = KeepBest()


@dataclass
class _KeptQP:
    """One QP kept alive across trials: refilled while its structure stays, rebuilt when
    it changes (``None`` before the first solve)."""

    qp: NormOptimalQP | None = None

    def refresh(
        self, ltv: LTV, groups: Sequence[ConstraintGroup], tracked: np.ndarray,
        soft_l1: float, soft_l2: float,
    ) -> tuple[NormOptimalQP, bool]:
        """The kept QP if it matches the structure (N, sizes, ``groups``, ``tracked``),
        else a new one, which is kept; and whether it was rebuilt."""
        if self.qp is not None and self.qp.matches(ltv, groups, tracked):
            return self.qp, False
        self.qp = NormOptimalQP(ltv, groups, tracked, soft_l1=soft_l1, soft_l2=soft_l2)
        return self.qp, True


@dataclass
class _LiveQPs:
    """The QPs a constrained law keeps alive, one per way it poses an update (each keeps
    its own pattern, so switching between them refills instead of rebuilding).

    Attributes
    ----------
    update : _KeptQP
        The update as posed: the groups with their back-off (and the trust region).
    backoff_penalty : _KeptQP
        The groups hard at their own bounds, their back-off as exact-penalty copies (a
        back-off the trial cannot meet).
    relax_violated : _KeptQP
        The groups the trial violates as exact penalties (the first recovery tier).
    relax_all : _KeptQP
        Every hard group as an exact penalty (the last recovery tier).
    unconstrained : _KeptQP
        The update without the groups (the trust region kept): the check whether the
        groups block the reference.
    """

    update: _KeptQP = field(default_factory=_KeptQP)
    backoff_penalty: _KeptQP = field(default_factory=_KeptQP)
    relax_violated: _KeptQP = field(default_factory=_KeptQP)
    relax_all: _KeptQP = field(default_factory=_KeptQP)
    unconstrained: _KeptQP = field(default_factory=_KeptQP)


class ConstrainedNormOptimal(LearningLaw):
    """Norm-optimal ILC with constraints, solved as a sparse QP.

    Parameters
    ----------
    Q, R, S : weights
        Output, input-change and input weights (scalar, vector, matrix or ``(N, n, n)``);
        Q is masked by the reference each trial (point-to-point), ``S=0`` is plain NOILC.
    constraints : sequence of ConstraintGroup
        Groups on the predicted next trial (see :mod:`ilc_opt.core.constraints`).
    solver : str
        Primary QP solver: ``'auto'`` (the compiled Riccati interior point, else HPIPM, on
        this stage-ordered QP, see
        :func:`~ilc_opt.qp.solvers.choose_solvers`), ``'riccati_ipm'``, ``'hpipm'``,
        ``'osqp'``, ``'clarabel'``, ``'piqp'``, any other registered backend
        (:func:`~ilc_opt.qp.register_backend`) or ``'qpsolvers:<name>'``.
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
        The adaptive bound on the step that the runner imposes (:mod:`ilc_opt.core.safety`);
        None: no bound.
    backoff : BackOff or None
        How the runner tightens each group by its learned prediction error; None: none.
    keep_best : KeepBest or None
        How the runner keeps to the best trial (undoes an update whose trial is worse than
        it, holds its input after repeated ones); None: never.

    Examples
    --------
    One update of a sampled double integrator with an input box and an input-rate limit
    (per sample); the predicted violations are reported per group:

    >>> import numpy as np
    >>> from ilc_opt import LinearModel, Reference
    >>> from ilc_opt.core.constraints import InputRate, SignalBounds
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

    What the solution did: the active rows per group (sample indices), their multipliers
    (non-zero only on active rows) and the warnings of the update:

    >>> rate = update.introspection.groups["u_rate"]
    >>> bool(rate.n_active > 0), bool(np.all(rate.dual[~rate.active] == 0.0) or
    ...                                np.abs(rate.dual[~rate.active]).max() < 1e-6)
    (True, True)

    A constraint's values changed and the update solved again on the same data; the QP
    is refilled, not rebuilt, because only values changed:

    >>> builds = law.builds
    >>> _ = law.set_constraint("u_rate", max_rate=0.1)
    >>> again = law.resolve()
    >>> law.builds == builds, bool(np.abs(np.diff(again.u_next[:, 0])).max() <= 0.1 + 1e-4)
    (True, True)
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
        keep_best: KeepBest | None = _DEFAULT_KEEP_BEST,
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
        self.keep_best = keep_best
        # the update without the groups (the "reference beyond a bound" check) has its own
        # solver, so that the main QP's backend stays set up on its pattern
        self._free_solver = QPSolver(solver, fallback=fallback, eps_abs=eps_abs,
                                     eps_rel=eps_rel, violation_tol=violation_tol,
                                     osqp_settings=osqp_settings)
        self._clear_live()
        self.builds = 0

    def _clear_live(self) -> None:
        """No live QP, no solver statistics, no last update (a new law's state)."""
        self._qps = _LiveQPs()
        self._iterations: dict[str, list[int]] = {}
        self._last: tuple[Any, ...] | None = None

    def reset(self) -> None:
        """Drop the QP and the solver state (next update rebuilds)."""
        self._clear_live()
        self.solver.reset()
        self._free_solver.reset()

    def __deepcopy__(self, memo: dict[int, Any]) -> ConstrainedNormOptimal:
        """A law of the same configuration (weights, groups, solver settings, safeguards)
        without the live QPs and solver set-ups, which hold the solvers' native workspaces
        and cannot be copied: the copy builds its own at its first update, as a new law
        does (``builds`` starts at 0)."""
        new = object.__new__(type(self))
        memo[id(self)] = new
        live = ("_qps", "_iterations", "_last")
        new.__dict__.update({k: copy.deepcopy(v, memo) for k, v in vars(self).items()
                             if k not in live})
        new._clear_live()
        new.builds = 0
        return new

    def set_constraint(self, name: str, **values: Any) -> ConstraintGroup:
        """Replace fields of the group ``name`` (e.g. ``upper=2.0``, ``max_rate=0.1``,
        ``soft=True``) and return the new group.

        Changing only values (bounds, rates, coefficients of the same pattern, weights)
        keeps the live QP: the next :meth:`update` or :meth:`resolve` refills it and the
        solver is only updated (``builds`` does not change). Changing labels, samples or
        the coefficient pattern rebuilds it.

        Raises
        ------
        ConstraintError
            No group of that name, or a field the group does not have.
        """
        names = [g.name for g in self.constraints]
        if name not in names:
            raise ConstraintError(f"set_constraint: no group {name!r}; groups: {names}")
        k = names.index(name)
        try:
            new = dataclasses.replace(self.constraints[k], **values)
        except TypeError as exc:
            raise ConstraintError(f"set_constraint({name!r}): {exc}") from None
        self.constraints = (*self.constraints[:k], new, *self.constraints[k + 1:])
        return new

    def resolve(self, *, guard: Guard | None = None) -> LawUpdate:
        """Solve the last update again on the same trial data (after
        :meth:`set_constraint`, say); ``guard`` defaults to the last update's.

        Raises
        ------
        ConstraintError
            No update has been computed yet.
        """
        if self._last is None:
            raise ConstraintError("resolve: no update computed yet (call update first)")
        u, e, reference, ltv, last_guard = self._last
        return self.update(u, e, reference, ltv, guard=last_guard if guard is None else guard)

    @property
    def qp(self) -> NormOptimalQP | None:
        """The live QP (after the first update)."""
        return self._qps.update.qp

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
            (:mod:`ilc_opt.core.safety`). With a guard, a back-off that cannot be met from the
            current trial becomes an exact penalty while the groups stay hard at their own
            bounds; hard groups that cannot be met at all (or whose solve fails) are
            relaxed to exact penalties (a recovery step, listed in ``relaxed``) instead of
            raising :class:`~ilc_opt.errors.InfeasibleError`.

        Returns
        -------
        LawUpdate
            With the solve record, the predicted error, output and group signals, the
            predicted violation per group (in each group's units) and the active rows.
        """
        u, e, ltv = check_model_trial(u, e, reference, ltv)
        self._last = (u, e, reference, ltv, guard)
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

        def solve(kept: _KeptQP, gs: list[ConstraintGroup],
                  ms: Mapping[str, float | np.ndarray]) -> tuple[NormOptimalQP, bool, QPResult]:
            """Refill (or build) the QP ``kept`` for the groups ``gs`` with the margins
            ``ms`` and solve it."""
            qp, rebuilt = self._live_qp(kept, ltv, gs, tracked)
            qp.fill(ltv, e, u, Qm, self.R, self.S, groups=None if rebuilt else gs,
                    margins=ms, margin_cap=cap)
            return qp, rebuilt, self.solver.solve(qp)

        qp, rebuilt, res = solve(self._qps.update, groups, margins)
        softened = False
        if not res.ok and guard is not None and any(
                np.any(np.asarray(m) > 0) for m in margins.values()):
            # the back-off cannot be met from this trial: keep every limit hard at its own
            # bounds and make only the tightening an exact penalty, so the update still
            # never plans beyond a limit
            lv, lv_margins = _backoff_as_penalty(groups, margins)
            qp, rebuilt, res = solve(self._qps.backoff_penalty, lv, lv_margins)
            if res.ok:
                groups, margins = lv, lv_margins
        if not res.ok and guard is not None:
            # recovery: exact penalties on the violated groups first, then on every group
            first = set(guard.relax)
            tiers = [first, None] if first else [None]
            for tier in tiers:
                soft = [g if g.soft or g.name == _STEP_GROUP or (tier is not None and
                                                                g.name not in tier)
                        else g.softened() for g in groups]
                kept = self._qps.relax_all if tier is None else self._qps.relax_violated
                qp, rebuilt, res = solve(kept, soft, margins)
                softened = True
                if res.ok:
                    break
        if not res.ok:
            self._raise_failure(res, ltv, e, u, Qm, tracked, diagnose=not softened)
        z = cast(np.ndarray, res.x)  # accepted: x is set
        split = qp.split(z)
        du = split.du
        signals = _predicted_signals(ltv, split, groups)
        pred = {g.name: group_violation(g, signals.__getitem__, N) for g in self.constraints}
        relaxed = tuple(g.name for g in self.constraints
                        if softened and not g.soft and pred[g.name] > 1e-6)
        e_pred, y_pred = _predicted_error(ltv, split, e, reference)
        rec = res.record
        intro = introspect(qp, z, res.y, qp.groups, signals.__getitem__, margins, cap,
                           solver=rec.solver, iterations=rec.iterations,
                           kkt=KKTResiduals(rec.rel_violation, rec.dual_res, rec.compl_res,
                                            rec.max_violation, rec.objective))
        intro.warnings = self._warnings(intro, ltv, e, u, e_pred, Qm, reference, tracked,
                                        guard)
        info: dict[str, Any] = {
            "objective": qp.objective(z),
            "rebuilt": rebuilt,
            "du_norm": vec_norm(du),
        }
        used = {lab for g in self.constraints for lab in g.labels}
        return LawUpdate(
            u + du, info, solve=res.record, e_pred=e_pred, y_pred=y_pred,
            signals_pred={k: v for k, v in signals.items() if k in used},
            violation_pred=pred, active_rows=intro.active_rows(), relaxed=relaxed,
            introspection=intro, warnings=list(intro.warnings),
        )

    def _warnings(
        self, intro: QPIntrospection, ltv: LTV, e: np.ndarray, u: np.ndarray,
        e_pred: np.ndarray, Qm: np.ndarray, reference: Reference, tracked: np.ndarray,
        guard: Guard | None,
    ) -> list[str]:
        """The warnings of :mod:`ilc_opt.qp.introspect` for this update."""
        J_now = weighted_sq_norm(Qm, e)
        J_pred = weighted_sq_norm(Qm, e_pred)
        seen = self._iterations.setdefault(intro.solver, [])
        typical = float(np.median(seen)) if len(seen) >= 3 else None
        seen.append(int(intro.iterations))
        out = configuration_warnings(self.constraints)
        out += update_warnings(intro, J_now, J_pred, typical, skip=(_STEP_GROUP,))
        # limits only (a target group is always active); and only when the update gains
        # less than a tenth of the cost: else no update without the groups is 10x better
        own = [g for g in self.constraints if intro.groups[g.name].limit_active]
        if own and J_now - J_pred < 0.1 * J_now:
            free = self._free_update(ltv, e, u, Qm, tracked, guard)
            if free is not None:
                e_free, _ = _predicted_error(ltv, free, e, reference)
                sig = _predicted_signals(ltv, free, own)
                viol = {g.name: group_violation(g, sig.__getitem__, ltv.N) for g in own}
                J_free = weighted_sq_norm(Qm, e_free)
                msg = blocking_warning(intro, J_now, J_pred, J_free, viol,
                                       {g.name: g.unit for g in own})
                if msg:
                    out.append(msg)
        return out

    def _free_update(
        self, ltv: LTV, e: np.ndarray, u: np.ndarray, Qm: np.ndarray, tracked: np.ndarray,
        guard: Guard | None,
    ) -> QPSplit | None:
        """The same update without the constraint groups (the trust region kept), or None
        when it is not solved."""
        groups = ([_step_bounds(ltv, u, guard.radius)]
                  if guard is not None and self.trust_region is not None else [])
        qp, rebuilt = self._live_qp(self._qps.unconstrained, ltv, groups, tracked,
                                   count=False)
        qp.fill(ltv, e, u, Qm, self.R, self.S, groups=None if rebuilt else groups)
        res = self._free_solver.solve(qp)
        return qp.split(res.x) if res.ok and res.x is not None else None

    def tracking_cost(self, e: np.ndarray, reference: Reference) -> float:
        """``||e||_Q^2`` with the law's (masked) output weight: the cost whose predicted
        and measured reductions drive the trust region."""
        Qm = output_weight("Q", self.Q, reference)
        return weighted_sq_norm(Qm, e)

    def _live_qp(
        self, kept: _KeptQP, ltv: LTV, groups: Sequence[ConstraintGroup], tracked: np.ndarray,
        *, count: bool = True,
    ) -> tuple[NormOptimalQP, bool]:
        """The QP ``kept``, rebuilt only when the structure changes (``builds`` counts the
        rebuilds of the update's QPs; ``count=False`` for the check QP)."""
        qp, rebuilt = kept.refresh(ltv, groups, tracked, self.soft_l1, self.soft_l2)
        self.builds += int(count and rebuilt)
        return qp, rebuilt

    def _raise_failure(
        self, res: QPResult, ltv: LTV, e: np.ndarray, u: np.ndarray, Qm: np.ndarray,
        tracked: np.ndarray, *, diagnose: bool,
    ) -> None:
        if res.infeasible and self.diagnose and diagnose:
            diag = diagnose_infeasibility(
                ltv, e, u, Qm, self.R, self.S, self.constraints, tracked,
            )
            raise_infeasible(diag, res.record)
        tried = [res.record, *res.record.attempts]
        desc = "; ".join(f"{a.solver}: {a.status} ({a.reason})" for a in tried)
        raise SolverError(
            f"{self.name}: no QP solver produced an acceptable update ({desc})",
            solver=res.record.solver, status=res.record.status,
            groups=tuple(g.name for g in self.constraints),
        )


#: name of the trust-region rows ``u_t - Delta <= u_t + du_t <= u_t + Delta``
_STEP_GROUP = "trust_region"
#: suffix of the soft copy of a group that carries its back-off (see _backoff_as_penalty)
BACKOFF_SUFFIX = ":backoff"


def _backoff_as_penalty(
    groups: Sequence[ConstraintGroup], margins: Mapping[str, float | np.ndarray]
) -> tuple[list[ConstraintGroup], dict[str, float | np.ndarray]]:
    """Groups with a back-off twice: hard at their own bounds (no margin) and as an
    exact-penalty copy ``<name>:backoff`` at the tightened bounds."""
    out: list[ConstraintGroup] = []
    out_margins: dict[str, float | np.ndarray] = {}
    for g in groups:
        m = margins.get(g.name, 0.0)
        out.append(g)
        if g.soft or g.name == _STEP_GROUP or not np.any(np.asarray(m) > 0):
            if g.name in margins:
                out_margins[g.name] = m
            continue
        copy = dataclasses.replace(g.softened(), name=g.name + BACKOFF_SUFFIX)
        out.append(copy)
        out_margins[copy.name] = m
    return out, out_margins


def _step_bounds(ltv: LTV, u: np.ndarray, radius: np.ndarray | None) -> LinearRows:
    """The trust region as rows on the inputs: ``|du_{t,i}| <= radius_i`` (none if None)."""
    N, nu = u.shape
    r = np.full(nu, np.inf) if radius is None else np.broadcast_to(
        np.asarray(radius, dtype=float), (nu,))
    return LinearRows(name=_STEP_GROUP, labels=ltv.input_labels, H=np.eye(nu),
                      lower=u - r, upper=u + r, samples=tuple(range(N)))


def _predicted_error(
    ltv: LTV, split: QPSplit, e: np.ndarray, reference: Reference
) -> tuple[np.ndarray, np.ndarray | None]:
    """Predicted next-trial error ``e - (C dx + D du)`` (tracked entries) and output."""
    N = ltv.N
    dy = (np.einsum("tij,tj->ti", ltv.C, split.dx[:N])
          + np.einsum("tij,tj->ti", ltv.D, split.du))
    e_pred = np.where(reference.mask, e - dy, 0.0)
    return e_pred, None if ltv.y is None else ltv.y + dy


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
