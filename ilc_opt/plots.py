"""Paper-quality, headless-safe plots of ILC runs.

Every function builds a :class:`matplotlib.figure.Figure` with an Agg canvas attached (no
pyplot, no global backend or rcParams change, so it is safe in scripts, servers and
notebooks), returns it, and saves it as a 150 dpi PNG (or any format matplotlib knows from
the suffix) when ``path`` is given. Figures are sized for a page width (7 in) with fonts of
at least 9 pt. Positions are NED (spec section 2); 3-D plots show the altitude ``-z``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from .reference import Reference
from .runner import TrialHistory, TrialRecord

__all__ = [
    "plot_error_norms",
    "plot_outputs",
    "plot_flight_path_3d",
    "plot_rotor_speeds",
    "plot_error_surface",
    "default_trials",
    "save_figure",
]

DPI = 150
WIDTH = 7.0
FONT = 9.5
LABEL_FONT = 10.0

_METRIC_NAMES = MappingProxyType({
    "error_norm": r"$\|e_j\|_2$",
    "p2p_error_max": r"max $|e_j|$ at tracked points",
    "waypoint_error_max": "max waypoint error",
    "cable_deviation_max": "max cable-tube deviation",
    "dock_position_error": "dock position error",
    "dock_speed": "dock speed",
    "constraint_violation_max": "max constraint violation",
})

_UNITS = MappingProxyType({
    **{k: "m" for k in ("x", "y", "z", "pn", "pe", "pd", "north", "east", "down", "altitude")},
    **{k: "m/s" for k in ("dx", "dy", "dz", "vx", "vy", "vz")},
    **{k: "rad" for k in ("phi", "theta", "psi", "roll", "pitch", "yaw")},
    **{k: "rad/s" for k in ("dphi", "dtheta", "dpsi", "p", "q", "r")},
})


# ------------------------------------------------------------------ helpers
def _new_figure(height: float = 4.0, width: float = WIDTH) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _style(ax: Any) -> None:
    ax.tick_params(labelsize=FONT)
    ax.xaxis.label.set_fontsize(LABEL_FONT)
    ax.yaxis.label.set_fontsize(LABEL_FONT)
    if hasattr(ax, "zaxis"):
        ax.zaxis.label.set_fontsize(LABEL_FONT)
    ax.title.set_fontsize(LABEL_FONT)


def save_figure(fig: Figure, path: str | Path | None) -> Figure:
    """Save ``fig`` to ``path`` (parents created, 150 dpi) when a path is given."""
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)  # format from the suffix (PNG by default)
    return fig


def _records(history: TrialHistory | Sequence[TrialRecord]) -> list[TrialRecord]:
    return list(history.records if isinstance(history, TrialHistory) else history)


def default_trials(n: int) -> tuple[int, ...]:
    """First, middle and last trial index of ``n`` trials (deduplicated)."""
    if n <= 0:
        return ()
    return tuple(sorted({0, (n - 1) // 2, n - 1}))


def _trial_colors(trials: Sequence[int]) -> dict[int, Any]:
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    if len(trials) == 1:
        return {trials[0]: cmap(0.1)}
    lo, hi = min(trials), max(trials)
    return {t: cmap(0.05 + 0.8 * (t - lo) / max(hi - lo, 1)) for t in trials}


def _label_with_unit(label: str, units: Mapping[str, str] | None) -> str:
    unit = (units or {}).get(label, _UNITS.get(label))
    return f"{label} [{unit}]" if unit else label


def _select_records(records: list[TrialRecord], trials: Iterable[int] | None) -> list[TrialRecord]:
    by_trial = {r.trial: r for r in records}
    wanted = default_trials(len(records)) if trials is None else tuple(trials)
    chosen: list[TrialRecord] = []
    for t in wanted:
        t = int(t)
        rec = by_trial.get(t, records[t] if -len(records) <= t < 0 else None)
        if rec is None:
            raise IndexError(f"trials: no trial {t} (have {len(records)} trials)")
        if rec not in chosen:
            chosen.append(rec)
    return chosen


# ------------------------------------------------------------------ error norms
def _metric_series(
    history_or_rows: Any, metrics: Sequence[str],
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Trial indices and one float series per metric (NaN where not available)."""
    if isinstance(history_or_rows, Mapping) and "trials" in history_or_rows:
        history_or_rows = history_or_rows["trials"]
    items = (history_or_rows.records if isinstance(history_or_rows, TrialHistory)
             else list(history_or_rows))

    def get(item: Any, key: str) -> float:
        v = item.get(key) if isinstance(item, Mapping) else getattr(item, key, None)
        try:
            return float(v) if v is not None else np.nan
        except (TypeError, ValueError):
            return np.nan

    trials = np.array([get(it, "trial") for it in items])
    if np.any(np.isnan(trials)):
        trials = np.arange(len(items), dtype=float)
    return trials, {m: np.array([get(it, m) for it in items]) for m in metrics}


