"""Paper-quality, headless-safe plots of ILC runs.

Every function builds a :class:`matplotlib.figure.Figure` with an Agg canvas attached (no
pyplot, no global backend or rcParams change, so it is safe in scripts, servers and
notebooks), returns it, and saves it as a 150 dpi PNG (or any format matplotlib knows from
the suffix) when ``path`` is given. Figures are sized for a page width (7 in) with fonts of
at least 9 pt. The names, labels and units of metrics come from their
:class:`~ilc_opt.problems.domain.MetricSpec`.

The package holds the plots of runs (this module), the constraint views of any problem
(:mod:`.constraints`) and the standard set of a result directory (:mod:`.report`); it
imports :mod:`ilc_opt.io` and the layers below it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import Collection
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..core.reference import Reference
from ..io._atomic import atomic_write
from ..learning.runner import TrialHistory, TrialRecord
from ..problems.domain import (
    ERROR_NORM,
    LEARNED_ERROR_NORM,
    P2P_ERROR_MAX,
    TRUE_ERROR_NORM,
    MetricSpec,
)

__all__ = [
    "plot_error_norms",
    "plot_metric_panels",
    "plot_outputs",
    "plot_error_surface",
    "plot_estimates",
    "default_trials",
    "save_figure",
    "new_figure",
    "style_axes",
    "trial_colors",
    "DPI",
    "WIDTH",
    "FONT",
    "LABEL_FONT",
]

DPI = 150
WIDTH = 7.0
FONT = 9.5
LABEL_FONT = 10.0

# ------------------------------------------------------------------ helpers
def new_figure(height: float = 4.0, width: float = WIDTH) -> Figure:
    """A constrained-layout figure of the page width with an Agg canvas (no pyplot)."""
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def style_axes(ax: Any) -> None:
    """Apply the font sizes of these plots to ``ax`` (ticks, axis labels, title)."""
    ax.tick_params(labelsize=FONT)
    ax.xaxis.label.set_fontsize(LABEL_FONT)
    ax.yaxis.label.set_fontsize(LABEL_FONT)
    if hasattr(ax, "zaxis"):
        ax.zaxis.label.set_fontsize(LABEL_FONT)
    ax.title.set_fontsize(LABEL_FONT)


def save_figure(fig: Figure, path: str | Path | None) -> Figure:
    """Save ``fig`` to ``path`` (parents created, 150 dpi) when a path is given.

    The file is written atomically (:func:`ilc_opt.io._atomic.atomic_write`): a symbolic link
    at ``path`` is replaced, its target never written."""
    if path is not None:
        path = Path(path)
        fmt = path.suffix.lstrip(".").lower() or "png"  # format from the suffix
        atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, dpi=DPI))
    return fig


def _records(history: TrialHistory | Sequence[TrialRecord]) -> list[TrialRecord]:
    return list(history.records if isinstance(history, TrialHistory) else history)


def default_trials(n: int) -> tuple[int, ...]:
    """First, middle and last trial index of ``n`` trials (deduplicated)."""
    if n <= 0:
        return ()
    return tuple(sorted({0, (n - 1) // 2, n - 1}))


def trial_colors(trials: Sequence[int]) -> dict[int, Any]:
    """One viridis colour per trial index, early trials dark, late ones light."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    if len(trials) == 1:
        return {trials[0]: cmap(0.1)}
    lo, hi = min(trials), max(trials)
    return {t: cmap(0.05 + 0.8 * (t - lo) / max(hi - lo, 1)) for t in trials}


