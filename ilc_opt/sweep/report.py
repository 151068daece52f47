"""Sweep results summarised: aggregation over seeds, tables, the report files and plots."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._atomic import atomic_write_text
from .errors import SweepError
from .run import METRICS, _num
from .storage import _STANDARD, REPORT_CSV, REPORT_MD, _csv_value
from .variants import _fmt_value

if TYPE_CHECKING:
    from .driver import SweepResult

__all__ = ["aggregate", "format_table", "write_report", "plot_sweep"]

#: final metrics aggregated in the report (those present in the rows)
REPORT_METRICS: tuple[str, ...] = tuple(f"final_{m}" for m in METRICS if m != "update_seconds")
#: the compact subset shown by :func:`format_table` by default
TABLE_METRICS: tuple[str, ...] = ("final_error_norm", "final_p2p_error_max",
                                  "final_waypoint_error_max", "final_constraint_violation_max")
_LOWER_IS_WORSE = frozenset({"final_rotor_speed_min", "first_rotor_speed_min"})


def _grid_keys(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    keys: list[str] = []
    for row in rows:
        for k in row:
            if k not in _STANDARD and k not in keys:
                keys.append(k)
    return keys


def _present(rows: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> list[str]:
    return [m for m in metrics if any(_num(r.get(m)) is not None for r in rows)]


def aggregate(
    rows: Sequence[Mapping[str, Any]],
    metrics: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Final metrics over the seeds of each variant: median and worst.

    Parameters
    ----------
    rows : sweep rows (:attr:`SweepResult.rows` or :func:`read_rows`).
    metrics : row columns to aggregate (default: the ``final_*`` metrics present).

    Returns
    -------
    One dict per variant, in first-appearance order: ``variant``, the grid values,
    ``runs`` (seeds), ``failed`` and ``diverged`` counts, and ``<metric>_median`` /
    ``<metric>_worst`` over the runs that produced the metric. Worst is the maximum (the
    minimum for ``*_rotor_speed_min``); failed runs without trials do not enter them.
    """
    rows = list(rows)
    metrics = list(metrics) if metrics is not None else _present(rows, REPORT_METRICS)
    keys = _grid_keys(rows)
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(str(row.get("variant", "")), []).append(row)
    out = []
    for variant, members in groups.items():
        agg: dict[str, Any] = {"variant": variant}
        for k in keys:
            agg[k] = members[0].get(k)
        agg["runs"] = len(members)
        agg["failed"] = sum(r.get("status") == "failed" for r in members)
        agg["diverged"] = sum(r.get("status") == "diverged" for r in members)
        for m in metrics:
            vals = [v for v in (_num(r.get(m)) for r in members) if v is not None]
            agg[f"{m}_median"] = float(np.median(vals)) if vals else None
            if not vals:
                agg[f"{m}_worst"] = None
            else:
                agg[f"{m}_worst"] = float(min(vals) if m in _LOWER_IS_WORSE else max(vals))
        out.append(agg)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def format_table(
    agg: Sequence[Mapping[str, Any]],
    metrics: Sequence[str] | None = None,
    markdown: bool = False,
) -> str:
    """A text (or Markdown) table of :func:`aggregate` output.

    ``metrics`` are base names (``final_error_norm``); default: the compact set
    (final error norm, p2p max, waypoint max, constraint violation) present in ``agg``.
    """
    agg = list(agg)
    if not agg:
        return "(no rows)"
    if metrics is None:
        metrics = [m for m in TABLE_METRICS
                   if any(a.get(f"{m}_median") is not None for a in agg)]
    keys = [k for k in agg[0] if k not in ("variant", "runs", "failed", "diverged")
            and not k.endswith(("_median", "_worst"))]
    head = [*keys, "runs", "failed"]
    cols = list(head)
    for m in metrics:
        name = m.removeprefix("final_")
        cols += [f"{name} med", f"{name} worst"]
    body = []
    for a in agg:
        line = [_fmt_value(a.get(k)) if k in keys else _cell(a.get(k)) for k in head]
        for m in metrics:
            line += [_cell(a.get(f"{m}_median")), _cell(a.get(f"{m}_worst"))]
        body.append(line)
    if markdown:
        lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(c), *(len(r[i]) for r in body)) for i, c in enumerate(cols)]
    fmt = lambda r: "  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True))  # noqa: E731
    return "\n".join([fmt(cols), fmt(["-" * w for w in widths]), *(fmt(r) for r in body)])


