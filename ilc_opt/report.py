"""The standard set of plots of a result directory (``ilc-opt run`` and ``ilc-opt plot``).

Writes into the result directory: ``error_norms.png`` (log scale per trial),
``outputs.png`` (first, middle and last trial against the reference),
``error_surface.png`` (time x trial, thesis fig. 6.8) and, for inspection problems,
``inspection_metrics.png`` (waypoint, cable, dock errors per trial),
``flight_path_3d.png`` (pylons, conductor, tube, waypoints, dock) and ``rotor_speeds.png``
(commanded rotor speeds against their limits).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .plots import (
    default_trials,
    plot_error_norms,
    plot_error_surface,
    plot_flight_path_3d,
    plot_outputs,
    plot_rotor_speeds,
)
from .problem import Problem
from .results import ResultStore
from .runner import TrialHistory

__all__ = ["draw_plots", "task_scene", "PLOT_FILES"]

#: every file :func:`draw_plots` may write
PLOT_FILES = ("error_norms.png", "outputs.png", "error_surface.png", "inspection_metrics.png",
              "flight_path_3d.png", "rotor_speeds.png")


def task_scene(task: Any) -> dict[str, Any]:
    """Pylons, conductor spans, flight-line tube, waypoints and dock of a compiled task."""
    from .tasks import Dock, FollowConductor, Hold, Transition, flight_line

    scene: dict[str, Any] = {"pylons": [], "conductor": [], "waypoints": [], "dock": None,
                             "tube_radius": None, "flight_lines": []}
    for seg in task.task.segments:
        if isinstance(seg, FollowConductor):
            p0, p1 = np.asarray(seg.start_point, float), np.asarray(seg.end_point, float)
            scene["pylons"] += [tuple(p0), tuple(p1)]
            scene["conductor"].append((p0, p1))
            scene["flight_lines"].append(flight_line(seg))
            scene["tube_radius"] = float(seg.tube)
        elif isinstance(seg, Hold | Transition):
            scene["waypoints"].append(np.asarray(seg.position, float))
        elif isinstance(seg, Dock):
            scene["dock"] = np.asarray(seg.position, float)
    return scene


def draw_plots(
    directory: str | Path,
    problem: Problem | None = None,
    history: TrialHistory | None = None,
) -> list[Path]:
    """Draw the standard plots into ``directory``; returns the written paths."""
    directory = Path(directory)
    store = ResultStore(directory)
    history = history if history is not None else store.load_history()
    summary = store.summary()
    reference = store.load_reference()
    dt = float(summary.get("dt") or (problem.dt if problem else 1.0))
    labels = list(reference.labels) or None
    written: list[Path] = []

    def out(name: str) -> Path:
        written.append(directory / name)
        return directory / name

    plot_error_norms(summary, out("error_norms.png"),
                     point_to_point=reference.is_point_to_point)
    trials = default_trials(len(history))
    plot_outputs(history, reference, dt, trials=trials, labels=labels, path=out("outputs.png"))
    plot_error_surface(history, dt, labels=labels, path=out("error_surface.png"))
    rows = summary.get("trials") or []
    task_keys = ["waypoint_error_max", "cable_deviation_max", "dock_position_error",
                 "dock_speed"]
    present = [k for k in task_keys if any(r.get(k) is not None for r in rows)]
    if present:
        plot_error_norms(summary, out("inspection_metrics.png"), metrics=present,
                         ylabel="error [m, m/s]")
    task = getattr(problem, "task", None)
    model = getattr(problem, "model", None)
    if task is not None and model is not None and history[0].x is not None:
        idx = [model.state_labels.index(c) for c in ("x", "y", "z")]
        N = reference.N
        paths = {history[t].trial: history[t].x[:N, idx] for t in trials}
        scene = task_scene(task)
        plot_flight_path_3d(
            paths, out("flight_path_3d.png"), pylons=scene["pylons"],
            conductor=scene["conductor"], flight_lines=scene["flight_lines"],
            tube_radius=scene["tube_radius"],
            waypoints=scene["waypoints"], dock=scene["dock"],
            title=f"{summary.get('problem') or 'flight'}: learned flight paths")
    vehicle = getattr(problem, "vehicle", None)
    if vehicle is not None and model is not None and history[0].signals is not None:
        cols = [model.signal_labels.index(f"U{i}") for i in range(1, 5)]
        speeds = {history[t].trial: vehicle.rotor_speeds(history[t].signals[:, cols])
                  for t in trials}
        plot_rotor_speeds(np.arange(reference.N) * dt, speeds, vehicle.omega_max,
                          path=out("rotor_speeds.png"))
    return written
