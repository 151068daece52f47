"""From a logged trial to the next input: read any log, learn, predict, check, export.

:func:`read_trial` dispatches on the log format (CSV, PX4 ULog, ROS 2 bag) and returns a
:class:`~ilc_opt.io.logs.trial_log.TrialData`; :func:`learn_from_trial` linearises the
problem's model along it (logged states when all are present, else a simulation of the
model driven by the logged input), applies the problem's law and predicts the next trial,

    y_{j+1} ~ y_j + G du,   s_{j+1} ~ s_j + G_s du,   x_{j+1} ~ x_j + dx,   du = u_{j+1} - u_j,

from the *measured* trial, with dx the linearised state response to du (auxiliary signals
s that the log lacks are evaluated by the model along the logged states, or the
simulation; states likewise come from the log or the simulation).
:func:`predicted_violations` checks the prediction against every constraint group of the
law (``update --check-limits``). :func:`update_from_log` is the whole of ``ilc-opt
update``: sample 0 and the input flown (:func:`flight_timing`, from a flight record when
there is one), read, learn, check, and write the next input (the CSV of
:mod:`ilc_opt.io.logs.export`) and the exports.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from ...errors import ConstraintError, IlcError, ValueRangeError
from ...learning.learn import LearnResult, learn_step
from .._atomic import check_output_file, check_outputs
from .export import NextTrial, export_format, export_next
from .flight_record import read_flight_record, record_beside
from .reading import LogReading
from .trial_log import TrialData, TrialLayout, assemble_trial, parse_column_map

__all__ = ["trial_format", "read_trial", "complete_controller_states", "learn_from_trial",
           "predicted_violations", "problem_units", "FlightTiming", "flight_timing",
           "check_prediction", "LogUpdate", "update_from_log"]


def trial_format(path: str | Path) -> str:
    """``"ulog"`` (``.ulg``), ``"bag"`` (a directory, ``.mcap``, ``.db3``) or ``"csv"``."""
    path = Path(path)
    if path.suffix.lower() == ".ulg":
        return "ulog"
    if path.is_dir() or path.suffix.lower() in (".mcap", ".db3"):
        return "bag"
    return "csv"


def _preset(name: str | None, layout: TrialLayout, problem: Any) -> Any:
    """The topic preset ``name`` of the problem's domain (``domain.log_presets``)."""
    if name is None:
        return None
    presets = getattr(getattr(problem, "domain", None), "log_presets", None) or {}
    if name not in presets:
        raise ValueRangeError(f"--preset {name!r}: the problem's domain offers "
                              f"{sorted(presets) or 'no presets'}")
    return presets[name](layout)


def read_trial(
    path: str | Path,
    problem: Any,
    reading: LogReading | None = None,
    *,
    trial: int | None = None,
) -> TrialData:
    """Read a logged trial of ``problem`` in any supported format, as ``reading`` says
    (:class:`~ilc_opt.io.logs.reading.LogReading`; default: everything from the log).

    ``reading.flight`` is not read here: :func:`flight_timing` finds ``start`` and
    ``applied`` from the flight record, as :func:`update_from_log` does. ``trial`` is the
    trial's number, kept with the data.
    """
    from .csv_log import read_csv_inputs, read_csv_series

    reading = reading or LogReading()
    applied, start = reading.applied, reading.start
    layout = TrialLayout.from_problem(problem)
    cmap = parse_column_map(reading.column_map)
    fmt = reading.fmt or trial_format(path)
    u_applied = None
    if applied is not None and not isinstance(applied, np.ndarray):
        u_applied = read_csv_inputs(applied, layout.input_labels, "--applied",
                                    units=problem_units(problem))
    elif applied is not None:
        u_applied = np.asarray(applied, dtype=float)
    pre = _preset(reading.preset, layout, problem)
    if fmt == "csv":
        # only the columns the trial can use are numbers; a preset may use any column
        used = None if pre is not None else {
            *layout.input_labels, *layout.output_labels, *layout.state_labels,
            *layout.signal_labels, *(src.removeprefix("-") for src in cmap.values())}
        series = read_csv_series(path, time_unit=reading.time_unit, columns=used,
                                 units=problem_units(problem))
        start = 0.0 if start is None else start  # sample 0 at the first stamp
    elif fmt == "ulog":
        from .ulog import read_ulog_series

        series = read_ulog_series(path)
    elif fmt == "bag":
        from .rosbag import read_bag_series

        series = read_bag_series(path)
    else:
        raise ValueRangeError(f"--format {fmt!r}: expected csv, ulog or bag")
    if pre is not None:
        try:
            series = {**series, **pre(series)}
        except IlcError as exc:  # the preset knows the topics, not the file
            raise type(exc)(f"trial log {str(path)!r}: {exc}") from None
    data = assemble_trial(series, layout, cmap, start=start, jitter_tol=reading.jitter_tol,
                          applied_input=u_applied, extras=getattr(pre, "extras", ()),
                          source=str(path), trial=trial)
    return complete_controller_states(problem, data)