def plot_error_norms(
    history_or_rows: TrialHistory | Sequence[TrialRecord] | Sequence[Mapping[str, Any]]
    | Mapping[str, Any],
    path: str | Path | None = None,
    metrics: Sequence[str] | None = None,
    *,
    point_to_point: bool = False,
    ylabel: str = "error [output units]",
    title: str | None = None,
) -> Figure:
    """Error norm per trial on a log scale.

    Parameters
    ----------
    history_or_rows : a :class:`TrialHistory`, a list of records, summary rows (dicts) or
        a whole parsed ``summary.json``.
    path : where to save the figure (optional).
    metrics : the row keys to plot; default ``("error_norm",)`` plus ``"p2p_error_max"``
        when ``point_to_point``. Metrics without any positive finite value are skipped.
    point_to_point : add the maximum error at the tracked points to the default metrics.
    ylabel, title : axis label (give the units of the outputs) and optional title.
    """
    if metrics is None:
        metrics = ("error_norm", "p2p_error_max") if point_to_point else ("error_norm",)
    trials, series = _metric_series(history_or_rows, metrics)
    fig = _new_figure(4.0)
    ax = fig.add_subplot()
    markers = "osd^v<>p"
    plotted = 0
    for k, (name, vals) in enumerate(series.items()):
        ok = np.isfinite(vals) & (vals > 0)
        if not ok.any():
            continue
        ax.semilogy(trials[ok], vals[ok], marker=markers[k % len(markers)], markersize=4,
                    linewidth=1.4, label=_METRIC_NAMES.get(name, name.replace("_", " ")))
        plotted += 1
    if plotted == 0:
        ax.text(0.5, 0.5, "no positive finite values to plot", ha="center", va="center",
                transform=ax.transAxes, fontsize=FONT)
    else:
        ax.set_yscale("log")
        ax.legend(fontsize=FONT)
    ax.set_xlabel("trial $j$")
    ax.set_ylabel(ylabel)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, which="major", alpha=0.4)
    ax.grid(True, which="minor", alpha=0.15)
    if title:
        ax.set_title(title)
    _style(ax)
    return save_figure(fig, path)


# ------------------------------------------------------------------ outputs
def _isolated(mask: np.ndarray) -> np.ndarray:
    """Tracked samples whose neighbours are not tracked (point-to-point targets)."""
    prev = np.r_[False, mask[:-1]]
    nxt = np.r_[mask[1:], False]
    return mask & ~prev & ~nxt