def _label_with_unit(label: str, units: Mapping[str, str] | None) -> str:
    unit = (units or {}).get(label)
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
    metrics: Sequence[MetricSpec | str] | None = None,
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
    metrics : the metrics to plot (a :class:`MetricSpec`'s ``name`` is the row key, its
        ``label`` the legend; a string is a row key that is its own label); default the
        measured error norm, the true one (a plant that knows its noise-free outputs), the
        learned-from one (when an output filter makes it differ), plus the point-to-point
        error when ``point_to_point``. Metrics without any positive finite value are
        skipped.
    point_to_point : add the maximum error at the tracked points to the default metrics.
    ylabel, title : axis label (give the units of the outputs) and optional title.
    """
    default = metrics is None
    if metrics is None:
        metrics = (ERROR_NORM, TRUE_ERROR_NORM, LEARNED_ERROR_NORM,
                   *((P2P_ERROR_MAX,) if point_to_point else ()))
    labels = dict((m, m) if isinstance(m, str) else (m.name, m.label) for m in metrics)
    trials, series = _metric_series(history_or_rows, list(labels))
    learned, measured = series.get(LEARNED_ERROR_NORM.name), series.get(ERROR_NORM.name)
    if default and learned is not None and measured is not None and np.allclose(
            np.nan_to_num(learned, nan=-1.0), np.nan_to_num(measured, nan=-1.0)):
        del series[LEARNED_ERROR_NORM.name]  # no output filter: the same error
    fig = new_figure(4.0)
    ax = fig.add_subplot()
    markers = "osd^v<>p"
    plotted = 0
    for k, (name, vals) in enumerate(series.items()):
        ok = np.isfinite(vals) & (vals > 0)
        if not ok.any():
            continue
        ax.semilogy(trials[ok], vals[ok], marker=markers[k % len(markers)], markersize=4,
                    linewidth=1.4, label=labels[name])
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
    style_axes(ax)
    return save_figure(fig, path)


def plot_metric_panels(
    rows: Sequence[Mapping[str, Any]] | Mapping[str, Any],
    metrics: Sequence[MetricSpec],
    path: str | Path | None = None,
    *,
    title: str | None = None,
) -> Figure | None:
    """Metrics per trial, one panel per unit (linear scale; a metric's label in the legend,
    the unit on the panel's axis). Metrics without a finite value are left out; returns
    None (and writes nothing) when none is left.

    Parameters
    ----------
    rows : summary rows (dicts) or a whole parsed ``summary.json``.
    metrics : the metrics to draw.
    path : where to save the figure (optional).
    title : figure title (optional).
    """
    trials, series = _metric_series(rows, [m.name for m in metrics])
    present = [m for m in metrics if np.isfinite(series[m.name]).any()]
    if not present:
        return None
    units = list(dict.fromkeys(m.unit for m in present))
    fig = new_figure(max(2.6, 1.2 + 1.8 * len(units)))
    axes = np.atleast_1d(fig.subplots(len(units), 1, sharex=True, squeeze=False)).ravel()
    markers = "osd^v<>p"
    for ax, unit in zip(axes, units, strict=True):
        for k, m in enumerate(m for m in present if m.unit == unit):
            vals = series[m.name]
            ok = np.isfinite(vals)
            ax.plot(trials[ok], vals[ok], marker=markers[k % len(markers)], markersize=4,
                    linewidth=1.3, label=m.label)
        ax.set_ylabel(f"[{unit}]" if unit else "value")
        ax.legend(fontsize=FONT - 1, loc="best")
        ax.grid(True, alpha=0.3)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        style_axes(ax)
    axes[-1].set_xlabel("trial $j$")
    style_axes(axes[-1])
    if title:
        fig.suptitle(title, fontsize=LABEL_FONT)
    return save_figure(fig, path)


def plot_estimates(
    rows: Sequence[Mapping[str, Any]] | Mapping[str, Any],
    path: str | Path | None = None,
    *,
    title: str | None = None,
) -> Figure | None:
    """The parameter estimate of every trial, one panel per parameter: the estimate with
    its standard deviation (filled: identified; hollow: kept at its prior), the prior and
    its standard deviation as a band. From the ``estimate`` entries of summary rows;
    returns None (and writes nothing) when no row has one."""
    body = rows.get("trials", []) if isinstance(rows, Mapping) else rows
    found = [(int(r["trial"]), r["estimate"]["parameters"]) for r in body
             if isinstance(r.get("estimate"), Mapping)]
    if not found:
        return None
    labels = list(found[-1][1])
    ncol = 2 if len(labels) > 3 else 1
    nrow = -(-len(labels) // ncol)
    fig = new_figure(max(2.6, 0.8 + 1.7 * nrow))
    axes = np.atleast_1d(fig.subplots(nrow, ncol, sharex=True, squeeze=False)).ravel()
    for ax, lab in zip(axes, labels, strict=False):
        pts = [(j, p[lab]) for j, p in found if lab in p]
        j = np.array([t for t, _ in pts], dtype=float)
        v = np.array([e["value"] for _, e in pts], dtype=float)
        sd = np.array([e["std"] for _, e in pts], dtype=float)
        ident = np.array([bool(e["identified"]) for _, e in pts])
        prior = float(pts[-1][1]["prior"])
        ax.axhline(prior, color="0.4", linestyle="--", linewidth=1.0, label="prior")
        if not ident.all():  # a parameter kept at its prior reports the prior's std
            prior_sd = float(sd[~ident].max())
            ax.axhspan(prior - prior_sd, prior + prior_sd, color="0.85", alpha=0.6)
        if not ident.any():
            ax.set_title("not identified: kept at its prior (band: prior std)",
                         fontsize=FONT - 1)
        for mask, face in ((ident, "C0"), (~ident, "none")):
            if mask.any():
                ax.errorbar(j[mask], v[mask], yerr=sd[mask], fmt="o", markersize=4,
                            color="C0", markerfacecolor=face, capsize=2, linewidth=1.0,
                            label="estimate ± std" if face == "C0" else "kept at prior")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        style_axes(ax)
    for ax in axes[len(labels):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=FONT - 1, loc="best")
    for ax in axes[max(0, len(labels) - ncol):len(labels)]:  # the lowest panel per column
        ax.set_xlabel("trial $j$")
        ax.tick_params(labelbottom=True)
    fig.suptitle(title or "parameter estimates per trial", fontsize=LABEL_FONT)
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
    units : unit per label for the axis labels (a problem's ``domain.units``).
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
    colors = trial_colors([r.trial for r in chosen])
    t = np.arange(reference.N) * float(dt)
    ncols = 1 if len(chans) <= 3 else 2
    nrows = int(np.ceil(len(chans) / ncols))
    fig = new_figure(max(2.6, 1.6 + 1.4 * nrows))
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
        style_axes(ax)
    for ax in axes[len(chans):]:
        ax.set_visible(False)
    for ax in axes[max(0, len(chans) - ncols):len(chans)]:
        ax.set_xlabel("time [s]")
        style_axes(ax)
    handles, names = axes[0].get_legend_handles_labels()
    for ax in axes[1:len(chans)]:
        for h, n in zip(*ax.get_legend_handles_labels(), strict=True):
            if n not in names:
                handles.append(h)
                names.append(n)
    fig.legend(handles, names, loc="outside upper center", ncols=min(len(names), 5),
               fontsize=FONT, frameon=False)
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
    fig = new_figure(4.0)
    ax = fig.add_subplot()
    tracked = np.flatnonzero(np.any(Z > 0, axis=0))
    mesh: Collection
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
    style_axes(ax)
    return save_figure(fig, path)
