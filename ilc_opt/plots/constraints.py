"""Constraint views of any problem: every input and every constrained signal against its
bounds.

:func:`plot_constraints` draws one panel per input channel that no
:class:`~ilc_opt.core.constraints.SignalBounds` group bounds (selected trials and the input
computed for the next trial) and one panel per constraint group: the group's rows
``H s`` (:meth:`~ilc_opt.core.constraints.ConstraintGroup.rows`, named by its
:meth:`~ilc_opt.core.constraints.ConstraintGroup.row_names`; for an
:class:`~ilc_opt.core.constraints.InputRate` the change ``s_{t+1} - s_t`` per label) of the
last trial, of the earlier selected trials (thin grey), the rows the last
update predicted for the next trial (dotted) with its active samples marked, and the
bounds -- all in the group's own units
(:meth:`~ilc_opt.core.constraints.ConstraintGroup.to_group_units`, e.g. rad/s for rotor-speed
rows on squared speeds). A group of equality rows (a target) is drawn as the deviation
from it, plane pairs about different centres (a tube) as the offset from each centre
(:func:`display_offset`). Like :mod:`ilc_opt.plots` it uses no pyplot state.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..core.constraints import ConstraintGroup
from ..errors import IlcError
from ..learning.runner import TrialHistory, TrialRecord
from ..problems.domain import SignalLookup
from . import (
    FONT,
    LABEL_FONT,
    default_trials,
    new_figure,
    save_figure,
    style_axes,
)

__all__ = ["plot_constraints", "group_rows", "display_offset", "predicted_lookup"]

_BOUND: dict[str, Any] = dict(color="crimson", linestyle="--", linewidth=1.1)


def predicted_lookup(record: TrialRecord) -> SignalLookup | None:
    """``label -> (N,)`` of the next trial as the record's update predicted it (the
    constrained law's ``signals_pred``), or None when the update predicted none."""
    if record.update is None or not record.update.signals_pred:
        return None
    cols = record.update.signals_pred

    def values(label: str) -> np.ndarray:
        if label in cols:
            return cols[label]
        raise IlcError(f"signal {label!r} was not predicted")

    return values


