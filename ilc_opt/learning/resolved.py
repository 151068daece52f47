"""A re-solved update carried into the trials that follow.

After a run, a constrained law can solve its last update again with other constraint
values (``law.set_constraint(...)``, then ``update = law.resolve()``). Passing that
update to the next run, ``run_trials(..., history=history, resolved=update)`` (or
``problem.run(..., history=history, resolved=update)``), makes it the update of the
history's last trial: its ``u_next`` is the input the next trial flies, and what it
predicted (error, constraint rows, violations) is what the next update is judged against,
as if the law had computed it in the run:

* the trial's ``update`` becomes it;
* its safeguard record (``safety``) keeps the trust radius and back-off the re-solve was
  computed with (``law.resolve()`` re-uses them) and takes the re-solved update's predicted cost
  (:func:`~ilc_opt.learning.learn.predicted_cost`), from which
  the next trial's reduction ratio is measured, and whether its step reaches the trust
  region; its action reads ``"re-solved"``.

The update must be one of the last trial's input: ``u_next - du`` is that trial's ``u``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..core.reference import Reference
from ..core.safety import TrustStep
from ..errors import ShapeError, ValueRangeError
from ..laws.base import LawUpdate, LearningLaw
from .learn import predicted_cost, repeating_error

__all__ = ["carry_resolved"]


def carry_resolved(
    records: Sequence[Any],
    update: LawUpdate,
    law: LearningLaw,
    reference: Reference,
    *,
    output_filter: Callable[[np.ndarray], np.ndarray] | None = None,
    trial_gain: float = 1.0,
) -> None:
    """Make ``update`` the update of the last of a run's trial ``records`` (in place;
    see the module docstring); ``output_filter`` and ``trial_gain`` are the run's.

    Raises
    ------
    ShapeError
        ``history`` has no trial, or ``update.u_next`` is not of its input's shape.
    ValueRangeError
        ``update`` is no solved update of the last trial's input (no ``du``, or
        ``u_next - du`` differs from the input that trial flew).
    """
    if not records:
        raise ShapeError("resolved: the history has no trial whose update it replaces")
    rec = records[-1]
    u = np.asarray(rec.u, dtype=float)
    u_next = np.asarray(update.u_next, dtype=float)
    if u_next.shape != u.shape:
        raise ShapeError(f"resolved: u_next has shape {u_next.shape}, trial {rec.trial} "
                         f"flew {u.shape}")
    intro = update.introspection
    if intro is None or np.shape(intro.du) != u.shape or not np.allclose(
            u_next - intro.du, u, rtol=1e-12, atol=1e-12 * (1.0 + float(np.abs(u).max()))):
        raise ValueRangeError(
            f"resolved: not an update of trial {rec.trial}'s input (expected what "
            "law.resolve() returns right after the run whose history is continued)")
    safety = rec.safety
    if safety is not None:
        y = np.asarray(rec.y, dtype=float)
        e_meas = reference.error(y if output_filter is None else output_filter(y))
        e = repeating_error(e_meas, records[-2].update if len(records) > 1 else None,
                            trial_gain)
        safety = replace(safety, action="re-solved",
                         J_pred=predicted_cost(law, e, e_meas, update.e_pred, reference,
                                               safety.innovation_cost, trial_gain))
        region = getattr(law, "trust_region", None)
        if region is not None and safety.radius is not None and safety.radius0 is not None:
            step = region.accepted(
                TrustStep(radius=np.asarray(safety.radius, dtype=float),
                          radius0=np.asarray(safety.radius0, dtype=float)),
                u.shape[1], np.asarray(intro.du, dtype=float))
            safety = replace(safety, radius_active=step.active)
    rec.u_next, rec.update, rec.safety = np.array(u_next, copy=True), update, safety
