"""Per-trial summary metrics measured on the plant (the rows of ``summary.json``).

Metrics are evaluated on the plant's true states when it reports them (simulated plants)
and on the measured outputs otherwise; ``error_norm`` and ``p2p_error_max`` are always
those of the measured error the law learns from. Generic metrics: ``error_norm``,
``p2p_error_max``, ``constraint_violation_max`` (largest violation of the problem's
constraint groups by the trial, each in its group's units — m, m/s, rad/s for rotor
speeds), ``update_seconds``, ``solver`` and ``status`` of the update. Inspection tasks add
``waypoint_error_max`` [m], ``cable_deviation_max`` [m], ``dock_position_error`` [m],
``dock_speed`` [m/s], and a quadrotor plant adds ``rotor_speed_min``/``rotor_speed_max``
[rad/s]: the speeds the total commanded wrench asks of the rotors (before any actuator
clipping, so a violated limit is visible rather than hidden by saturation).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .constraints import group_violation
from .errors import LabelError
from .problem import Problem
from .results import trial_row
from .runner import TrialRecord

__all__ = ["trial_metrics", "signal_lookup", "problem_constraints"]


def signal_lookup(problem: Problem, record: TrialRecord) -> Callable[[str], np.ndarray]:
    """``label -> (N,)`` trajectory of a state, output, signal or input of a trial.

    A label that is both a state and an output (a quadrotor's ``x``) is read from the
    plant's states when it has them (a simulation's true position), otherwise from the
    measured output (which carries the measurement noise).
    """
    model = problem.model
    N = record.u.shape[0]

    def values(label: str) -> np.ndarray:
        if model is not None:
            if record.x is not None and label in model.state_labels:
                return record.x[:N, model.state_labels.index(label)]
            if label in model.output_labels:
                return record.y[:, model.output_labels.index(label)]
            if record.signals is not None and label in model.signal_labels:
                return record.signals[:, model.signal_labels.index(label)]
            if label in model.input_labels:
                return record.u[:, model.input_labels.index(label)]
        raise LabelError(f"metrics: signal {label!r} is not measured in this trial")

    return values


def problem_constraints(problem: Problem) -> list:
    """The constraint groups the problem is judged against (law's, else the task's)."""
    groups = getattr(problem.law, "constraints", None)
    if groups:
        return list(groups)
    return list(getattr(problem.task, "constraints", []) or [])


def _position_velocity(problem: Problem, record: TrialRecord) -> tuple[np.ndarray, ...]:
    values = signal_lookup(problem, record)
    pos = np.stack([values(c) for c in ("x", "y", "z")], axis=1)
    vel = np.stack([values(c) for c in ("dx", "dy", "dz")], axis=1)
    return pos, vel


def trial_metrics(problem: Problem, record: TrialRecord) -> dict[str, Any]:
    """Summary metrics of one finished trial (see the module docstring): the row
    :func:`ilc_opt.results.trial_row` derives from the record (error norms, timings, solver
    fields; None where not finite), completed by what is measured on the plant. Laws that
    report no solver get their own name and status ``"ok"`` (``"no update"`` when the run
    stopped before the update)."""
    row: dict[str, Any] = trial_row(record)
    if row["solver"] is None:
        row["solver"] = getattr(problem.law, "name", "law")
    if row["status"] is None:
        row["status"] = "ok" if record.u_next is not None else "no update"
    groups = problem_constraints(problem)
    values = signal_lookup(problem, record)
    viol = {}
    for g in groups:
        try:
            viol[g.name] = group_violation(g, values, record.u.shape[0])
        except LabelError:
            continue
    row["constraint_violation_max"] = max(viol.values()) if viol else None
    row["constraint_violation"] = viol
    spec = getattr(problem.task, "metrics_spec", None)
    if spec is not None and record.x is not None:
        from .tasks.metrics import task_metrics

        pos, vel = _position_velocity(problem, record)
        for key, val in task_metrics(spec, pos, vel).items():
            row[key] = val if np.isfinite(val) else None
    vehicle = problem.vehicle
    if vehicle is not None and record.signals is not None and problem.model is not None:
        try:
            U = np.stack([values(f"U{i}") for i in range(1, 5)], axis=1)
        except LabelError:
            U = None
        if U is not None:
            speeds = vehicle.rotor_speeds(U)
            row["rotor_speed_min"] = float(speeds.min())
            row["rotor_speed_max"] = float(speeds.max())
    return row