def plot_outputs(
    history: TrialHistory | Sequence[TrialRecord],
    reference: Reference,
    dt: float,
    trials: Iterable[int] | None = None,
    labels: Sequence[str] | None = None,
    path: str | Path | None = None,
    *,
    channels: Sequence[int | str] | None = None,
    units: Mapping[str, str] | None = None,
) -> Figure:
    """Outputs of selected trials against the reference, one subplot per tracked channel.

    Parameters
    ----------
    history : the trials.
    reference : the run's reference; only its tracked entries are drawn (continuous
        tracked stretches as a dashed line, isolated point-to-point targets as markers).
    dt : sample time [s].
    trials : trial indices to show (default first, middle and last).
    labels : output labels (default ``reference.labels``).
    path : where to save the figure (optional).
    channels : channels (indices or labels) to show (default every tracked channel).
    units : unit per label for the axis labels (defaults known for the NED state labels).
    """
    records = _records(history)
    if not records:
        raise ValueError("history: no trials to plot")
    labs = list(labels or reference.labels or [f"y{c}" for c in range(reference.ny)])
    if channels is None:
        chans = [c for c in range(reference.ny) if reference.mask[:, c].any()]
    else:
        chans = [labs.index(c) if isinstance(c, str) else int(c) for c in channels]
    if not chans:
        chans = list(range(reference.ny))
    chosen = _select_records(records, trials)
    colors = _trial_colors([r.trial for r in chosen])
    t = np.arange(reference.N) * float(dt)
    ncols = 1 if len(chans) <= 3 else 2
    nrows = int(np.ceil(len(chans) / ncols))
    fig = _new_figure(max(2.6, 1.6 + 1.4 * nrows))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, squeeze=False)).ravel()
    for ax, c in zip(axes, chans, strict=False):
        for rec in chosen:
            ax.plot(t, rec.y[:, c], color=colors[rec.trial], linewidth=1.3,
                    label=f"trial {rec.trial}")
        mask = reference.mask[:, c]
        line = np.where(mask & ~_isolated(mask), reference.values[:, c], np.nan)
        if np.isfinite(line).any():
            ax.plot(t, line, "k--", linewidth=1.2, label="reference")
        pts = _isolated(mask)
        if pts.any():
            ax.plot(t[pts], reference.values[pts, c], linestyle="none", marker="o",
                    markersize=6, markerfacecolor="none", markeredgecolor="crimson",
                    markeredgewidth=1.5, label="target")
        ax.set_ylabel(_label_with_unit(labs[c], units))
        ax.grid(True, alpha=0.3)
        _style(ax)
    for ax in axes[len(chans):]:
        ax.set_visible(False)
    for ax in axes[max(0, len(chans) - ncols):len(chans)]:
        ax.set_xlabel("time [s]")
        _style(ax)
    handles, names = axes[0].get_legend_handles_labels()
    for ax in axes[1:len(chans)]:
        for h, n in zip(*ax.get_legend_handles_labels(), strict=True):
            if n not in names:
                handles.append(h)
                names.append(n)
    fig.legend(handles, names, loc="outside upper center", ncols=min(len(names), 5),
               fontsize=FONT, frameon=False)
    return save_figure(fig, path)