def write_report(directory: str | Path, rows: Sequence[Mapping[str, Any]],
                 plots: bool = True) -> list[Path]:
    """Write ``report.csv``, ``report.md`` and (``plots``) the PNGs of a sweep; return paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    agg = aggregate(rows)
    written = []
    if agg:
        cols = list(agg[0])
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=cols)
        w.writeheader()
        for a in agg:
            w.writerow({c: _csv_value(a.get(c)) for c in cols})
        atomic_write_text(directory / REPORT_CSV, buf.getvalue())
        written.append(directory / REPORT_CSV)
    metrics = _present(rows, REPORT_METRICS)
    md = ["# Sweep report", "",
          f"{len(rows)} run(s), {len(agg)} variant(s); final-trial metrics over the seeds "
          "of each variant: median and worst (max; min for rotor_speed_min).", "",
          format_table(agg, metrics=metrics, markdown=True), ""]
    failed = [r for r in rows if r.get("status") == "failed"]
    if failed:
        md += ["## Failed runs", ""]
        md += [f"- `{r.get('id')}`: {r.get('error')}" for r in failed]
        md.append("")
    atomic_write_text(directory / REPORT_MD, "\n".join(md))
    written.append(directory / REPORT_MD)
    if plots:
        for metric in metrics:
            figs = plot_sweep(rows, metric=metric, out_dir=directory)
            written += [directory / f"sweep_{metric}_vs_{k}.png" for k in figs]
            for fig in figs.values():
                fig.clear()
    return written


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def plot_sweep(
    result: SweepResult | Sequence[Mapping[str, Any]],
    metric: str = "final_error_norm",
    params: Sequence[str] | None = None,
    out_dir: str | Path | None = None,
    max_lines: int = 8,
) -> dict[str, Any]:
    """``metric`` against every swept parameter, one figure per parameter.

    Each figure shows, for every combination of the *other* grid values (one line each, up
    to ``max_lines``; beyond that all are pooled), the median over the seeds (solid), the
    worst (dashed) and the single runs (dots). Numeric parameters are on a numeric axis
    (logarithmic when they span two decades), others are categorical; the metric is on a
    log axis when it spans more than a decade. Failed runs are left out.

    Parameters
    ----------
    result : a :class:`SweepResult` or its rows.
    metric : a row column (``final_error_norm``, ``final_waypoint_error_max``, ...).
    params : grid keys to plot against (default: every key with two or more values).
    out_dir : when given, each figure is saved as ``sweep_<metric>_vs_<key>.png`` there.
    max_lines : the largest number of other-value combinations drawn as separate lines.

    Returns
    -------
    ``{key: matplotlib Figure}`` (Agg canvas, no pyplot state).
    """
    from ..plots import _METRIC_NAMES, _new_figure, _style, save_figure
    from .driver import SweepResult  # here: the driver imports this module

    rows = list(result.rows if isinstance(result, SweepResult) else result)
    ok = [r for r in rows if r.get("status") != "failed" and _num(r.get(metric)) is not None]
    keys = _grid_keys(rows)
    if params is None:
        params = [k for k in keys if len({_fmt_value(r.get(k)) for r in rows}) >= 2]
    base = metric.removeprefix("final_").removeprefix("first_")
    ylabel = _METRIC_NAMES.get(base, base)
    if metric.startswith("final_"):
        ylabel = f"final {ylabel}"
    figures: dict[str, Any] = {}
    for p in params:
        if p not in keys:
            raise SweepError(f"plot_sweep: {p!r} is not a swept parameter; swept: {keys}")
        xs_all = []
        for r in rows:
            if not any(_fmt_value(r.get(p)) == _fmt_value(x) for x in xs_all):
                xs_all.append(r.get(p))
        numeric = all(_is_number(x) for x in xs_all)
        if numeric:
            xs_all = sorted(xs_all, key=float)
            pos = {_fmt_value(x): float(x) for x in xs_all}
        else:
            pos = {_fmt_value(x): float(i) for i, x in enumerate(xs_all)}
        others = [k for k in keys if k != p]
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for r in ok:
            label = ", ".join(f"{k}={_fmt_value(r.get(k))}" for k in others)
            groups.setdefault(label, []).append(r)
        if len(groups) > max_lines:
            groups = {f"all {len(groups)} combinations of {', '.join(others)}": ok}
        fig = _new_figure(height=3.8)
        ax = fig.add_subplot(1, 1, 1)
        colors = [f"C{i % 10}" for i in range(len(groups))]
        ys_all = []
        for (label, members), color in zip(groups.items(), colors, strict=True):
            by_x: dict[str, list[float]] = {}
            for r in members:
                by_x.setdefault(_fmt_value(r.get(p)), []).append(float(r[metric]))
            xs = [x for x in pos if x in by_x]
            xv = np.array([pos[x] for x in xs])
            med = np.array([np.median(by_x[x]) for x in xs])
            worst = np.array([(min if metric in _LOWER_IS_WORSE else max)(by_x[x]) for x in xs])
            for x in xs:
                ax.plot([pos[x]] * len(by_x[x]), by_x[x], ".", color=color, alpha=0.35, ms=5)
                ys_all += by_x[x]
            ax.plot(xv, med, "-o", color=color, ms=4, label=label or "median")
            ax.plot(xv, worst, "--", color=color, lw=1.0)
        ax.set_xlabel(p)
        ax.set_ylabel(ylabel)
        if numeric:
            xf = np.array([pos[k] for k in pos])
            if np.all(xf > 0) and xf.max() / xf.min() >= 100:
                ax.set_xscale("log")
        else:
            ax.set_xticks(list(pos.values()), list(pos.keys()))
        ys = np.array(ys_all)
        if ys.size and np.all(ys > 0) and ys.max() / ys.min() > 10:
            ax.set_yscale("log")
        ax.set_title(f"{ylabel} vs {p}  (median solid, worst dashed, dots: seeds)")
        if groups and (len(groups) > 1 or next(iter(groups))):
            ax.legend(fontsize=8, loc="best")
        ax.grid(True, alpha=0.3)
        _style(ax)
        if out_dir is not None:
            save_figure(fig, Path(out_dir) / f"sweep_{metric}_vs_{p}.png")
        figures[p] = fig
    return figures
