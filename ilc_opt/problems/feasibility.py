"""What would make a task feasible: the time scale at which the model meets the limits.

When a limit group stays violated over trials (:data:`ilc_opt.learning.learn.PERSISTENT_TRIALS`
in a row, or the law ended holding its best trial while outside the limits), the task may
ask for more than the plant can give within the limit. For a timed task, flying it slower
asks for less: stretched by the factor ``s`` in time, its accelerations scale by
``1 / s^2``. :func:`feasible_time_scale` finds the smallest ``s >= start`` at which the
model, flown with the input that tracks the task on the model (:func:`model_violation`),
meets every named group

.. math::

    s^* = \\min \\{ s \\ge s_0 : v_g(\\text{model at } s) = 0 \\;\\forall g \\},

by bisection on ``[start, stop]`` (the violation is taken to fall as the task slows); the
problem is rebuilt at each scale by a callable (a problem file's ``time_scale`` setting).
A group whose limit the plant enforces itself and reports
(:class:`~ilc_opt.core.saturation.Saturation`, the problem's ``saturation``) is met only
within both its own bounds and the plant's declared limits of its series, which measure
the group's quantity in its unit (RotorPy's commanded rotor speeds are the rotor-limit
rows in rad/s): the model, which may think the vehicle stronger than it is, then predicts
what the plant would clip. It is the model's prediction: the plant, which differs from it,
may need a little more.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..core.constraints import group_violation, row_values
from ..core.plants import Measurement
from ..errors import ConstraintError
from ..laws.norm_optimal import NormOptimal
from ..learning.learn import PERSISTENT_TRIALS, linearize_trial
from ..learning.runner import TrialHistory
from .problem import Problem

#: trials of unconstrained NOILC on the model that give the input the task needs
MODEL_ITERATIONS = 4

__all__ = ["MODEL_ITERATIONS", "model_violation", "feasible_time_scale", "persistently_violated",
           "time_scale_note"]


def model_violation(problem: Problem, groups: Sequence[str],
                    iterations: int = MODEL_ITERATIONS) -> dict[str, float]:
    """The violation of each named group (in its unit) by the model tracking the task: the
    input that unconstrained norm-optimal ILC learns in ``iterations`` trials on the model
    itself (from ``u0``, with the weights ``Q``, ``R`` of the problem's law when it has
    them), the model simulated from ``x0`` with its exogenous inputs, its auxiliary
    signals its own. This is the input the task needs, as the model sees it. A group with
    a measured saturation is violated also by its rows (in its unit) beyond the plant's
    declared limits, ``max(v_g, max_{t,k} excess(row_{t,k}))``
    (:meth:`~ilc_opt.core.saturation.Saturation.beyond`).

    Raises
    ------
    ConstraintError
        A name that is no constraint group of the problem, or a problem without a model.
    """
    model = problem.model
    if model is None:
        raise ConstraintError(f"problem {problem.name!r}: no model to predict the limits")
    by_name = {g.name: g for g in problem.constraints or ()}
    unknown = [g for g in groups if g not in by_name]
    if unknown:
        raise ConstraintError(f"problem {problem.name!r}: no constraint groups {unknown}")
    N = problem.reference.N
    u = np.zeros((N, model.nu)) if problem.u0 is None else np.asarray(problem.u0, float)
    x0 = np.zeros(model.nx) if problem.x0 is None else np.asarray(problem.x0, float)
    w = model.exog(problem.model_exog, N)
    law = NormOptimal(Q=getattr(problem.law, "Q", 1.0), R=getattr(problem.law, "R", 1e-3))
    for k in range(iterations + 1):
        sim = model.simulate(x0, u, w=w)
        lin = linearize_trial(model, u, Measurement(y=sim.y), x0, problem.model_exog,
                              signal_source="model")
        if k < iterations:
            u = law.update(u, problem.reference.error(sim.y), problem.reference, lin).u_next

    def values(lab: str) -> np.ndarray:
        return np.asarray(lin.signal(lab).value, dtype=float)

    out = {name: group_violation(by_name[name], values, N) for name in groups}
    for sat in problem.saturation:
        if sat.group in out:
            g = by_name[sat.group]
            rows = g.to_group_units(row_values(g, values, N)[0])
            out[sat.group] = max(out[sat.group], float(np.max(sat.beyond(rows), initial=0.0)))
    return out


def feasible_time_scale(
    build: Callable[[float], Problem],
    groups: Sequence[str],
    *,
    start: float = 1.0,
    stop: float = 4.0,
    tol: float = 0.01,
) -> float | None:
    """The smallest time scale in ``[start, stop]`` (to ``tol``) at which the model meets
    the named groups (:func:`model_violation` of ``build(s)``); ``start`` itself when it
    already does, None when even ``stop`` does not."""
    def meets(s: float) -> bool:
        return max(model_violation(build(s), groups).values(), default=0.0) <= 1e-9

    if meets(start):
        return float(start)
    if not meets(stop):
        return None
    lo, hi = float(start), float(stop)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if meets(mid) else (mid, hi)
    return hi


def persistently_violated(history: TrialHistory) -> list[str]:
    """The limit groups the last update found violated on ``PERSISTENT_TRIALS`` trials
    in a row, and, when the law ended holding its best trial, those the trial that
    started the hold violated."""
    last = history.records[-1].safety if history.records else None
    if last is None:
        return []
    out = [g for g, n in last.violated_for.items() if n >= PERSISTENT_TRIALS]
    start = next((r.safety for r in history.records if r.safety is not None and r.safety.held),
                 None)
    if last.held and start is not None:
        out += [g for g, n in start.violated_for.items() if n >= 1 and g not in out]
    return out


def time_scale_note(groups: Sequence[str], scale: float | None, stop: float = 4.0,
                    start: float | None = None) -> str:
    """The sentence for the warning and ``summary.json``; ``start`` is the time scale
    flown (when the model meets the limits there, slowing down is no remedy: what breaks
    them is what the model does not predict)."""
    names = ", ".join(repr(g) for g in groups)
    if scale is None:
        return (f"{names}: the model predicts the limits not met even at time_scale "
                f"{stop:g}")
    if start is not None and scale <= start:
        return (f"{names}: the model predicts the limits met at the time_scale flown "
                f"({start:g}), so what breaks them is what the model does not predict "
                "(the plant's trial-to-trial scatter, a model error): a larger back-off or "
                "margin on the group, not a slower task")
    return (f"{names}: the model predicts the limits met at time_scale >= {scale:.3g} "
            "(--set time_scale)")
