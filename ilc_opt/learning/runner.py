"""The trial runner: run a trial, measure, linearise, learn, repeat.

Trial j applies ``u_j``, measures ``y_j`` on the plant, forms ``e_j = r - y_j`` (tracked
entries only) and computes ``u_{j+1}`` with the learning law; model-based laws get the
exact LTV linearisation of the model along the measured trial, recomputed every trial
(one step, :func:`ilc_opt.learning.learn.learn_step`, shared with ``ilc-opt update``). Every
finished trial is kept: divergence (non-finite error or growth
past ``divergence_factor`` times the first error), a plant failure or a solver failure
stops the run with a status and a message instead of losing the history.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._html import format_cell, html_table
from .._json import finite_or_none
from .._names import active_name, violation_name
from .._validate import as_array
from .._vec import norm as vec_norm
from ..core.ltv import LTV
from ..core.model import Model
from ..core.plants import Measurement, Plant, as_plant
from ..core.reference import Reference
from ..core.saturation import Saturation
from ..errors import IlcError, ShapeError, ValueRangeError
from ..estimation import (
    Estimation,
    FitTrial,
    ParameterFit,
    estimate_entry,
    fit_parameters,
    fit_trial,
)
from ..laws.base import LawUpdate, LearningLaw
from .learn import SafetyReport, check_measured_signals, learn_step, trial_gain_at
from .precheck import check_first_update
from .resolved import carry_resolved
from .views import MissingExtra, figure, frame, stack_trials, trajectories

__all__ = ["TrialRecord", "TrialHistory", "HistoryTable", "run_trials"]


@dataclass
class TrialRecord:
    """One finished trial and the update computed from it.

    ``error_norm`` is ``||r - y||`` of the measured outputs; ``learned_error_norm`` that
    of the error the law learned from (after the output filter, when there is one; None
    before an update); ``true_error_norm`` that of the plant's outputs before measurement
    noise, when the plant reports them (:attr:`~ilc_opt.core.plants.Measurement.y_true`).
    ``update`` is what the law computed from the trial (its solve record, predictions,
    active rows and warnings) and ``safety`` what the safeguards of a constrained law
    decided (None for other laws); ``u_next`` is the input the next trial flies
    (``update.u_next``).
    """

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
    update: LawUpdate | None = None
    safety: SafetyReport | None = None
    timings: dict[str, float] = field(default_factory=dict)
    #: the plant-side series of the measurement (``Measurement.extras``), ``{name: (N,)}``
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    true_error_norm: float | None = None
    learned_error_norm: float | None = None
    #: the parameter fit the update's model used (runs with an ``estimation``), else None
    estimate: ParameterFit | None = None

    def __repr__(self) -> str:
        """The trial, its error, the array shapes and what the update did, no arrays."""
        parts = [f"trial {self.trial}", f"error norm {self.error_norm:.3g}",
                 f"u {np.shape(self.u)}", f"y {np.shape(self.y)}"]
        if self.x is not None:
            parts.append(f"x {np.shape(self.x)}")
        if self.signals is not None and np.size(self.signals):
            parts.append(f"signals {np.shape(self.signals)}")
        solve = self.update.solve if self.update is not None else None
        if self.u_next is None:
            parts.append("no update")
        elif solve is not None:
            parts.append(f"update {solve.solver} {solve.status} {solve.iterations} it")
        active = {k: v for k, v in self.update.active_rows.items() if v} \
            if self.update is not None else {}
        if active:
            parts.append("active " + ", ".join(f"{k} {v}" for k, v in active.items()))
        if self.update is not None and self.update.warnings:
            parts.append(f"{len(self.update.warnings)} warning(s)")
        return f"TrialRecord({'; '.join(parts)})"

    def row(self) -> dict[str, Any]:
        """The trial's summary row (JSON-safe; not-applicable or non-finite values None).

        Keys: ``trial``, ``error_norm``, ``true_error_norm``, ``learned_error_norm``,
        ``p2p_error_max``, ``predicted_violation_max`` (the largest next-trial group
        violation the update predicted), ``qp_max_violation`` (of its QP solution),
        ``plant_seconds``, ``linearize_seconds``, ``update_seconds``, ``solver`` and
        ``status`` (of the QP solve); for a QP update ``qp_iterations`` and
        ``active_<group>`` (its rows at a bound; the group's name made an identifier,
        ``ilc_opt._names``); with the safeguards
        ``violation_<group>`` (the trial's violation as they measured it, clipping by the
        plant included), ``trust_radius`` (as a fraction of the initial radius) and
        ``trust_active`` (the step reached it) and, for groups that state a violation
        probability, ``chance`` (per group its stated ``p`` and how many of the last
        ``trials`` flown under its chance margin ``violated`` it, and their ``rate``,
        :class:`~ilc_opt.core.safety.ChanceRate`); the update's ``warnings`` (a list, when
        it has any) and, in runs that estimate parameters, ``estimate``. Every table of
        trials (:meth:`TrialHistory.table`, ``summary.json`` through
        :func:`ilc_opt.io.results.trial_row`) is made of these rows.
        """
        upd, saf = self.update, self.safety
        solve = upd.solve if upd is not None else None
        timings = self.timings or {}
        predicted = [v for v in (upd.violation_pred.values() if upd is not None else ())
                     if np.isfinite(v)]
        row: dict[str, Any] = {
            "trial": int(self.trial),
            "error_norm": finite_or_none(self.error_norm),
            "true_error_norm": finite_or_none(self.true_error_norm),
            "learned_error_norm": finite_or_none(self.learned_error_norm),
            "p2p_error_max": finite_or_none(self.p2p_error_max),
            "predicted_violation_max": float(max(predicted)) if predicted else None,
            "qp_max_violation": finite_or_none(solve.max_violation) if solve else None,
            "plant_seconds": finite_or_none(timings.get("plant")),
            "linearize_seconds": finite_or_none(timings.get("linearize")),
            "update_seconds": finite_or_none(timings.get("update")),
            "solver": solve.solver if solve is not None else None,
            "status": solve.status if solve is not None else None,
        }
        if upd is not None and upd.introspection is not None:
            row["qp_iterations"] = int(upd.introspection.iterations)
        for name, count in (upd.active_rows if upd is not None else {}).items():
            row[active_name(name)] = int(count)
        if saf is not None:
            for name, viol in saf.measured_violation.items():
                row[violation_name(name)] = finite_or_none(viol)
            row["trust_radius"] = saf.trust_fraction()
            row["trust_active"] = bool(saf.radius_active)
            if saf.chance:
                row["chance"] = {name: {"p": r.p, "violated": r.violated, "trials": r.trials,
                                        "rate": r.rate}
                                 for name, r in saf.chance.items()}
        if upd is not None and upd.warnings:
            row["warnings"] = [str(w) for w in upd.warnings]
        if self.estimate is not None:
            row["estimate"] = estimate_entry(self.estimate)
        return row

    def _repr_html_(self) -> str:
        """The short repr over a one-row table of :meth:`row` (notebook display)."""
        return html_table([self.row()], repr(self))

    def to_xarray(self, model: Model | None = None, *, units: Mapping[str, str] | None = None,
                  dt: float | None = None) -> Any:
        """This trial's trajectories as an :class:`xarray.Dataset` with one trial
        (:meth:`TrialHistory.to_xarray`)."""
        return _dataset(model, units, dt, [self])

    def plot(self, reference: Reference, dt: float, path: str | Path | None = None,
             **kwargs: Any) -> Any:
        """This trial's outputs against ``reference`` (sample time ``dt`` [s]): the
        :class:`~matplotlib.figure.Figure` of :func:`ilc_opt.plots.plot_outputs` (its
        keywords pass through; ``path`` saves it)."""
        return figure("plot_outputs", [self], reference, dt, trials=[self.trial], path=path,
                      **kwargs)


class HistoryTable:
    """A plain printable table of a history (what :meth:`TrialHistory.table` returns
    without pandas): ``rows`` are dicts, ``columns`` their keys in order."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        self.rows = rows
        self.columns: list[str] = list(dict.fromkeys(k for r in rows for k in r))

    def __len__(self) -> int:
        return len(self.rows)

    def __repr__(self) -> str:
        body = [[format_cell(r.get(c)) for c in self.columns] for r in self.rows]
        widths = [max(len(c), *(len(b[i]) for b in body)) if body else len(c)
                  for i, c in enumerate(self.columns)]
        lines = ["  ".join(c.rjust(w) for c, w in zip(self.columns, widths, strict=True))]
        lines += ["  ".join(v.rjust(w) for v, w in zip(b, widths, strict=True)) for b in body]
        return "\n".join(lines)

    __str__ = __repr__


