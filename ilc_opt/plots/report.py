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

:func:`stored_figure` draws one of the core figures of a result directory and returns it
without writing (``ResultStore(DIR).plot(name)``): the same image as the file.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from ..core.reference import Reference
from ..errors import ValueRangeError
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

__all__ = ["draw_plots", "plot_files", "stored_figure", "CORE_PLOT_FILES", "STORED_FIGURES"]

#: the files :func:`draw_plots` may write for every problem
CORE_PLOT_FILES = ("error_norms.png", "outputs.png", "error_surface.png", "metrics.png",
                   "violations.png", "activity.png", "estimates.png", "constraints.png")
#: the figures a result directory draws without its problem file, by file stem
STORED_FIGURES = ("error_norms", "outputs", "error_surface", "metrics", "violations",
                  "activity", "estimates")
#: the metric panels: figure -> (metric kind, title)
_PANELS = {"metrics": ("domain", "metrics per trial"),
           "violations": ("violation", "constraint violations"),
           "activity": ("activity", "active rows per update")}


def plot_files(problem: Problem | None) -> tuple[str, ...]:
    """Every file :func:`draw_plots` may write for ``problem`` (core and domain plots)."""
    domain = problem.domain if problem is not None else None
    return CORE_PLOT_FILES + (tuple(domain.plot_files) if domain is not None else ())


@dataclass
class _StoredRun:
    """What the standard plots of a result directory are drawn from; the trials are
    read on first use (the error norms and metric panels need the summary only)."""

    store: ResultStore
    summary: dict[str, Any]
    reference: Reference
    dt: float
    registry: MetricRegistry
    units: dict[str, str]
    given: TrialHistory | None = None

    @classmethod
    def open(cls, directory: Path, problem: Problem | None,
             history: TrialHistory | None) -> _StoredRun:
        store = ResultStore(directory)
        summary = store.summary()
        reference = store.load_reference()
        dt = summary.get("dt") if summary.get("dt") is not None else (
            problem.dt if problem is not None else None)
        if dt is None:
            raise ResultsError(f"{store.summary_path}: no sample time (dt) recorded")
        registry = MetricRegistry.from_list(summary.get("metrics"))
        if not registry and problem is not None:
            registry = metric_registry(problem)
        units = (problem.signal_units() if problem is not None
                 else dict(summary.get("units") or {}))
        return cls(store, summary, reference, float(dt), registry, units, history)

    @functools.cached_property
    def history(self) -> TrialHistory:
        return self.given if self.given is not None else self.store.load_history()

    @property
    def labels(self) -> list[str] | None:
        return list(self.reference.labels) or None

    @property
    def error_unit(self) -> str:
        """The outputs' unit when they share one, else ``"output units"``."""
        found = {self.units[lab] for lab in self.labels or () if lab in self.units}
        return found.pop() if len(found) == 1 else "output units"

    def figure(self, name: str, path: Path | None) -> Figure | None:
        """The figure ``name`` of :data:`STORED_FIGURES` (None: nothing to draw)."""
        rows = self.summary.get("trials") or []
        if name == "error_norms":
            return plot_error_norms(self.summary, path,
                                    point_to_point=self.reference.is_point_to_point,
                                    ylabel=f"error [{self.error_unit}]")
        if name == "outputs":
            return plot_outputs(self.history, self.reference, self.dt,
                                trials=default_trials(len(self.history)), labels=self.labels,
                                path=path, units=self.units)
        if name == "error_surface":
            return plot_error_surface(self.history, self.dt, labels=self.labels, path=path,
                                      unit=self.error_unit)
        if name in _PANELS:
            kind, title = _PANELS[name]
            return plot_metric_panels(rows, self.registry.of_kind(kind), path, title=title)
        if name == "estimates":
            return plot_estimates(rows, path, title=f"{self.summary.get('problem') or ''}: "
                                                    "parameter estimates")
        raise ValueRangeError(f"figure {name!r}: expected one of {list(STORED_FIGURES)}")


def stored_figure(directory: str | Path, name: str = "error_norms") -> Figure | None:
    """One figure of the standard set of a result directory, drawn from its files and
    returned, not written: ``name`` is a file stem of :data:`STORED_FIGURES` (what
    :func:`draw_plots` writes as ``<name>.png``). None when the run has nothing to show
    in it (no domain metrics, no estimates, ...). Only ``outputs`` and
    ``error_surface`` read the trial files.

    Raises
    ------
    ResultsError
        As :func:`draw_plots`.
    ValueRangeError
        ``name`` is not one of :data:`STORED_FIGURES`.
    """
    return _StoredRun.open(Path(directory), None, None).figure(name, None)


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
    history = history if history is not None else ResultStore(directory).load_history()
    run = _StoredRun.open(directory, problem, history)
    written: list[Path] = []

    def out(name: str) -> Path:
        written.append(directory / name)
        return directory / name

    for name in STORED_FIGURES:
        if run.figure(name, directory / f"{name}.png") is not None:
            written.append(directory / f"{name}.png")
    domain = problem.domain if problem is not None else None
    trials = default_trials(len(history))
    title = str(run.summary.get("problem") or (problem.name if problem is not None else ""))
    if problem is not None and problem.model is not None:
        plot_constraints(history, list(problem.constraints or ()),
                         lambda record: signal_lookup(problem, record), run.dt,
                         input_labels=problem.model.input_labels, trials=trials,
                         units=run.units, path=out("constraints.png"),
                         title=f"{title}: inputs and constraints")
    if domain is not None and problem is not None:
        domain.draw_plots(PlotContext(
            history=history, reference=run.reference, dt=run.dt, trials=trials,
            values=lambda record: signal_lookup(problem, record), out=out, title=title))
    return written