# ------------------------------------------------------------------ 3-D flight path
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
    dock: Sequence[float] | None = None,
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
    waypoints : NED points drawn as markers; ``dock``: the docking point (star).
    title, elev, azim : title and view angles.
    """
    fig = _new_figure(5.0)
    ax = fig.add_subplot(projection="3d")
    handles: list[Any] = []
    pts = [np.zeros((1, 3))]
    trials = sorted(positions_by_trial)
    colors = _trial_colors(trials) if trials else {}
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
        d = _ned_to_plot(np.reshape(dock, (1, 3)))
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
    _style(ax)
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4),
                   fontsize=FONT, frameon=False)
    return save_figure(fig, path)


# ------------------------------------------------------------------ rotor speeds
def plot_rotor_speeds(
    times: np.ndarray,
    speeds: np.ndarray | Mapping[int, np.ndarray],
    omega_max: float,
    omega_min: float = 0.0,
    path: str | Path | None = None,
    *,
    title: str | None = None,
) -> Figure:
    """Rotor speeds of selected trials against their limits, one subplot per rotor.

    Parameters
    ----------
    times : ``(N,)`` sample times [s].
    speeds : ``(N, 4)`` rotor speeds [rad/s] of one trial, or ``{trial: (N, 4)}``.
    omega_max, omega_min : speed limits [rad/s], drawn dashed.
    path : where to save the figure (optional).
    """
    t = np.asarray(times, dtype=float).ravel()
    by_trial = dict(speeds) if isinstance(speeds, Mapping) else {None: speeds}
    keys = list(by_trial)
    colors = (_trial_colors([int(k) for k in keys]) if None not in keys
              else {None: "tab:blue"})
    fig = _new_figure(4.6)
    axes = fig.subplots(2, 2, sharex=True, sharey=True).ravel()
    for k, key in enumerate(keys):
        w = np.asarray(by_trial[key], dtype=float)
        if w.ndim != 2 or w.shape[0] != t.size:
            raise ValueError(f"speeds[{key}]: expected ({t.size}, n_rotors), got {w.shape}")
        for r, ax in enumerate(axes[: w.shape[1]]):
            ax.plot(t, w[:, r], color=colors[key], linewidth=1.2,
                    label=f"trial {key}" if key is not None and r == 0 else None)
            if k == 0:
                ax.set_title(f"rotor {r + 1}")
    for ax in axes:
        ax.axhline(omega_max, color="crimson", linestyle="--", linewidth=1.1)
        ax.axhline(omega_min, color="crimson", linestyle=":", linewidth=1.1)
        ax.grid(True, alpha=0.3)
        _style(ax)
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
        _style(ax)
    return save_figure(fig, path)


# ------------------------------------------------------------------ error surface
def plot_error_surface(
    history: TrialHistory | Sequence[TrialRecord],
    dt: float,
    channel: int | str | None = None,
    path: str | Path | None = None,
    *,
    labels: Sequence[str] | None = None,
    log: bool = True,
    unit: str = "output units",
) -> Figure:
    """Time x trial map of the error magnitude (thesis fig. 6.8) as a pcolormesh
    (for point-to-point tracking: one marker per selected sample and trial).

    Parameters
    ----------
    history : the trials.
    dt : sample time [s].
    channel : one output (index or label; labels need ``labels``) to show ``|e|`` of;
        default the Euclidean norm over all channels per sample.
    path : where to save the figure (optional).
    log : logarithmic colour scale (zero errors, e.g. untracked samples, stay blank).
    unit : unit of the error for the colour bar label.
    """
    records = _records(history)
    if not records:
        raise ValueError("history: no trials to plot")
    E = np.stack([r.e for r in records])  # (J, N, ny)
    if channel is None:
        Z = np.linalg.norm(E, axis=2)
        what = r"$\|e_j(t)\|$"
    else:
        c = list(labels or []).index(channel) if isinstance(channel, str) else int(channel)
        Z = np.abs(E[:, :, c])
        what = f"$|e_j(t)|$ of {labels[c] if labels else f'y{c}'}"
    J, N = Z.shape
    trials = np.array([r.trial for r in records], dtype=float)
    t_edges = (np.arange(N + 1) - 0.5) * float(dt)
    j_edges = np.r_[trials - 0.5, trials[-1] + 0.5]
    pos = Z[np.isfinite(Z) & (Z > 0)]
    if log and pos.size:
        norm: Normalize = LogNorm(vmin=max(float(np.percentile(pos, 1)), pos.max() * 1e-6),
                                   vmax=pos.max())
        Zp = np.ma.masked_less_equal(Z, 0)
    else:
        norm, Zp = Normalize(vmin=0.0, vmax=float(np.nanmax(Z)) or 1.0), Z
    fig = _new_figure(4.0)
    ax = fig.add_subplot()
    tracked = np.flatnonzero(np.any(Z > 0, axis=0))
    if 0 < tracked.size < 0.5 * N:
        # point-to-point: the error exists only at the selected samples, which would be
        # hairlines in a mesh; draw one coloured marker per (sample, trial) instead
        tt, jj = np.meshgrid(tracked * float(dt), trials)
        zz = Z[:, tracked]
        keep = zz > 0 if log else np.ones_like(zz, dtype=bool)
        mesh = ax.scatter(tt[keep], jj[keep], c=zz[keep], norm=norm, cmap="magma_r",
                          marker="s", s=14, linewidths=0)
        ax.set_xlim(t_edges[0], t_edges[-1])
        ax.set_ylim(j_edges[0], j_edges[-1])
    else:
        mesh = ax.pcolormesh(t_edges, j_edges, Zp, norm=norm, cmap="magma_r", shading="flat")
    cb = fig.colorbar(mesh, ax=ax)
    cb.set_label(f"{what} [{unit}]", fontsize=LABEL_FONT)
    cb.ax.tick_params(labelsize=FONT)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("trial $j$")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    _style(ax)
    return save_figure(fig, path)