@dataclass
class TrialHistory:
    """All finished trials of a run, with how the run ended.

    ``status`` is ``"completed"``, ``"held"`` (the law held its best trial's input, see
    :func:`run_trials`), ``"diverged"`` or ``"failed"``; ``message`` explains.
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

    def __repr__(self) -> str:
        """Size, status and the first and last error norms, no arrays."""
        n = len(self.records)
        head = f"TrialHistory({n} trial(s), {self.status}"
        if n:
            e = self.error_norms
            head += (f", error norm {e[0]:.3g}" + (f" -> {e[-1]:.3g}" if n > 1 else "")
                     + f", N={self.records[0].u.shape[0]}, nu={self.records[0].u.shape[1]}")
        if self.message:
            head += f": {self.message}"
        return head + ")"

    def table(self) -> Any:
        """One row per trial: :meth:`to_pandas` when pandas is installed, else a printable
        :class:`HistoryTable` of the same rows."""
        try:
            return self.to_pandas()
        except MissingExtra:
            return HistoryTable([r.row() for r in self.records])

    def to_pandas(self, units: Mapping[str, str] | None = None) -> Any:
        """One row per trial (:meth:`TrialRecord.row`) as a :class:`pandas.DataFrame`
        indexed by ``trial``; ``units`` (column -> unit) go to ``df.attrs["units"]``
        (:func:`ilc_opt.learning.views.frame`).

        Raises
        ------
        MissingExtra
            pandas is not installed (``pip install 'ilc_opt[analysis]'``).
        """
        return frame([r.row() for r in self.records], units=units)

    def to_xarray(self, model: Model | None = None, *, units: Mapping[str, str] | None = None,
                  dt: float | None = None) -> Any:
        """The trajectories of every trial as an :class:`xarray.Dataset`, dimensions
        ``trial x time x label`` (:func:`ilc_opt.learning.views.trajectories`): ``u``,
        ``u_next``, ``y``, ``e``, ``x``, ``signals``, the plant's ``extras`` and the
        update's predictions of the next trial (``y_pred``, ``e_pred``, ``signals_pred``
        and, for a QP update, ``dx_pred`` = its ``introspection.dx``), as the records hold
        them: the same series as a stored run's :meth:`ResultStore.to_xarray
        <ilc_opt.io.results.ResultStore.to_xarray>`.

        Parameters
        ----------
        model : the run's model: its input, output, state and signal labels name the
            columns (default: numbered) and its ``dt`` the sample time.
        units : unit of each label (a problem's
            :meth:`~ilc_opt.problems.problem.Problem.signal_units`).
        dt : sample time [s] (default the model's; without either, ``time`` counts samples).

        Raises
        ------
        MissingExtra
            xarray is not installed (``pip install 'ilc_opt[analysis]'``).
        ShapeError
            The model's labels do not fit the arrays, the trials' shapes differ, or two
            updates predict different signals.
        """
        return _dataset(model, units, dt, self.records)

    def plot(self, path: str | Path | None = None, **kwargs: Any) -> Any:
        """The error norm per trial: the :class:`~matplotlib.figure.Figure` of
        :func:`ilc_opt.plots.plot_error_norms` (its keywords pass through; ``path`` saves
        it)."""
        return figure("plot_error_norms", self, path, **kwargs)

    def _repr_html_(self) -> str:
        """The short repr over a table of the trials (first and last rows of a long
        run): error norms, solver, active rows and violations per group (notebook
        display)."""
        return html_table([r.row() for r in self.records], repr(self))


def _dataset(model: Model | None, units: Mapping[str, str] | None, dt: float | None,
             records: Sequence[TrialRecord]) -> Any:
    """The dataset of the records' trajectories, labelled by ``model``."""
    labels: dict[str, Sequence[str]] = {} if model is None else {
        "inputs": model.input_labels, "outputs": model.output_labels,
        "states": model.state_labels, "signals": model.signal_labels}
    if dt is None and model is not None:
        dt = model.dt
    series, extras = stack_trials({r.trial: {
        "u": r.u, "u_next": r.u_next, "y": r.y, "e": r.e, "x": r.x, "signals": r.signals,
        "extras": r.extras, **_predictions(r.update)} for r in records})
    predicted = _predicted_labels(records)
    if predicted is not None:
        labels = {**labels, "signals_pred": predicted}
    return trajectories(series, [r.trial for r in records], {**labels, "extras": extras},
                        units, dt)


def _predictions(update: LawUpdate | None) -> dict[str, np.ndarray | None]:
    """The series of an update's prediction of the next trial (those of
    :data:`~ilc_opt.learning.views.TRAJECTORIES`): ``signals_pred`` as columns in the
    order of its labels, ``dx_pred`` the QP solution's ``dx``."""
    if update is None:
        return {}
    intro = update.introspection
    return {"y_pred": update.y_pred, "e_pred": update.e_pred,
            "dx_pred": intro.dx if intro is not None else None,
            "signals_pred": np.stack(list(update.signals_pred.values()), axis=1)
            if update.signals_pred else None}


def _predicted_labels(records: Sequence[TrialRecord]) -> list[str] | None:
    """The labels of the updates' predicted signals (None: no update predicts any).

    Raises
    ------
    ShapeError
        Two updates predict different signals; the message names both trials.
    """
    found: tuple[int, list[str]] | None = None
    for r in records:
        if r.update is None or not r.update.signals_pred:
            continue
        labels = list(r.update.signals_pred)
        if found is None:
            found = (r.trial, labels)
        elif labels != found[1]:
            raise ShapeError(f"trial {r.trial}: the update predicts signals {labels}, "
                             f"trial {found[0]}'s {found[1]}")
    return found[1] if found is not None else None


def run_trials(
    model: Model | None,
    plant: Plant | Callable[[np.ndarray], object],
    reference: Reference,
    law: LearningLaw,
    trials: int = 10,
    u0: np.ndarray | None = None,
    *,
    x0: np.ndarray | None = None,
    model_exog: np.ndarray | Mapping[str, np.ndarray | float] | None = None,
    ltv: LTV | None = None,
    history: TrialHistory | None = None,
    callback: Callable[[TrialRecord, TrialHistory], None] | None = None,
    divergence_factor: float = 1e3,
    output_filter: Callable[[np.ndarray], np.ndarray] | None = None,
    signal_source: str = "measured",
    trial_gain: float = 1.0,
    trial_gain_decay: bool = False,
    constraint_filter: Callable[[np.ndarray], np.ndarray] | None = None,
    estimation: Estimation | None = None,
    saturation: Sequence[Saturation] = (),
    resolved: LawUpdate | None = None,
    prechecked: bool = False,
) -> TrialHistory:
    """Run ``trials`` ILC trials and return their history.

    Parameters
    ----------
    model : the learning model (None for model-free laws or when ``ltv`` is given).
    plant : a :class:`Plant` or a callable ``u -> y``.
    reference : targets and tracked entries, ``(N, ny)``.
    law : the learning law.
    trials : number of trials to run (including those already in ``history``), >= 1; the
        reference must track something (:meth:`Reference.check_trackable`). Before the
        first trial runs, a copy of the law computes one update on the model's own trial
        (:func:`ilc_opt.learning.precheck.check_first_update`), so a configuration error
        is raised before the plant runs instead of failing trial 0.
    u0 : first-trial input ``(N, nu)`` (default zeros).
    x0 : model initial state for linearising when the plant returns no states.
    model_exog : the model's known exogenous inputs (e.g. the controller reference).
    ltv : a fixed linear model to use every trial instead of re-linearising.
    history : a previous, unfinished run to continue (resume): its last ``u_next`` is
        applied next.
    callback : called after every finished trial (saving, progress display).
    divergence_factor : stop when the error norm exceeds this times the first one.
    output_filter : applied to the measured outputs before the error the law learns from
        is formed (e.g. :class:`~ilc_opt.core.filters.ZeroPhaseLowpass`); the recorded ``y``
        and error norms are those of the raw measurement.
    signal_source : {'measured', 'model'}
        Where the nominal values of the auxiliary signals that constraint groups use come
        from: the plant's measurement (default; a plant that does not report a needed
        signal is refused before the first trial, naming the group and the signal) or,
        as an explicit opt-in, the model's simulation with the applied input.
    trial_gain : gain ``beta`` in (0, 1] of the cross-trial estimate of the repeating error
        the law learns from (:func:`ilc_opt.learning.learn.repeating_error`); 1: the measured error.
    trial_gain_decay : the gain after trial ``j`` is ``max(trial_gain, 1 / (j + 1))``
        (:func:`ilc_opt.learning.learn.trial_gain_at`) instead of ``trial_gain``.
    constraint_filter : applied to the measured outputs that constraint rows are predicted
        from (default: the output filter's result), see :func:`ilc_opt.learning.learn.learn_step`.
    estimation : parameters of ``model`` to fit after every trial
        (:func:`ilc_opt.estimation.fit_parameters`, from the nominal model over the last
        ``estimation.window`` trials); the update then linearises the corrected model and
        the fit is stored as ``record.estimate``. None: the model is trusted as given.
    saturation : the plant-side series that show limits the plant enforced itself
        (:class:`~ilc_opt.core.saturation.Saturation`), counted as violations of their groups.
    resolved : the last update of ``history`` solved again (``law.resolve()`` after
        ``law.set_constraint``): it replaces that trial's update, so its ``u_next`` is the
        input the next trial flies (:func:`ilc_opt.learning.resolved.carry_resolved`).
    prechecked : the caller has run the check before the first trial on this law,
        reference, model, ``u0`` and ``x0`` already, so it is not run again (``ilc-opt
        run``, which runs it before it writes anything:
        :func:`ilc_opt.problems.problem.check_problem` with ``dry_update``).

    A constrained law that keeps to its best trial (:class:`~ilc_opt.core.safety.KeepBest`)
    and ends the run holding the best input leaves the status ``"held"``, the message
    saying at which trial's input and why.

    The update itself is :func:`ilc_opt.learning.learn.learn_step` (the same step ``ilc-opt
    update`` uses), including the safeguards of constrained laws; its
    :class:`~ilc_opt.learning.learn.SafetyReport` is stored as ``record.safety``.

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
    if isinstance(trials, bool) or not isinstance(trials, int | np.integer) or trials < 1:
        raise ValueRangeError(f"trials: must be an integer >= 1, got {trials!r}")
    reference.check_trackable()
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
    if resolved is not None:
        carry_resolved(history.records, resolved, law, reference,
                       output_filter=output_filter, trial_gain=trial_gain_at(
                           trial_gain, int(history.records[-1].trial), trial_gain_decay)
                       if history.records else trial_gain)
    if history.records:
        u = history.records[-1].u_next
        if u is None:
            raise ShapeError("history: the last trial has no computed next input to resume")
    else:
        u = np.zeros((N, nu)) if u0 is None else as_array("u0", u0, (N, nu))
    if x0 is None and model is not None:
        x0 = np.zeros(model.nx)
    check_measured_signals(model, getattr(law, "constraints", ()), plant=plant,
                           signal_source=signal_source)
    if len(history.records) < trials and not prechecked:
        check_first_update(law, reference, model=model, ltv=ltv, u0=u0, x0=x0,
                           model_exog=model_exog)
    if estimation is not None and model is None:
        raise ShapeError("estimation: needs a model whose parameters it fits")
    fits = [_fit_data(model, r, x0, model_exog) for r in history.records[-estimation.window:]] \
        if estimation is not None and model is not None else []
    history.status, history.message = "completed", ""
    first = history.records[0].error_norm if history.records else None
    for j in range(len(history.records), trials):
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        try:
            meas = plant.run(u, j)
        except Exception as exc:  # noqa: BLE001 - any plant error ends the run, trials kept
            kind = "" if isinstance(exc, IlcError) else f"{type(exc).__name__}: "
            history.status, history.message = "failed", f"trial {j}: plant failed: {kind}{exc}"
            break
        timings["plant"] = time.perf_counter() - t0
        y = as_array(f"trial {j}: measured y", meas.y, (N, ny), finite=False)
        e = reference.error(y)
        err = vec_norm(e)
        tracked = np.abs(e[reference.mask])
        record = TrialRecord(
            trial=j, u=u, y=y, e=e, error_norm=err,
            channel_norms=reference.channel_norms(e),
            p2p_error_max=float(tracked.max()) if tracked.size else 0.0,
            x=meas.x, signals=meas.signals, timings=timings, extras=dict(meas.extras),
            true_error_norm=_true_error_norm(reference, meas, j),
        )
        first = err if first is None else first
        if not np.isfinite(err) or err > divergence_factor * max(first, 1e-300):
            history.status = "diverged"
            history.message = (f"trial {j}: error norm {err:.3e} is non-finite or exceeds "
                               f"{divergence_factor:g} x the first trial's {first:.3e}")
            _finish(history, record, callback)
            break
        learner = model
        try:
            if estimation is not None and model is not None:
                t1 = time.perf_counter()
                fits = [*fits, _fit_data(model, record, x0, model_exog)][-estimation.window:]
                record.estimate = fit_parameters(model, fits, estimation)
                learner = model.with_params(record.estimate.as_dict())
                timings["estimate"] = time.perf_counter() - t1
            res = learn_step(law, reference, u, meas, model=learner, x0=x0,
                             model_exog=model_exog, ltv=ltv, output_filter=output_filter,
                             history=history.records, signal_source=signal_source,
                             trial_gain=trial_gain_at(trial_gain, j, trial_gain_decay),
                             constraint_filter=constraint_filter, saturation=saturation)
        except IlcError as exc:
            history.status, history.message = "failed", f"trial {j}: update failed: {exc}"
            _finish(history, record, callback)
            break
        timings.update(res.timings)
        record.u_next, record.update, record.safety = res.update.u_next, res.update, res.safety
        record.learned_error_norm = res.learned_error_norm
        _finish(history, record, callback)
        u = res.update.u_next
    if history.status == "completed":
        _held(history)
    return history


def _fit_data(model: Model | None, record: TrialRecord, x0: np.ndarray | None,
              model_exog: np.ndarray | Mapping[str, np.ndarray | float] | None) -> FitTrial:
    """The parameter fit's view of a finished trial: its input, outputs and states (the
    same from a live trial and from a resumed run's stored records)."""
    if model is None or x0 is None:
        raise ShapeError("estimation: needs a model and its initial state")
    return fit_trial(model, record.u, record.y, x0=x0, w=model.exog(model_exog, len(record.u)),
                     x=record.x)


def _held(history: TrialHistory) -> None:
    """Status ``"held"`` when the last update held the best trial's input, the message
    its action and warnings."""
    last = history.records[-1].safety if history.records else None
    if last is None or not last.held:
        return
    start = next(r for r in history.records if r.safety is not None and r.safety.held)
    warnings = start.update.warnings if start.update is not None else []
    history.status = "held"
    history.message = "; ".join([f"trial {start.trial}", *warnings])


def _true_error_norm(reference: Reference, meas: Measurement, trial: int) -> float | None:
    """``||r - y_true||`` when the plant reports its noise-free outputs, else None."""
    if meas.y_true is None:
        return None
    y_true = as_array(f"trial {trial}: measured y_true", meas.y_true,
                      (reference.N, reference.ny), finite=False)
    return vec_norm(reference.error(y_true))


def _finish(
    history: TrialHistory,
    record: TrialRecord,
    callback: Callable[[TrialRecord, TrialHistory], None] | None,
) -> None:
    """Keep a finished trial and hand it to the callback (saving, progress)."""
    history.records.append(record)
    if callback is not None:
        callback(record, history)
