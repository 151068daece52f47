"""Plots of quadrotor flights: the 3-D flight path in its inspection scene and the rotor
speeds against their limits, plus :func:`task_scene`, the scene of a compiled task.
Positions are NED; the 3-D plot shows the altitude ``-z``."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from ...plots import FONT, LABEL_FONT, new_figure, save_figure, style_axes, trial_colors
from .tasks import CompiledTask, Dock, FollowConductor, Hold, Transition, flight_line

__all__ = ["plot_flight_path_3d", "plot_task_paths", "plot_rotor_speeds", "task_scene"]


def task_scene(task: CompiledTask) -> dict[str, Any]:
    """Pylons, conductor spans, flight-line tube, waypoints and docks of a compiled task
    (``"dock"``: the last dock, ``"docks"``: all of them, in task order)."""
    scene: dict[str, Any] = {"pylons": [], "conductor": [], "waypoints": [], "dock": None,
                             "docks": [],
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
            scene["docks"].append(scene["dock"])
    return scene


def _tube_surface(p0: np.ndarray, p1: np.ndarray, radius: float, n: int = 24):
    """Cylinder of ``radius`` around the segment p0-p1 (plot coordinates)."""
    axis = p1 - p0
    length = np.linalg.norm(axis)
    if length == 0:
        return None
    a = axis / length
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n1 = np.cross(a, helper)
    n1 /= np.linalg.norm(n1)
    n2 = np.cross(a, n1)
    ang = np.linspace(0, 2 * np.pi, n)
    s = np.linspace(0, 1, 2)
    S, A = np.meshgrid(s, ang)
    pts = (p0[None, None, :] + S[..., None] * axis[None, None, :]
           + radius * (np.cos(A)[..., None] * n1 + np.sin(A)[..., None] * n2))
    return pts[..., 0], pts[..., 1], pts[..., 2]


def _ned_to_plot(p: Any) -> np.ndarray:
    """NED points ``(..., 3)`` to plot coordinates (north, east, altitude = -z)."""
    arr = np.array(p, dtype=float)
    arr[..., 2] = -arr[..., 2]
    return arr


def _polylines(conductor: Iterable[Any] | None) -> list[np.ndarray]:
    """Conductor spans as plot-coordinate polylines: (p0, p1) pairs or (M, 3) arrays."""
    out = []
    for seg in conductor or ():
        arr = _ned_to_plot(seg)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2:
            raise ValueError(f"conductor: each span must be (p0, p1) or (M, 3), got {arr.shape}")
        out.append(arr)
    return out


def _set_box(ax: Any, pts: np.ndarray) -> None:
    """Equal-ish scaling, keeping every axis at least 40 % of the widest one."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    pad = 0.05 * span.max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_zlim(min(0.0, lo[2]), hi[2] + pad)
    box = np.maximum(span + 2 * pad, 0.4 * (span.max() + 2 * pad))
    box = box / box.max()
    ax.set_box_aspect(tuple(box), zoom=1.1)
    for axis, frac in zip((ax.xaxis, ax.yaxis, ax.zaxis), box, strict=True):
        axis.set_major_locator(MaxNLocator(5 if frac > 0.6 else 3))


def plot_flight_path_3d(
    positions_by_trial: Mapping[int, np.ndarray],
    path: str | Path | None = None,
    *,
    pylons: Sequence[Sequence[float]] = (),
    conductor: Sequence[Any] = (),
    tube_radius: float | None = None,
    flight_lines: Sequence[Any] = (),
    waypoints: Sequence[Sequence[float]] = (),
    dock: Sequence[float] | np.ndarray | None = None,
    title: str | None = None,
    elev: float = 22.0,
    azim: float = -60.0,
) -> Figure:
    """3-D flight paths with the inspection scene.

    Parameters
    ----------
    positions_by_trial : ``{trial: (N, 3) NED positions}``.
    path : where to save the figure (optional).
    pylons : ``(x, y, z_top)`` NED (``z_top`` < 0 above ground); drawn as vertical lines
        from the ground (altitude 0) to the top.
    conductor : spans as ``(p0, p1)`` NED pairs or ``(M, 3)`` NED polylines (sagging
        cables).
    tube_radius : radius [m] of the inspection tube, drawn as a translucent surface
        around each straight piece of ``flight_lines`` (or of ``conductor`` if no flight
        lines are given).
    flight_lines : the lines the vehicle follows (conductor offset by the stand-off),
        ``(p0, p1)`` NED pairs; drawn dashed.
    waypoints : NED points drawn as markers; ``dock``: the docking point or points (stars).
    title, elev, azim : title and view angles.
    """
    fig = new_figure(5.0)
    ax = fig.add_subplot(projection="3d")
    handles: list[Any] = []
    pts = [np.zeros((1, 3))]
    trials = sorted(positions_by_trial)
    colors = trial_colors(trials) if trials else {}
    for j in trials:
        p = _ned_to_plot(positions_by_trial[j])
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"positions_by_trial[{j}]: expected (N, 3), got {p.shape}")
        (h,) = ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colors[j], linewidth=1.4,
                       label=f"trial {j}")
        handles.append(h)
        pts.append(p)
    for k, (px, py, pz) in enumerate(pylons):
        (h,) = ax.plot([px, px], [py, py], [0.0, -pz], color="dimgray", linewidth=3,
                       solid_capstyle="butt", label="pylon" if k == 0 else None)
        if k == 0:
            handles.append(h)
        pts.append(np.array([[px, py, 0.0], [px, py, -pz]]))
    lines = _polylines(conductor)
    for k, line in enumerate(lines):
        (h,) = ax.plot(line[:, 0], line[:, 1], line[:, 2], color="darkorange", linewidth=1.8,
                       label="conductor" if k == 0 else None)
        if k == 0:
            handles.append(h)
        pts.append(line)
    offset = _polylines(flight_lines)
    for k, line in enumerate(offset):
        (h,) = ax.plot(line[:, 0], line[:, 1], line[:, 2], color="saddlebrown",
                       linewidth=1.0, linestyle="--",
                       label="flight line (stand-off)" if k == 0 else None)
        if k == 0:
            handles.append(h)
        pts.append(line)
    tubes = offset or lines
    if tube_radius and tubes:
        for line in tubes:
            for a, b in zip(line[:-1], line[1:], strict=True):
                surf = _tube_surface(a, b, float(tube_radius))
                if surf is not None:
                    ax.plot_surface(*surf, color="orange", alpha=0.15, linewidth=0,
                                    shade=False)
        handles.append(Patch(facecolor="orange", alpha=0.3,
                             label=f"inspection tube (r = {tube_radius:g} m)"))
    if len(waypoints):
        w = _ned_to_plot(np.atleast_2d(waypoints))
        handles.append(ax.scatter(w[:, 0], w[:, 1], w[:, 2], marker="D", s=28,
                                  color="crimson", depthshade=False, label="waypoints"))
        pts.append(w)
    if dock is not None:
        d = _ned_to_plot(np.reshape(dock, (-1, 3)))
        handles.append(ax.scatter(d[:, 0], d[:, 1], d[:, 2], marker="*", s=140,
                                  color="royalblue", edgecolors="k", depthshade=False,
                                  label="dock"))
        pts.append(d)
    _set_box(ax, np.vstack(pts))
    ax.set_xlabel("north x [m]", labelpad=6)
    ax.set_ylabel("east y [m]", labelpad=6)
    ax.set_zlabel("altitude [m]", labelpad=4)
    ax.view_init(elev=elev, azim=azim)
    if title:
        ax.set_title(title)
    style_axes(ax)
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4),
                   fontsize=FONT, frameon=False)
    return save_figure(fig, path)