def complete_controller_states(problem: Any, trial: TrialData) -> TrialData:
    """Fill in the controller states ``ctrl_z*`` that no log has (a PID's integrators).

    When every other state is logged, ``z_0`` is taken from ``problem.x0`` and
    ``z_{t+1}`` from the closed-loop model's own update along the logged states and input
    (for the PID, ``z_{t+1} = z_t + dt e_t``), so the model is linearised along the logged
    states. Otherwise ``trial`` is returned unchanged.
    """
    model = problem.model
    labels = tuple(model.state_labels)
    ctrl = [lab for lab in labels if lab.startswith("ctrl_z")]
    nb = len(labels) - len(ctrl)
    if (trial.x is not None or not ctrl or labels[nb:] != tuple(ctrl)
            or any(lab not in trial.states for lab in labels[:nb])):
        return trial
    N = trial.N
    w = model.exog(problem.model_exog, N)
    p = model.params()
    X = np.empty((N + 1, len(labels)))
    X[:, :nb] = np.stack([trial.states[lab] for lab in labels[:nb]], axis=1)
    X[0, nb:] = (problem.x0 if problem.x0 is not None else np.zeros(len(labels)))[nb:]
    for t in range(N):
        X[t + 1, nb:] = np.asarray(model.F(X[t], trial.u[t], w[t], p)).ravel()[nb:]
    states = {**trial.states, **{lab: X[:, nb + i] for i, lab in enumerate(ctrl)}}
    return replace(trial, x=X, states=states, linearisation="logged states",
                   reason=f"the {nb} plant states are in the log; controller states {ctrl} "
                          "reconstructed by the controller's update along them from x_0")


def learn_from_trial(
    problem: Any, trial: TrialData, *, signal_source: str = "measured"
) -> tuple[NextTrial, LearnResult]:
    """The next input of ``problem`` learnt from ``trial`` and its prediction.

    The update is :func:`ilc_opt.learning.learn.learn_step`, the step ``ilc-opt run`` takes after
    every trial. ``signal_source="model"`` is the explicit opt-in to take auxiliary signals
    the log lacks (e.g. the total thrust ``U1``) from the model along the logged states.

    Returns ``(next trial, result)``: the input and its predicted trajectory (with the
    update's solve record and the safeguards' report in its metadata) and the step's
    typed result (the update, the report, the linearisation and timings).
    """

    model = problem.model
    N = trial.N
    meas = trial.measurement(model, problem.x0, problem.model_exog)
    res = learn_step(problem.law, problem.reference, trial.u, meas, model=model,
                     x0=problem.x0, model_exog=problem.model_exog,
                     output_filter=problem.output_filter, signal_source=signal_source,
                     constraint_filter=problem.constraint_filter)
    upd, ltv = res.update, res.ltv
    predicted: dict[str, np.ndarray] = {}
    if ltv is not None:
        du = upd.u_next - trial.u
        dx = np.zeros((N, ltv.nx))
        for t in range(N - 1):
            dx[t + 1] = ltv.A[t] @ dx[t] + ltv.B[t] @ du[t]
        dy = np.einsum("tij,tj->ti", ltv.C, dx) + np.einsum("tij,tj->ti", ltv.D, du)
        y_nom = trial.y if ltv.y is None else ltv.y  # the output the law learned from
        for i, lab in enumerate(model.output_labels):
            predicted[lab] = y_nom[:, i] + dy[:, i]
        for i, lab in enumerate(model.state_labels):
            # the model's linearisation carries its nominal states
            predicted.setdefault(lab, cast(np.ndarray, ltv.x)[:N, i] + dx[:, i])
        for lab, s in ltv.signals.items():
            base = trial.signals.get(lab, s.value)
            predicted[lab] = base + np.einsum("ti,ti->t", s.Cx, dx) + np.einsum(
                "ti,ti->t", s.Du, du)
    from ..._version import __version__

    law_info = {k: v for k, v in upd.info.items() if not isinstance(v, np.ndarray)}
    meta = {"problem": problem.name, "settings": dict(problem.settings),
            "trial": trial.trial, "source": trial.source, "toolkit": "ilc_opt",
            "version": __version__, "law": problem.law.name, "solve": upd.solve,
            "law_info": law_info, "active_rows": upd.active_rows, "warnings": upd.warnings,
            "safety": res.safety, "linearisation": trial.linearisation, "dt": trial.dt}
    nt = NextTrial(time=trial.time.copy(), input_labels=trial.input_labels,
                   u_next=np.asarray(upd.u_next, float), predicted=predicted,
                   units=problem_units(problem), metadata=meta)
    return nt, res


