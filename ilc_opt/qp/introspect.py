"""What a constrained update did: the solution, the active set, the multipliers, warnings.

:func:`introspect` turns an accepted solution ``(z, y)`` of a filled
:class:`~ilc_opt.qp.builder.NormOptimalQP` into a :class:`QPIntrospection`: the step
``du``, the predicted state change ``dx``, the slacks, the KKT residuals and, per
constraint group, a :class:`GroupActivity` with the group's rows ``H s`` along the
predicted next trial (the group's own
:meth:`~ilc_opt.core.constraints.ConstraintGroup.rows`), the bounds imposed on them (after
back-off), which rows are active and their multipliers.

A row is **active** when its predicted value lies within ``tol * (1 + |b|)`` of a finite
bound ``b`` (or beyond it), in the units of the group's rows. Its multiplier is the
sensitivity ``-dJ/db`` of the optimal cost ``J`` to that bound (positive at an upper
bound, negative at a lower one); by complementarity it is non-zero only on active rows.

The warning rules (:func:`configuration_warnings`, :func:`update_warnings`) are:

* **zero-width limits** (each group's
  :meth:`~ilc_opt.core.constraints.ConstraintGroup.configuration_warnings`): an
  :class:`~ilc_opt.core.constraints.InputRate` with ``max_rate = 0`` or a
  :class:`~ilc_opt.core.constraints.SignalBounds` with ``lower = upper`` on some label freezes
  that signal (to a constant, or to the bound) -- learning cannot shape it;
* **iterations**: the solve took more than ten times the typical iteration count (the
  median of the law's earlier solves with the same solver, at least three of them; before
  that :data:`TYPICAL_ITERATIONS` of the solver) and at least 20 more;
* **predicted growth**: the update predicts a larger tracked cost ``||e||_Q^2`` than the
  current one;
* **always active**: a group has an active limit row (``lower < upper``) at every one of
  its samples;
* **reference beyond a bound** (:func:`blocking_warning`): the update with the
  constraints predicts less than a tenth of the cost reduction that the same update
  without them (trust region kept) predicts, and the unconstrained prediction violates
  a group with active limit rows -- the bound, not the learning, sets the remaining
  error. (The check solves that second QP only when a limit row is active and the
  constrained update predicts less than a tenth of the current cost as reduction.)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.constraints import ConstraintGroup
from ..core.safety import apply_margin
from .builder import NormOptimalQP
from .kkt import KKTResiduals, kkt_residuals

__all__ = [
    "GroupActivity",
    "QPIntrospection",
    "introspect",
    "configuration_warnings",
    "update_warnings",
    "blocking_warning",
    "TYPICAL_ITERATIONS",
    "ACTIVE_TOL",
]

#: relative distance to a bound below which a row counts as active
ACTIVE_TOL = 1e-5
#: iteration counts of a well-conditioned update, per solver (before a law has its own)
TYPICAL_ITERATIONS = {"osqp": 200, "riccati_ipm": 15, "hpipm": 15, "piqp": 15, "clarabel": 15}


@dataclass(frozen=True)
class GroupActivity:
    """The rows of one constraint group at the solution, each array ``(n_samples, k)``.

    Attributes
    ----------
    name, unit : the group's name and the unit of its rows.
    samples : (n_samples,) int array, the samples the group constrains.
    rows : the predicted row values ``H s`` of the next trial (QP row units, e.g. squared
        rotor speeds).
    lower, upper : the bounds imposed on them (after back-off; ``-inf``/``inf`` for none).
    active : bool array, rows at (or beyond) a bound (see the module docstring).
    dual : multipliers ``-dJ/db`` (None when the solver returned none).
    slack : slacks of a soft group (None for a hard one).
    """

    name: str
    unit: str
    samples: np.ndarray
    rows: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    active: np.ndarray
    dual: np.ndarray | None = None
    slack: np.ndarray | None = None

    @property
    def n_active(self) -> int:
        """Number of active rows."""
        return int(np.count_nonzero(self.active))

    @property
    def n_rows(self) -> int:
        return int(self.active.size)

    @property
    def active_samples(self) -> np.ndarray:
        """The samples with at least one active row."""
        return self.samples[np.any(self.active, axis=1)]

    @property
    def limit_active(self) -> bool:
        """Whether some active row is a limit (``lower < upper``), not a target."""
        return bool(np.any(self.active & (self.lower < self.upper)))

    @property
    def always_active(self) -> bool:
        """Whether every sample of the group has an active limit row (an equality row,
        ``lower == upper``, is a target and always active: it does not count)."""
        limit = self.lower < self.upper
        if not np.any(limit):
            return False
        return bool(np.all(np.any(self.active & limit, axis=1)))

    def __repr__(self) -> str:
        k = self.rows.shape[1] if self.rows.ndim == 2 else 0
        return (f"GroupActivity({self.name!r}, {self.samples.size} samples x {k} rows, "
                f"{self.n_active} active" + (f" [{self.unit}]" if self.unit else "") + ")")


@dataclass
class QPIntrospection:
    """Everything an accepted constrained update knows about itself.

    Attributes
    ----------
    du : (N, nu) array, the step; ``dx`` : (N+1, nx), the predicted state change
        (``dx_0 = 0``); ``slack`` : the slacks of the soft rows (QP order).
    groups : dict of group name to :class:`GroupActivity` (the problem's groups, then the
        trust region when the runner imposed one, as ``"trust_region"``).
    kkt : the scaled KKT residuals of the solution (:mod:`ilc_opt.qp.kkt`).
    solver, iterations : who solved it and how many iterations it took.
    warnings : what looks wrong (see the module docstring), one line each.
    """

    du: np.ndarray
    dx: np.ndarray
    slack: np.ndarray
    groups: dict[str, GroupActivity]
    kkt: KKTResiduals
    solver: str = ""
    iterations: int = 0
    warnings: list[str] = field(default_factory=list)

    def active_rows(self) -> dict[str, int]:
        """Active-row count per group."""
        return {name: g.n_active for name, g in self.groups.items()}

    def __repr__(self) -> str:
        act = ", ".join(f"{n} {g.n_active}/{g.n_rows}" for n, g in self.groups.items())
        return (f"QPIntrospection({self.solver} {self.iterations} it, active: {act or '-'}; "
                f"kkt primal {self.kkt.primal:.1e} dual {self.kkt.dual:.1e}; "
                f"{len(self.warnings)} warning(s))")


def introspect(
    qp: NormOptimalQP,
    z: np.ndarray,
    y: np.ndarray | None,
    groups: Sequence[ConstraintGroup],
    signals: Callable[[str], np.ndarray],
    margins: Mapping[str, float | np.ndarray] | None = None,
    margin_cap: float = 0.5,
    *,
    solver: str = "",
    iterations: int = 0,
    tol: float = ACTIVE_TOL,
    kkt: KKTResiduals | None = None,
) -> QPIntrospection:
    """The :class:`QPIntrospection` of a solution ``(z, y)`` of a filled ``qp``.

    Parameters
    ----------
    qp : the QP, filled for this update.
    z, y : its solution and multipliers (OSQP convention; ``y`` may be None).
    groups : the groups the QP was built with, in order.
    signals : ``label -> (N,)`` predicted next-trial trajectory of every label they use.
    margins, margin_cap : the back-off the QP was filled with (see
        :meth:`NormOptimalQP.fill`), so the bounds are those imposed.
    solver, iterations : from the solve record.
    tol : relative distance to a bound that counts as active.
    kkt : the residuals the solver front end already measured (default: computed here).
    """
    split = qp.split(z)
    mult = qp.group_multipliers(z, y)
    out: dict[str, GroupActivity] = {}
    for g in groups:
        gr = g.rows(qp.N)
        rows = gr.evaluate(signals)
        lo, hi = apply_margin(gr.lower, gr.upper, (margins or {}).get(g.name, 0.0), margin_cap)
        lo, hi = np.broadcast_to(lo, rows.shape), np.broadcast_to(hi, rows.shape)
        active = np.zeros(rows.shape, dtype=bool)
        for b, beyond in ((lo, rows <= lo), (hi, rows >= hi)):
            fin = np.isfinite(b)
            bb = np.where(fin, b, 0.0)
            active |= fin & (beyond | (np.abs(rows - bb) <= tol * (1.0 + np.abs(bb))))
        dual, slack = mult.get(g.name, (None, None))
        out[g.name] = GroupActivity(g.name, g.unit, gr.samples, rows,
                                    np.array(lo), np.array(hi), active, dual, slack)
    if kkt is None:
        kkt = kkt_residuals(qp.P, qp.q, qp.A, qp.l, qp.u, z, y)
    return QPIntrospection(split.du, split.dx, split.slack, out, kkt, solver, iterations)


# ------------------------------------------------------------------ warnings
def configuration_warnings(groups: Sequence[ConstraintGroup]) -> list[str]:
    """Warnings about groups that freeze a signal (zero-width limits): each group's own
    :meth:`~ilc_opt.core.constraints.ConstraintGroup.configuration_warnings`, in order."""
    return [w for g in groups for w in g.configuration_warnings()]


def update_warnings(
    intro: QPIntrospection,
    J_now: float,
    J_pred: float,
    typical_iterations: float | None,
    *,
    skip: Sequence[str] = (),
) -> list[str]:
    """Warnings about one update (see the module docstring); ``skip``: group names not
    judged for being always active (the trust region)."""
    out = []
    typical = typical_iterations
    if typical is None:
        typical = TYPICAL_ITERATIONS.get(intro.solver.split(":")[0], 15)
    if intro.iterations > max(10.0 * typical, typical + 20):
        out.append(f"{intro.solver} took {intro.iterations} iterations (typical "
                   f"{typical:.0f}): an ill-conditioned or nearly infeasible QP")
    if np.isfinite(J_pred) and J_pred > J_now * (1.0 + 1e-9) + 1e-300:
        out.append(f"the update predicts the tracked cost to grow, {J_now:.4g} -> "
                   f"{J_pred:.4g}")
    for name, g in intro.groups.items():
        if name not in skip and g.always_active:
            out.append(f"group {name!r} is active at every one of its {g.samples.size} "
                       "samples: it, not the learning, shapes the input")
    return out


def blocking_warning(
    intro: QPIntrospection,
    J_now: float,
    J_pred: float,
    J_free: float,
    free_violation: Mapping[str, float],
    units: Mapping[str, str],
) -> str | None:
    """The "reference beyond a bound" warning (module docstring), or None.

    ``J_free`` is the predicted tracked cost of the update without the constraint groups
    and ``free_violation`` its predicted violation per group (group units).
    """
    gain, free_gain = J_now - J_pred, J_now - J_free
    if not (free_gain > 0 and gain < 0.1 * free_gain):
        return None
    blame = [n for n, v in free_violation.items()
             if v > 0 and n in intro.groups and intro.groups[n].limit_active]
    if not blame:
        return None
    need = ", ".join(f"{n} by {free_violation[n]:.3g}"
                     + (f" {units[n]}" if units.get(n) else "") for n in blame)
    return (f"the reference needs more than the bounds allow: without the limits the update "
            f"would exceed {need} and predict a tracked cost {J_free:.3g} instead of "
            f"{J_pred:.3g} (now {J_now:.3g})")
