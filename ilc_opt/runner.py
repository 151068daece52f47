"""The trial runner: run a trial, measure, linearise, learn, repeat.

Trial j applies ``u_j``, measures ``y_j`` on the plant, forms ``e_j = r - y_j`` (tracked
entries only) and computes ``u_{j+1}`` with the learning law; model-based laws get the
exact LTV linearisation of the model along the measured trial (states from the plant when
it has them, otherwise a simulation of the model with ``u_j``), recomputed every trial
(thesis 6.17–6.21). Every finished trial is kept: divergence (non-finite error or growth
past ``divergence_factor`` times the first error), a plant failure or a solver failure
stops the run with a status and a message instead of losing the history.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validate import as_array
from .errors import IlcError, ShapeError
from .laws.base import LearningLaw
from .ltv import LTV
from .model import Model, Trajectory
from .plants import Measurement, Plant, as_plant
from .reference import Reference

__all__ = ["TrialRecord", "TrialHistory", "run_trials", "linearize_trial"]


@dataclass
class TrialRecord:
    """One finished trial and the update computed from it."""

    trial: int
    u: np.ndarray
    y: np.ndarray
    e: np.ndarray
    error_norm: float
    channel_norms: np.ndarray
    p2p_error_max: float
    u_next: np.ndarray | None = None
    x: np.ndarray | None = None
    signals: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class TrialHistory:
    """All finished trials of a run, with how the run ended.

    ``status`` is ``"completed"``, ``"diverged"`` or ``"failed"``; ``message`` explains.
    """

    records: list[TrialRecord] = field(default_factory=list)
    status: str = "completed"
    message: str = ""

    @property
    def error_norms(self) -> np.ndarray:
        return np.array([r.error_norm for r in self.records])

    @property
    def p2p_error_max(self) -> np.ndarray:
        return np.array([r.p2p_error_max for r in self.records])

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, k: int) -> TrialRecord:
        return self.records[k]


def linearize_trial(
    model: Model,
    u: np.ndarray,
    meas: Measurement,
    x0: np.ndarray,
    model_exog: np.ndarray | Mapping[str, np.ndarray] | None,
) -> LTV:
    """LTV linearisation of ``model`` along a measured trial (see the module docstring)."""
    N = u.shape[0]
    w = model.exog(model_exog, N)
    if meas.x is not None and meas.x.shape == (N + 1, model.nx):
        sig = meas.signals if meas.signals is not None else np.zeros((0, 0))
        traj = Trajectory(x=meas.x, u=u, w=w, y=meas.y, p=model.params(), signals=sig)
    else:
        sim = model.simulate(x0, u, w=w)
        y = meas.y if meas.y.shape == sim.y.shape else sim.y
        traj = Trajectory(x=sim.x, u=u, w=w, y=y, p=sim.p, signals=sim.signals)
    return model.linearize(traj)


def run_trials(
    model: Model | None,
    plant: Plant | Callable[[np.ndarray], object],
    reference: Reference,
    law: LearningLaw,
    trials: int = 10,
    u0: np.ndarray | None = None,
    *,
    x0: np.ndarray | None = None,
    model_exog: np.ndarray | Mapping[str, np.ndarray] | None = None,
    ltv: LTV | None = None,
    history: TrialHistory | None = None,
    callback: Callable[[TrialRecord, TrialHistory], None] | None = None,
    divergence_factor: float = 1e3,
    output_filter: Callable[[np.ndarray], np.ndarray] | None = None,
) -> TrialHistory:
    """Run ``trials`` ILC trials and return their history.

    Parameters
    ----------
    model : the learning model (None for model-free laws or when ``ltv`` is given).
    plant : a :class:`Plant` or a callable ``u -> y``.
    reference : targets and tracked entries, ``(N, ny)``.
    law : the learning law.
    trials : number of trials to run (including those already in ``history``).
    u0 : first-trial input ``(N, nu)`` (default zeros).
    x0 : model initial state for linearising when the plant returns no states.
    model_exog : the model's known exogenous inputs (e.g. the controller reference).
    ltv : a fixed linear model to use every trial instead of re-linearising.
    history : a previous, unfinished run to continue (resume): its last ``u_next`` is
        applied next.
    callback : called after every finished trial (saving, progress display).
    divergence_factor : stop when the error norm exceeds this times the first one.
    output_filter : applied to the measured outputs before the error the law learns from
        is formed (e.g. :class:`~ilc_opt.filters.ZeroPhaseLowpass`); the recorded ``y``
        and error norms are those of the raw measurement.

    Examples
    --------
    Six trials of norm-optimal ILC on a simulated plant (here the model itself):

    >>> import numpy as np
    >>> from ilc_opt import LinearModel, NormOptimal, Reference, SimulatedPlant, run_trials
    >>> model = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
    ...                     dt=0.1)
    >>> ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 60))[:, None])
    >>> plant = SimulatedPlant(model, x0=[0.0, 0.0])
    >>> history = run_trials(model, plant, ref, NormOptimal(Q=1.0, R=1e-4), trials=6)
    >>> history.status, len(history)
    ('completed', 6)
    >>> bool(history.error_norms[-1] < 0.01 * history.error_norms[0])
    True
    """
    plant = as_plant(plant)
    N, ny = reference.N, reference.ny
    nu = model.nu if model is not None else (ltv.nu if ltv is not None else None)
    if nu is None and history is not None and history.records:
        nu = history.records[-1].u.shape[1]
    if nu is None:
        if u0 is None:
            raise ShapeError("u0: required when neither a model nor an ltv is given")
        nu = np.asarray(u0).shape[1]
    if law.needs_model and model is None and ltv is None:
        raise ShapeError(f"law {law.name!r} needs a model (or a fixed ltv) to learn from")
    history = history if history is not None else TrialHistory()
    if history.records:
        u = history.records[-1].u_next
        if u is None:
            raise ShapeError("history: the last trial has no computed next input to resume")
    else:
        u = np.zeros((N, nu)) if u0 is None else as_array("u0", u0, (N, nu))
    if x0 is None and model is not None:
        x0 = np.zeros(model.nx)
    history.status, history.message = "completed", ""
    first = history.records[0].error_norm if history.records else None
    for j in range(len(history.records), trials):
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        try:
            meas = plant.run(u, j)
        except IlcError as exc:
            history.status, history.message = "failed", f"trial {j}: plant failed: {exc}"
            break
        timings["plant"] = time.perf_counter() - t0
        y = as_array(f"trial {j}: measured y", meas.y, (N, ny), finite=False)
        e = reference.error(y)
        err = float(np.linalg.norm(e))
        tracked = np.abs(e[reference.mask])
        record = TrialRecord(
            trial=j, u=u, y=y, e=e, error_norm=err,
            channel_norms=reference.channel_norms(e),
            p2p_error_max=float(tracked.max()) if tracked.size else 0.0,
            x=meas.x, signals=meas.signals, timings=timings,
        )
        first = err if first is None else first
        if not np.isfinite(err) or err > divergence_factor * max(first, 1e-300):
            history.status = "diverged"
            history.message = (f"trial {j}: error norm {err:.3e} is non-finite or exceeds "
                               f"{divergence_factor:g} x the first trial's {first:.3e}")
            _finish(history, record, callback)
            break
        try:
            lin = ltv
            e_learn = e if output_filter is None else reference.error(output_filter(y))
            if law.needs_model and lin is None:
                t1 = time.perf_counter()
                lin = linearize_trial(model, u, meas, x0, model_exog)
                timings["linearize"] = time.perf_counter() - t1
            t2 = time.perf_counter()
            upd = law.update(u, e_learn, reference, lin)
            timings["update"] = time.perf_counter() - t2
        except IlcError as exc:
            history.status, history.message = "failed", f"trial {j}: update failed: {exc}"
            _finish(history, record, callback)
            break
        record.u_next, record.info = upd.u_next, dict(upd.info)
        _finish(history, record, callback)
        u = upd.u_next
    return history


def _finish(
    history: TrialHistory,
    record: TrialRecord,
    callback: Callable[[TrialRecord, TrialHistory], None] | None,
) -> None:
    """Keep a finished trial and hand it to the callback (saving, progress)."""
    history.records.append(record)
    if callback is not None:
        callback(record, history)