def predicted_violations(problem: Any, nt: NextTrial, tol: float = 1e-4
                         ) -> dict[str, float]:
    """Largest predicted violation per constraint group (only those above ``tol``, in the
    units of the group's rows: m, rad/s, ...; the default is above a QP solver's accuracy).

    The groups are the problem's (``Problem.constraints``: the law's by default). A group whose
    signals are not all predicted raises :class:`ConstraintError`.
    """
    from ...core.constraints import group_violation

    groups = problem.constraints
    out = {}
    values = {**nt.predicted, **{lab: nt.u_next[:, i] for i, lab in
                                 enumerate(nt.input_labels)}}
    for g in groups:
        absent = [lab for lab in g.labels if lab not in values]
        if absent:
            raise ConstraintError(f"--check-limits: group {g.name!r} needs {absent}, which "
                                  "the prediction does not have")
        v = group_violation(g, values.__getitem__, nt.time.size)
        if v > tol:
            out[g.name] = v
    return out


def problem_units(problem: Any) -> dict[str, str]:
    """Units of the problem's labels that the problem or its domain declares
    (:meth:`ilc_opt.problems.problem.Problem.signal_units`)."""
    units = problem.signal_units() if hasattr(problem, "signal_units") else (
        getattr(getattr(problem, "domain", None), "units", None) or {})
    m = problem.model
    labels = (*m.input_labels, *m.output_labels, *m.state_labels, *m.signal_labels)
    return {lab: units[lab] for lab in labels if lab in units}


@dataclass(frozen=True)
class FlightTiming:
    """Where sample 0 of a trial is in its log and which input was flown: ``start`` [s of
    the log] and ``applied`` (None: from the log or its default), and the flight record
    they were taken from (None: given, or no record)."""

    start: float | None
    applied: str | Path | np.ndarray | None
    record: Path | None = None


def flight_timing(log: str | Path, reading: LogReading | None = None) -> FlightTiming:
    """Sample 0 and the input flown of a logged trial, from its flight record if it has one.

    A flight record (``ilc-opt fly --record``, the PX4 plant's ``flight_NNN.json``) dates a
    ULog: sample 0 at its ``t0_us`` on the vehicle clock, the input flown in the file beside
    it. ``reading.flight`` names the record; without it a ULog given neither ``start`` nor
    ``applied`` uses ``NAME.json`` beside ``NAME.ulg`` when there is one. An explicit
    ``start`` or ``applied`` takes precedence over the record's.

    Raises
    ------
    ValueRangeError
        A record given for a log that is not a ULog, or a record that cannot be read.
    """
    reading = reading or LogReading()
    start, applied = reading.start, reading.applied
    fmt = reading.fmt or trial_format(log)
    record = None if reading.flight is None else Path(reading.flight)
    if record is None and fmt == "ulog" and start is None and applied is None:
        record = record_beside(log)
    if record is None:
        return FlightTiming(start, applied)
    if fmt != "ulog":
        raise ValueRangeError(f"--flight {record}: a flight record dates a ULog (vehicle "
                              f"clock), not a {fmt} log")
    from .ulog import ulog_start_us

    rec, input_file = read_flight_record(record)
    if start is None:
        start = (rec.t0_us - ulog_start_us(log)) * 1e-6
    return FlightTiming(start, input_file if applied is None else applied, record)


def check_prediction(problem: Any, nt: NextTrial) -> None:
    """Refuse a next input whose predicted trajectory breaks a constraint group.

    Raises
    ------
    ConstraintError
        Naming every broken group and its largest predicted violation.
    """
    bad = predicted_violations(problem, nt)
    if bad:
        worst = ", ".join(f"{g} by {v:.4g}" for g, v in bad.items())
        raise ConstraintError(f"--check-limits: the next input's predicted trajectory "
                              f"breaks {worst}; nothing written")


@dataclass(frozen=True)
class LogUpdate:
    """What :func:`update_from_log` did: the trial read, the next trial learnt from it
    (input and prediction), the step's result (:func:`learn_from_trial`), the error norm
    of the logged trial, how sample 0 and the input flown were found, and the files
    written (``out`` first)."""

    trial: TrialData
    next_trial: NextTrial
    result: LearnResult
    error_norm: float
    timing: FlightTiming
    written: tuple[Path, ...]