# ------------------------------------------------------------------ rotor speeds
def plot_task_paths(task: CompiledTask, positions_by_trial: Mapping[int, np.ndarray],
                    path: str | Path, title: str) -> None:
    """:func:`plot_flight_path_3d` of the trials' paths in the scene of ``task``
    (:func:`task_scene`: pylons, conductor, flight lines and tube, waypoints, docks)."""
    scene = task_scene(task)
    plot_flight_path_3d(
        positions_by_trial, path, pylons=scene["pylons"], conductor=scene["conductor"],
        flight_lines=scene["flight_lines"], tube_radius=scene["tube_radius"],
        waypoints=scene["waypoints"],
        dock=np.array(scene["docks"]) if scene["docks"] else None, title=title)


def plot_rotor_speeds(
    times: np.ndarray,
    speeds: np.ndarray | Mapping[int, np.ndarray],
    omega_max: float,
    omega_min: float = 0.0,
    path: str | Path | None = None,
    *,
    title: str | None = None,
    rotor_names: Sequence[str] | None = None,
) -> Figure:
    """Rotor speeds of selected trials against their limits, one subplot per rotor.

    Parameters
    ----------
    times : ``(N,)`` sample times [s].
    speeds : ``(N, 4)`` rotor speeds [rad/s] of one trial, or ``{trial: (N, 4)}``.
    omega_max, omega_min : speed limits [rad/s], drawn dashed.
    path : where to save the figure (optional).
    title : figure title; rotor_names : where each rotor sits, added to its subplot's title.
    """
    t = np.asarray(times, dtype=float).ravel()
    by_trial: dict[Any, np.ndarray]
    by_trial = dict(speeds) if isinstance(speeds, Mapping) else {None: speeds}
    keys = list(by_trial)
    colors = (trial_colors([int(k) for k in keys]) if None not in keys
              else {None: "tab:blue"})
    fig = new_figure(4.6)
    axes = fig.subplots(2, 2, sharex=True, sharey=True).ravel()
    for k, key in enumerate(keys):
        w = np.asarray(by_trial[key], dtype=float)
        if w.ndim != 2 or w.shape[0] != t.size:
            raise ValueError(f"speeds[{key}]: expected ({t.size}, n_rotors), got {w.shape}")
        for r, ax in enumerate(axes[: w.shape[1]]):
            ax.plot(t, w[:, r], color=colors[key], linewidth=1.2,
                    label=f"trial {key}" if key is not None and r == 0 else None)
            if k == 0:
                ax.set_title(f"rotor {r + 1}" + (f" ({rotor_names[r]})" if rotor_names
                                                 else ""))
    for ax in axes:
        ax.axhline(omega_max, color="crimson", linestyle="--", linewidth=1.1)
        ax.axhline(omega_min, color="crimson", linestyle=":", linewidth=1.1)
        ax.grid(True, alpha=0.3)
        style_axes(ax)
    for ax in axes[2:]:
        ax.set_xlabel("time [s]")
    for ax in axes[::2]:
        ax.set_ylabel(r"$\omega$ [rad/s]")
    handles = list(axes[0].get_legend_handles_labels()[0])
    handles += [Line2D([], [], color="crimson", linestyle="--", label=r"$\omega_{max}$"),
                Line2D([], [], color="crimson", linestyle=":", label=r"$\omega_{min}$")]
    # legend below the panels so that a title (suptitle, on top) never overlaps it
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 6),
               fontsize=FONT, frameon=False)
    if title:
        fig.suptitle(title, fontsize=LABEL_FONT)
    for ax in axes:
        style_axes(ax)
    return save_figure(fig, path)