def group_rows(
    group: ConstraintGroup, values: Callable[[str], np.ndarray], N: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(samples, rows, lower, upper)`` of a group along a trajectory, in the group's own
    units; ``rows``, ``lower`` and ``upper`` are ``(n_samples, k)``."""
    gr = group.rows(N)
    rows = gr.evaluate(values)
    lo, hi = np.broadcast_to(gr.lower, rows.shape), np.broadcast_to(gr.upper, rows.shape)
    conv = group.to_group_units
    return gr.samples, conv(rows), conv(lo), conv(hi)


def display_offset(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray | None, str]:
    """What to subtract from a group's rows to draw them readably, and its name: the
    target of a group of equality rows (``"target"``), the centre of the band of a group
    whose rows have finite bands about different centres (a tube's plane pairs,
    ``"centre"``), else nothing."""
    if np.array_equal(lo, hi):
        return np.asarray(lo), "target"
    finite = np.isfinite(lo) & np.isfinite(hi)
    if lo.shape[1] > 1 and np.all(finite):
        centre = 0.5 * (lo + hi)
        if not np.allclose(centre, centre[:, :1]):
            return centre, "centre"
    return None, ""


def _draw_bounds(ax: Any, t: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Bounds per row; rows with the same bound share one line, constants are hlines."""
    for b in (lo, hi):
        seen: list[np.ndarray] = []
        for i in range(b.shape[1]):
            col = b[:, i]
            if not np.isfinite(col).any() or any(np.array_equal(col, s) for s in seen):
                continue
            seen.append(col)
            if np.all(col == col[0]):
                ax.axhline(col[0], **_BOUND)
            else:
                ax.plot(t, col, drawstyle="steps-mid", **_BOUND)


def _sparse(samples: np.ndarray, N: int) -> bool:
    return samples.size < 0.3 * N or bool(samples.size and np.any(np.diff(samples) > 1))


def _active_samples(record: TrialRecord, name: str) -> np.ndarray:
    intro = record.update.introspection if record.update is not None else None
    if intro is None or name not in intro.groups:
        return np.zeros(0, dtype=int)
    return np.asarray(intro.groups[name].active_samples, dtype=int)


def plot_constraints(
    history: TrialHistory | Sequence[TrialRecord],
    groups: Sequence[ConstraintGroup],
    values: Callable[[TrialRecord], SignalLookup],
    dt: float,
    *,
    input_labels: Sequence[str] = (),
    trials: Sequence[int] | None = None,
    units: Mapping[str, str] | None = None,
    path: str | Path | None = None,
    title: str | None = None,
) -> Figure:
    """Inputs and constraint groups against their bounds (see the module docstring).

    Parameters
    ----------
    history : the trials.
    groups : the problem's constraint groups.
    values : ``values(record)`` is the :data:`~ilc_opt.problems.domain.SignalLookup` of a trial
        (:func:`ilc_opt.io.metrics.signal_lookup`).
    dt : sample time [s].
    input_labels : the inputs to draw (one panel each; default none).
    trials : indices into ``history`` to draw (default first, middle and last); the last
        of them is the highlighted one.
    units : unit per signal label (input panels).
    path, title : where to save the figure and its title (optional).
    """
    records = list(history.records if isinstance(history, TrialHistory) else history)
    if not records:
        raise ValueError("history: no trials to plot")
    idx = default_trials(len(records)) if trials is None else tuple(trials)
    chosen = [records[i] for i in idx]
    last = chosen[-1]
    N = last.u.shape[0]
    t = np.arange(N) * float(dt)
    # an input a group bounds on its own (a SignalBounds) is drawn in the group's panel
    bounded = {lab for g in groups for lab in g.bounded_labels}
    input_labels = [lab for lab in input_labels if lab not in bounded]
    n_panels = len(input_labels) + len(groups)
    if n_panels == 0:
        raise ValueError("plot_constraints: no inputs and no constraint groups to draw")
    ncols = 1 if n_panels <= 3 else 2
    nrows = int(np.ceil(n_panels / ncols))
    fig = new_figure(max(2.8, 1.3 + 1.55 * nrows))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, squeeze=False)).ravel()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    units = units or {}
    # ---- inputs
    for ax, lab in zip(axes, input_labels, strict=False):
        for rec in chosen[:-1]:
            ax.plot(t, values(rec)(lab), color="0.6", alpha=0.7, linewidth=0.8)
        ax.plot(t, values(last)(lab), color="C0", linewidth=1.2)
        if last.u_next is not None and lab in input_labels:
            k = list(input_labels).index(lab)
            if k < last.u_next.shape[1]:
                ax.plot(t, last.u_next[:, k], color="k", linestyle=":", linewidth=1.2)
        unit = units.get(lab, "")
        ax.set_ylabel(f"{lab} [{unit}]" if unit else lab)
        ax.set_title(f"input {lab}", fontsize=FONT)
    # ---- groups
    pred = predicted_lookup(last)
    for ax, g in zip(axes[len(input_labels):], groups, strict=False):
        unit = g.unit
        try:
            samples, rows, lo, hi = group_rows(g, values(last), N)
        except IlcError as exc:
            ax.text(0.5, 0.5, f"{g.name}: not measured ({exc})", ha="center", va="center",
                    transform=ax.transAxes, fontsize=FONT - 1, wrap=True)
            ax.set_title(g.name, fontsize=FONT)
            continue
        ts = samples * float(dt)
        offset, what = display_offset(lo, hi)
        zero = 0.0 if offset is None else offset
        rows, lo, hi = rows - zero, lo - zero, hi - zero
        style = dict(marker="o", markersize=3, linestyle="none") if _sparse(samples, N) \
            else dict(linewidth=1.2)
        for rec in chosen[:-1]:
            try:
                _, r_old, _, _ = group_rows(g, values(rec), N)
            except IlcError:
                continue
            r_old = r_old - zero
            ax.plot(ts, r_old, color="0.6", alpha=0.7, **{**style, "linewidth": 0.8})
        names = g.row_names(rows.shape[1])
        cyc = [f"C{i % 10}" for i in range(rows.shape[1])]
        for i in range(rows.shape[1]):
            ax.plot(ts, rows[:, i], color=cyc[i], label=names[i] if i < 6 else None,
                    **style)
        if pred is not None:
            try:
                _, r_pred, _, _ = group_rows(g, pred, N)
            except IlcError:
                r_pred = None
            if r_pred is not None:
                r_pred = r_pred - zero
                for i in range(r_pred.shape[1]):
                    ax.plot(ts, r_pred[:, i], color=cyc[i], linestyle=":", linewidth=1.1,
                            marker="." if _sparse(samples, N) else None)
                act = np.isin(samples, _active_samples(last, g.name))
                if act.any():
                    # mark the row closest to a bound at each active sample
                    dist = np.minimum(np.abs(r_pred - np.where(np.isfinite(lo), lo, np.inf)),
                                      np.abs(r_pred - np.where(np.isfinite(hi), hi, np.inf)))
                    k = np.argmin(dist, axis=1)
                    yk = r_pred[np.arange(len(samples)), k]
                    ax.plot(ts[act], yk[act], linestyle="none", marker="x", markersize=4,
                            color="crimson", markeredgewidth=1.0)
        _draw_bounds(ax, ts, lo, hi)
        ax.set_ylabel(f"[{unit}]" if unit else "row value")
        ax.set_title(g.name + (f" ({len(samples)} samples)" if _sparse(samples, N) else "")
                     + (f" - {what}" if what else ""), fontsize=FONT)
        if rows.shape[1] > 1:
            ax.legend(fontsize=FONT - 2, loc="best", ncols=min(rows.shape[1], 3))
    for ax in axes[:n_panels]:
        ax.grid(True, alpha=0.3)
        style_axes(ax)
        ax.title.set_fontsize(FONT)
    for ax in axes[max(0, n_panels - ncols):n_panels]:
        ax.set_xlabel("time [s]")
        style_axes(ax)
    rows_note = " (rows by colour)" if groups else ""
    handles = [Line2D([], [], color="C0", label=f"trial {last.trial}{rows_note}")]
    if len(chosen) > 1:
        handles.insert(0, Line2D([], [], color="0.6", label="trial " + ", ".join(
            str(r.trial) for r in chosen[:-1])))
    handles.append(Line2D([], [], color="k", linestyle=":",
                          label=f"predicted trial {last.trial + 1}"))
    if groups:
        handles += [Line2D([], [], color="crimson", marker="x", linestyle="none",
                           label="active (predicted)"), Line2D([], [], **_BOUND, label="bound")]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 3),
               fontsize=FONT - 0.5, frameon=False)
    if title:
        fig.suptitle(title, fontsize=LABEL_FONT)
    return save_figure(fig, path)
