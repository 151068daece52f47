"""Per-trial summary metrics measured on the plant (the rows of ``summary.json``).

Metrics are evaluated on the plant's true states when it reports them (simulated plants)
and on the measured outputs otherwise; ``error_norm`` and ``p2p_error_max`` are always
those of the measured error the law learns from. Which metrics a problem has is its
:func:`metric_registry` (see :mod:`ilc_opt.problems.domain`): the core metrics, the largest
violation of each of the problem's constraint groups by the trial (``violation_<group>``,
in the group's unit) and the metrics of the problem's domain.
"""

from __future__ import annotations

from typing import Any

from .._json import finite_or_none
from ..core.constraints import group_violation, is_target
from ..errors import LabelError
from ..learning.runner import TrialRecord
from ..problems.domain import (
    CORE_METRICS,
    TRUST_RADIUS,
    MetricRegistry,
    SignalLookup,
    activity_metric,
    safeguard_metrics,
    violation_metric,
)
from ..problems.problem import Problem
from .results import trial_row

__all__ = ["trial_metrics", "signal_lookup", "metric_registry"]


def signal_lookup(problem: Problem, record: TrialRecord) -> SignalLookup:
    """``label -> (N,)`` trajectory of a state, output, signal or input of a trial.

    A label that is both a state and an output (a quadrotor's ``x``) is read from the
    plant's states when it has them (a simulation's true position), otherwise from the
    measured output (which carries the measurement noise). A plant-side extra
    (``record.extras``) is found by its name after the model's labels.
    """
    model = problem.model
    N = record.u.shape[0]

    def values(label: str):
        if model is not None:
            if record.x is not None and label in model.state_labels:
                return record.x[:N, model.state_labels.index(label)]
            if label in model.output_labels:
                return record.y[:, model.output_labels.index(label)]
            if record.signals is not None and label in model.signal_labels:
                return record.signals[:, model.signal_labels.index(label)]
            if label in model.input_labels:
                return record.u[:, model.input_labels.index(label)]
        if label in record.extras:
            return record.extras[label]
        raise LabelError(f"metrics: signal {label!r} is not measured in this trial")

    return values


def metric_registry(problem: Problem) -> MetricRegistry:
    """The metrics of ``problem``'s summary rows, in display order: the core metrics,
    one violation metric per constraint group, for a QP law with safeguards the predicted
    violation and back-off per group, the active rows per group of the law (and of the
    trust region, with its radius), then the domain's metrics."""
    domain = problem.domain
    groups = list(problem.constraints or ())
    law = problem.law
    qp_law = bool(getattr(law, "accepts_guard", False))
    guarded = [m for g in groups if qp_law for m in safeguard_metrics(g)]
    N = problem.reference.N
    targets = {g.name for g in groups if is_target(g, N)}
    activity: list = []
    if qp_law:
        # a target's rows (equalities) are active by definition: no count of them
        activity = [activity_metric(g) for g in getattr(law, "constraints", ())
                    if g.name not in targets]
        if getattr(law, "trust_region", None) is not None:
            activity += [activity_metric("trust_region"), TRUST_RADIUS]
    return MetricRegistry([*CORE_METRICS,
                           *(violation_metric(g, g.name in targets) for g in groups),
                           *guarded, *activity,
                           *(domain.metrics if domain is not None else ())])


def trial_metrics(problem: Problem, record: TrialRecord) -> dict[str, Any]:
    """Summary metrics of one finished trial: the row :func:`ilc_opt.io.results.trial_row`
    derives from the record (error norms, timings, solver fields; None where not finite),
    completed by the violation of every constraint group (None when a group's signals are
    not measured) and the domain's metrics. Laws that report no solver get their own name
    and status ``"ok"`` (``"no update"`` when the run stopped before the update)."""
    row: dict[str, Any] = trial_row(record)
    if row["solver"] is None:
        row["solver"] = problem.law.name
    if row["status"] is None:
        row["status"] = "ok" if record.u_next is not None else "no update"
    values = signal_lookup(problem, record)
    for group in problem.constraints or ():
        try:
            viol: float | None = group_violation(group, values, record.u.shape[0])
        except LabelError:
            viol = None
        row[violation_metric(group).name] = viol
    safety = record.safety
    if safety is not None and getattr(problem.law, "accepts_guard", False):
        predicted, backoff = safety.predicted_violation, safety.margins_group
        for group in problem.constraints or ():
            pred_spec, back_spec = safeguard_metrics(group)
            row[pred_spec.name] = finite_or_none(predicted.get(group.name))
            row[back_spec.name] = finite_or_none(backoff.get(group.name))
    if problem.domain is not None:
        for key, val in problem.domain.measure(record, values).items():
            row[key] = finite_or_none(val)
    return row