def _check_export(option: str, path: str | Path, fmt: str | None) -> None:
    """Refuse, before any work, an output ``path`` that :func:`export_next` could not write
    in ``fmt`` (default from the suffix): not a file name, or a bag directory that exists."""
    if str(path).strip() == "":
        check_output_file(path, option)  # refuses the empty name
    fmt = fmt or export_format(path)
    if fmt != "bag":
        check_output_file(path, option)
    elif Path(path).exists() or Path(path).is_symlink():
        raise ValueRangeError(f"{option} {str(path)!r}: a bag directory of that name exists "
                              "already")


def update_from_log(
    problem: Any,
    log: str | Path,
    out: str | Path | None,
    reading: LogReading | None = None,
    *,
    exports: Sequence[str | Path] = (),
    check_limits: bool = False,
    signal_source: str = "measured",
    report: Callable[[str], None] | None = None,
    warn: Callable[[str], None] | None = None,
    protect: Mapping[str, str | Path | None] | None = None,
) -> LogUpdate:
    """One learning update from a logged trial: the whole of ``ilc-opt update``.

    Reads the log (:func:`flight_timing`, :func:`read_trial`), learns the next input
    (:func:`learn_from_trial`), with ``check_limits`` refuses one whose prediction breaks a
    constraint group (:func:`check_prediction`; nothing is written then), and writes the next
    input with its prediction to ``out`` -- always the CSV of
    :mod:`ilc_opt.io.logs.export`, the file ``--applied`` and ``ilc-opt fly`` read -- and to
    every path of ``exports`` in the format of its suffix (``.csv``, ``.npz``, a bag
    directory). ``report`` receives one line per step (what was read, the solve, the files
    written), ``warn`` the law's warnings; both default to nothing.

    ``reading`` says how to read the log (:class:`~ilc_opt.io.logs.reading.LogReading`,
    default: everything from the log); ``signal_source="model"`` is the opt-in of
    :func:`learn_from_trial` to take the auxiliary signals the log lacks from the model.

    Before anything is read, every output is checked (:func:`ilc_opt.io._atomic.check_outputs`)
    against every input -- the log, the input flown and the flight record as resolved
    (also the record found beside a ULog and the input file it names), and ``protect``
    (description -> path, e.g. the problem file) -- and against the other outputs, and
    each must be writable in its format (:func:`_check_export`): no file is written when
    one of them would fail.
    """
    say = report or (lambda line: None)
    reading = reading or LogReading()
    timing = flight_timing(log, reading)
    outputs = ([("--out", out)] if out is not None else []) + [("--export", e)
                                                               for e in exports]
    applied_file = None if isinstance(timing.applied, np.ndarray) else timing.applied
    check_outputs(outputs, {"the trial log": log, "the applied input": applied_file,
                            "the flight record": timing.record, **dict(protect or {})})
    for option, path in outputs:
        _check_export(option, path, "csv" if option == "--out" else None)
    if timing.record is not None:
        say(f"flight record {timing.record}: sample 0 at {timing.start:.6f} s of the log, "
            f"input from {timing.applied}")
    trial = read_trial(log, problem, replace(reading, start=timing.start,
                                             applied=timing.applied))
    say(f"read {log}: {trial.N} samples; linearisation: {trial.linearisation} "
        f"({trial.reason})")
    nt, res = learn_from_trial(problem, trial, signal_source=signal_source)
    upd, law = res.update, problem.law.name
    parts = ([f"solver {upd.solve.solver}", f"status {upd.solve.status}",
              f"iterations {upd.solve.iterations}"] if upd.solve is not None else [])
    parts += [f"{k} {upd.info[k]:.4g}" for k in ("objective", "du_norm") if k in upd.info]
    say(f"law {law}: {', '.join(parts) or 'no solve record'}")
    active = {k: v for k, v in upd.active_rows.items() if v}
    if active:
        say("active rows: " + ", ".join(f"{k} {v}" for k, v in active.items()))
    for w in upd.warnings:
        if warn is not None:
            warn(str(w))
    if check_limits:
        check_prediction(problem, nt)
        say("check-limits: every constraint group holds on the predicted trajectory")
    written = []
    if out is not None:
        written.append(export_next(out, nt, fmt="csv"))
        say(f"wrote {out}")
    for path in exports:
        written.append(export_next(path, nt))
        say(f"wrote {path}")
    error_norm = float(np.linalg.norm(problem.reference.error(trial.y)))
    say(f"next-trial input for {trial.N} samples (error norm of the logged trial "
        f"{error_norm:.3e}, law {law})")
    return LogUpdate(trial, nt, res, error_norm, timing, tuple(written))
