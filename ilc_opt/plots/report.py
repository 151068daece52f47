"""The standard set of plots of a result directory (``ilc-opt run`` and ``ilc-opt plot``).

Writes into the result directory: ``error_norms.png`` (log scale per trial),
``outputs.png`` (first, middle and last trial against the reference),
``error_surface.png`` (time x trial, thesis fig. 6.8), ``metrics.png`` (the domain's
metrics per trial, one panel per unit), ``violations.png`` (the measured violation of
every constraint group per trial, one panel per unit) and ``activity.png`` (active rows
per group of each update, the trust-region radius) -- labels and units from the metric
registry stored in ``summary.json`` --, ``estimates.png`` (the parameter estimates per
trial, when the run estimated any: :func:`ilc_opt.plots.plot_estimates`) and, with the
problem at hand, ``constraints.png`` (every input and every constraint group against its
bounds, :func:`ilc_opt.plots.constraints.plot_constraints`) and the domain's own plots
(:meth:`ilc_opt.problems.domain.Domain.draw_plots`).
"""

from __future__ import annotations

from pathlib import Path

from ..io.metrics import metric_registry, signal_lookup
from ..io.results import ResultsError, ResultStore
from ..learning.runner import TrialHistory
from ..problems.domain import MetricRegistry, PlotContext
from ..problems.problem import Problem
from . import (
    default_trials,
    plot_error_norms,
    plot_error_surface,
    plot_estimates,
    plot_metric_panels,
    plot_outputs,
)
from .constraints import plot_constraints

__all__ = ["draw_plots", "plot_files", "CORE_PLOT_FILES"]

#: the files :func:`draw_plots` may write for every problem
CORE_PLOT_FILES = ("error_norms.png", "outputs.png", "error_surface.png", "metrics.png",
                   "violations.png", "activity.png", "estimates.png", "constraints.png")


def plot_files(problem: Problem | None) -> tuple[str, ...]:
    """Every file :func:`draw_plots` may write for ``problem`` (core and domain plots)."""
    domain = problem.domain if problem is not None else None
    return CORE_PLOT_FILES + (tuple(domain.plot_files) if domain is not None else ())


def draw_plots(
    directory: str | Path,
    problem: Problem | None = None,
    history: TrialHistory | None = None,
) -> list[Path]:
    """Draw the standard plots into ``directory``; returns the written paths.

    Without ``problem`` (a result directory whose problem file is not at hand) the core
    plots are drawn from the stored summary, reference and trials.

    Raises
    ------
    ResultsError
        If the directory holds no results, or neither the summary nor ``problem`` gives
        the sample time.
    """
    directory = Path(directory)
    store = ResultStore(directory)
    history = history if history is not None else store.load_history()
    summary = store.summary()
    reference = store.load_reference()
    dt = summary.get("dt") if summary.get("dt") is not None else (
        problem.dt if problem is not None else None)
    if dt is None:
        raise ResultsError(f"{store.summary_path}: no sample time (dt) recorded")
    dt = float(dt)
    registry = MetricRegistry.from_list(summary.get("metrics"))
    if not registry and problem is not None:
        registry = metric_registry(problem)
    domain = problem.domain if problem is not None else None
    units = problem.signal_units() if problem is not None else dict(summary.get("units") or {})
    labels = list(reference.labels) or None
    out_units = {units[lab] for lab in labels or () if lab in units}
    err_unit = out_units.pop() if len(out_units) == 1 else "output units"
    written: list[Path] = []

    def out(name: str) -> Path:
        written.append(directory / name)
        return directory / name

    plot_error_norms(summary, out("error_norms.png"),
                     point_to_point=reference.is_point_to_point,
                     ylabel=f"error [{err_unit}]")
    trials = default_trials(len(history))
    plot_outputs(history, reference, dt, trials=trials, labels=labels, path=out("outputs.png"),
                 units=units)
    plot_error_surface(history, dt, labels=labels, path=out("error_surface.png"),
                       unit=err_unit)
    rows = summary.get("trials") or []
    for name, kind, title in (("metrics.png", "domain", "metrics per trial"),
                              ("violations.png", "violation", "constraint violations"),
                              ("activity.png", "activity", "active rows per update")):
        if plot_metric_panels(rows, registry.of_kind(kind), directory / name,
                              title=title) is not None:
            written.append(directory / name)
    if plot_estimates(rows, directory / "estimates.png",
                      title=f"{summary.get('problem') or ''}: parameter estimates") is not None:
        written.append(directory / "estimates.png")
    if problem is not None and problem.model is not None:
        plot_constraints(history, list(problem.constraints or ()),
                         lambda record: signal_lookup(problem, record), dt,
                         input_labels=problem.model.input_labels, trials=trials,
                         units=units, path=out("constraints.png"),
                         title=f"{summary.get('problem') or problem.name}: inputs and "
                               "constraints")
    if domain is not None and problem is not None:
        domain.draw_plots(PlotContext(
            history=history, reference=reference, dt=dt, trials=trials,
            values=lambda record: signal_lookup(problem, record), out=out,
            title=str(summary.get("problem") or problem.name)))
    return written
